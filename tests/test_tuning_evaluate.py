"""Held-out evaluation (tuning.evaluate): a failed scenario's final errors,
settling times and m̂c are not available, so the statistics are over the
scenarios that did not fail, and evaluation.md shows — where none is left."""

import tomllib

import jax
import numpy as np
import pytest

import cranejax
from cranejax import metrics
from tuning import config as cfgmod
from tuning import evaluate

from test_tuning_cli import TINY  # the tiny problem of the CLI tests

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
    cfg, scen, ctrl, _, tr = paper_run
    i = np.flatnonzero(np.asarray(tr.failed))
    only = cranejax.index_scenarios(scen, i)
    tr_failed = tr.replace(**{k: jax.tree.map(lambda x: x[i], getattr(tr, k)) for k in
                              ("q", "dq", "u", "m_hat", "controller_state", "target", "failed", "fail_time",
                               "fail_reason")})
    r = evaluate.summarize(tr_failed, only, evaluate.evaluation_objective(cfg))
    assert r["final_error"]["x_m"] == {"mean_abs": None, "max_abs": None}
    assert r["final_m_hat_error_kg"]["mean_abs"] is None and r["residual_swing_10s_deg"]["median"] is None
    assert r["peak_swing_deg"]["max"] > 0
    evaluate.write_evaluation({"paper": r}, tmp_path)
    assert strict_json(tmp_path / "evaluation.json")["paper"]["final_error"]["x_m"]["mean_abs"] is None
    md = (tmp_path / "evaluation.md").read_text()
    row = next(line for line in md.splitlines() if line.startswith("| final error abs(e_x)"))
    assert row.endswith("| — / — |")
