"""Held-out evaluation (tuning.evaluate): a failed scenario's final errors,
settling times and m̂c are not available, so the statistics are over the
scenarios that did not fail, and evaluation.md shows — where none is left."""

import tomllib

import jax
import numpy as np
import pytest
from test_tuning_cli import TINY  # the tiny problem of the CLI tests

import cranejax
from cranejax import metrics
from tuning import config as cfgmod
from tuning import evaluate

EVAL = TINY + """
[evaluation]
n = 6
duration = 3.0
settle_time = 0.5
"""


@pytest.fixture(scope="module")
def paper_run():
    """The paper's gains on 6 held-out scenarios, 3 s: some of them fail, not all."""
    cfg = cfgmod.validate(tomllib.loads(EVAL))
    scen = evaluate.heldout_batch(cfg)
    ctrl = cranejax.AdaptiveController()
    res, trajs = evaluate.evaluate_controllers(cfg, {"paper": ctrl}, scen, return_trajectories=True)
    return cfg, scen, ctrl, res["paper"], trajs["paper"]


def test_statistics_skip_failed_scenarios(paper_run):
    _, scen, _, r, tr = paper_run
    failed = np.asarray(tr.failed)
    assert 0 < failed.sum() < failed.size and r["failed"] == failed.sum()
    fe = np.abs(np.asarray(metrics.final_error(tr)))  # the raw (frozen) values, failed ones included
    for i, ax in enumerate(("theta_s_rad", "x_m", "l_m")):
        assert r["final_error"][ax]["mean_abs"] == pytest.approx(np.mean(fe[~failed, i]), rel=1e-6)
        assert r["final_error"][ax]["max_abs"] == pytest.approx(np.max(fe[~failed, i]), rel=1e-6)
    m_err = np.abs(np.asarray(tr.m_hat)[:, -1] - np.asarray(scen.plant.m_c))
    assert r["final_m_hat_error_kg"]["mean_abs"] == pytest.approx(np.mean(m_err[~failed]), rel=1e-6)
    # the peak swing up to the failure counts for every scenario
    assert r["peak_swing_deg"]["max"] == pytest.approx(np.max(np.asarray(metrics.peak_swing(tr))) * cranejax.DEG_PER_RAD)


def test_all_failed_shows_not_available(paper_run, tmp_path, strict_json):
    """Only failed scenarios: the statistics over the scenarios that did not fail are None, and the
    peak swing, which counts up to the failure, is still the median and max of ``metrics.peak_swing``.
    Mutation that fails it: ``"median": float(np.min(peak))`` in ``tuning.evaluate.summarize`` (it was only checked > 0)."""
    cfg, scen, ctrl, _, tr = paper_run
    i = np.flatnonzero(np.asarray(tr.failed))
    only = cranejax.index_scenarios(scen, i)
    tr_failed = tr.replace(**{k: jax.tree.map(lambda x: x[i], getattr(tr, k)) for k in
                              ("q", "dq", "u", "m_hat", "controller_state", "target", "failed", "fail_time",
                               "fail_reason")})
    r = evaluate.summarize(tr_failed, only, evaluate.evaluation_objective(cfg))
    assert r["final_error"]["x_m"] == {"mean_abs": None, "max_abs": None}
    assert r["final_m_hat_error_kg"]["mean_abs"] is None and r["residual_swing_10s_deg"]["median"] is None
    peak = np.asarray(metrics.peak_swing(tr_failed)) * cranejax.DEG_PER_RAD
    assert r["peak_swing_deg"] == pytest.approx({"median": np.median(peak), "max": np.max(peak)}, rel=1e-6)
    evaluate.write_evaluation({"paper": r}, tmp_path)
    assert strict_json(tmp_path / "evaluation.json")["paper"]["final_error"]["x_m"]["mean_abs"] is None
    md = (tmp_path / "evaluation.md").read_text()
    row = next(line for line in md.splitlines() if line.startswith("| final error abs(e_x)"))
    assert row.endswith("| — / — |")
    row = evaluate.results_table({"paper": r}).splitlines()[-1]
    assert row.startswith(f"| paper | {len(i)} of {len(i)} | 0.0 % | 0.0 % |")
    assert row.endswith("| — | — | — | 0.0 % | 0.0 % | 0.0 % | 0.0 % | — | — | — | — |")  # a failed move never reaches


def test_results_table_row(paper_run):
    """One row per controller: failures, share below 0.5°, worst final errors (deg, mm), worst
    m̂c error and the peak inputs, all over the scenarios that did not fail."""
    _, scen, _, r, tr = paper_run
    ok = ~np.asarray(tr.failed)
    peak = np.abs(np.asarray(tr.u))[ok].max(axis=(0, 1))
    assert [r["peak_input"][k] for k in evaluate.INPUTS] == pytest.approx(peak, rel=1e-6)
    fe = np.abs(np.asarray(metrics.final_error(tr)))[ok]
    m_err = np.abs(np.asarray(tr.m_hat)[ok, -1] - np.asarray(scen.plant.m_c)[ok])
    within = np.zeros((ok.size, 3), bool)  # |e_θs| ≤ 0.5°, |e_x| ≤ 10 mm, |e_l| ≤ 10 mm; a failed move: no
    within[ok] = fe <= np.array([np.radians(0.5), 0.01, 0.01])
    shares = [f"{100 * v:.1f} %" for v in (*within.mean(axis=0), within.all(axis=1).mean())]
    cells = [c.strip() for c in evaluate.results_table({"paper": r}).splitlines()[-1].split("|")[1:-1]]
    sway = np.asarray(metrics.sway_settling_after_arrival(tr))
    accepted = 100 * np.mean((sway <= 5.0) & ok)  # failed runs are misses
    assert r["acceptance"]["share_accepted"] == pytest.approx(accepted / 100)
    assert cells == ["paper", f"{(~ok).sum()} of {ok.size}", f"{100 * r['residual_swing_10s_deg']['share_below_0.5deg']:.1f} %",
                     f"{accepted:.1f} %",
                     f"{fe[:, 0].max() * cranejax.DEG_PER_RAD:.3f}", f"{fe[:, 1].max() * 1000:.2f}",
                     f"{fe[:, 2].max() * 1000:.2f}", *shares, f"{m_err.max():.3f}"] + [f"{p:.1f}" for p in peak]


def test_cli_bad_input(tmp_path, capsys):
    """The results tool's bad input: one line naming the flag, exit code 2, nothing written.  The first case
    runs ``python -m tuning.evaluate`` (the module's entry point), the others ``tuning.cli.evaluate_main`` in
    this process (the same function, without a 1.5 s interpreter start each)."""
    import subprocess
    import sys

    from tuning.cli import evaluate_main

    cfg = tmp_path / "c.toml"
    cfg.write_text(EVAL)
    out = tmp_path / "out"
    cases = ((["--controller", "nolabel"], "--controller"), (["--n", "0"], "--n"),
             (["--controller", f"x={tmp_path / 'missing.json'}"], "missing.json"))
    for i, (args, flag) in enumerate(cases):
        argv = ["--config", str(cfg), "--out", str(out), *args]
        if i == 0:
            p = subprocess.run([sys.executable, "-m", "tuning.evaluate", *argv], capture_output=True, text=True,
                               timeout=300)
            code, err = p.returncode, p.stderr
        else:
            try:
                code = evaluate_main(argv)
            except SystemExit as exc:  # argparse
                code = exc.code
            err = capsys.readouterr().err
        assert code == 2, err
        last = err.strip().splitlines()[-1]
        assert flag in last and "Traceback" not in err
    assert not out.exists()
