"""Robustness studies: scenario generation, save/load, config errors, the
batched runner against single simulate runs, summary statistics."""

from __future__ import annotations

import csv
import json
import math
import os

import jax.numpy as jnp
import numpy as np
import pytest

import cranejax as cj
from cranejax import robustness as rb
from cranejax.cli import main as cli_main
from cranejax.common import jsonio
from cranejax.common.units import DEG_PER_RAD, RAD_PER_DEG

BASE = {
    "study": {"name": "t", "seed": 3, "samples_per_cell": 3},
    "simulation": {"duration": 1.5},
    "factors": {
        "m_c": {"grid": [0.5, 1.0]},
        "start_theta1_deg": {"linspace": [0.0, 10.0, 3]},
        "start_theta2_deg": {"uniform": [-5.0, 5.0]},
        "target_l": {"normal": [0.5, 0.1], "clip": [0.2, 0.8]},
        "J": {"loguniform": [5.0, 9.0]},
        "friction": {"choice": [False, True], "weights": [0.7, 0.3]},
        "kick_time": 0.7,
        "kick_speed_deg_s": {"uniform": [0.0, 20.0]},
        "quantization": {"grid": [0.0, 1.0]},
    },
}


def cfg_of(data):
    return rb.load_config(data)


# ------------------------------------------------------------------ generation
def test_generation_is_reproducible_from_the_seed():
    a = rb.make_scenario_set(cfg_of(BASE))
    b = rb.make_scenario_set(cfg_of(BASE))
    assert a == b and len(a) == 2 * 3 * 2 * 3
    other = dict(BASE, study=dict(BASE["study"], seed=4))
    c = rb.make_scenario_set(cfg_of(other))
    # grid columns identical, random columns differ
    for name in ("m_c", "start_theta1_deg", "quantization"):
        assert np.array_equal(a.columns[name], c.columns[name])
    for name in ("start_theta2_deg", "target_l", "J", "kick_speed_deg_s"):
        assert not np.array_equal(a.columns[name], c.columns[name])
    assert not np.array_equal(a.noise_seed, c.noise_seed)


def test_adding_a_factor_keeps_the_other_draws():
    a = rb.make_scenario_set(cfg_of(BASE))
    more = json.loads(json.dumps(BASE))
    more["factors"]["m_t"] = {"uniform": [7.0, 9.0]}
    b = rb.make_scenario_set(cfg_of(more))
    for name in rb.FACTORS:
        if name != "m_t":
            assert np.array_equal(a.columns[name], b.columns[name]), name
    assert np.all((b.columns["m_t"] >= 7) & (b.columns["m_t"] <= 9))


def test_grid_is_a_full_product_and_distributions_hold():
    s = rb.make_scenario_set(cfg_of(BASE))
    cells = {(m, t, q) for m, t, q in zip(s.columns["m_c"], s.columns["start_theta1_deg"], s.columns["quantization"])}
    assert cells == {(m, t, q) for m in (0.5, 1.0) for t in (0.0, 5.0, 10.0) for q in (0.0, 1.0)}
    assert np.array_equal(np.bincount(s.cell), np.full(12, 3))
    # the last grid factor varies fastest, rows of a cell are adjacent
    assert list(s.columns["quantization"][:6]) == [0, 0, 0, 1, 1, 1]
    assert np.all(np.abs(s.columns["start_theta2_deg"]) <= 5)
    assert np.all((s.columns["target_l"] >= 0.2) & (s.columns["target_l"] <= 0.8))
    assert np.all((s.columns["J"] >= 5) & (s.columns["J"] <= 9))
    assert s.columns["friction"].dtype == bool
    assert np.all(s.columns["kick_time"] == 0.7)
    # defaults of undeclared factors
    assert np.all(s.columns["target_theta_s_deg"] == 45) and np.all(np.isinf(s.columns["u_max_F_l"]))


def test_choice_weights_are_respected():
    data = {"study": {"samples_per_cell": 4000}, "factors": {"m_c": {"choice": [1.0, 2.0], "weights": [3, 1]}}}
    s = rb.make_scenario_set(cfg_of(data))
    assert abs(np.mean(s.columns["m_c"] == 1.0) - 0.75) < 0.03


@pytest.mark.parametrize("ext", ["npz", "json"])
def test_save_load_round_trip_is_exact(tmp_path, ext):
    s = rb.make_scenario_set(cfg_of(BASE))
    path = tmp_path / f"set.{ext}"
    s.save(path)
    r = rb.ScenarioSet.load(path)
    assert r == s
    for name in rb.FACTORS:
        assert r.columns[name].dtype == s.columns[name].dtype
        assert r.columns[name].tobytes() == s.columns[name].tobytes()
    assert r.meta == json.loads(json.dumps(s.meta))
    if ext == "npz":  # no pickles inside
        with np.load(path, allow_pickle=False) as z:
            assert all(z[k].dtype != object for k in z.files)


def test_saved_set_runs_as_scenario_file(tmp_path):
    s = rb.make_scenario_set(cfg_of(BASE))
    s.save(tmp_path / "set.npz")
    cfg = rb.load_config({"study": {"scenario_file": str(tmp_path / "set.npz")}})
    assert rb.make_scenario_set(cfg) == s


def test_batched_scenarios_equal_single_scenarios():
    data = {"study": {"samples_per_cell": 3, "seed": 1}, "factors": {
        "m_c": {"uniform": [0.6, 1.8]}, "m_t": {"uniform": [6.0, 10.0]}, "J": 7.5,
        "start_x": 0.1, "start_theta1_deg": {"uniform": [-10, 10]}, "target_theta_s_deg": 30.0,
        "kick_time": 0.5, "kick_speed_deg_s": 20.0, "kick_direction_deg": {"uniform": [0, 360]},
        "quantization": 2.0, "noise": 1.5, "u_max_F_x": 40.0, "u_max_F_l": 30.0}}
    s = rb.make_scenario_set(cfg_of(data))
    batch = s.to_scenarios(np.arange(len(s)))
    for i in range(len(s)):
        single, ts = s.scenario(i)
        assert ts == 0.005
        got = cj.index_scenarios(batch, i)
        for a, b in zip(np.asarray(cj.stack_scenarios([single]).q0)[0], np.asarray(got.q0)):
            assert a == pytest.approx(b, abs=1e-15)
        la = [np.asarray(x, float) for x in __import__("jax").tree.leaves(single)]
        lb = [np.asarray(x, float) for x in __import__("jax").tree.leaves(got)]
        assert len(la) == len(lb)
        for x, y in zip(la, lb):
            np.testing.assert_allclose(x, y, rtol=1e-15, atol=0)
    d = s.row(0)
    np.testing.assert_allclose(np.asarray(batch.kick_dq)[0, 3:],
                               20 * RAD_PER_DEG * np.array([math.cos(d["kick_direction_deg"] * RAD_PER_DEG),
                                                    math.sin(d["kick_direction_deg"] * RAD_PER_DEG)]))
    np.testing.assert_allclose(
        np.asarray(batch.sensor_resolution)[0],
        2.0 * np.array([0.036 * RAD_PER_DEG, 0.013e-3, 0.006e-3, 0.045 * RAD_PER_DEG, 0.045 * RAD_PER_DEG]),
    )


@pytest.mark.slow
@pytest.mark.default_xla  # bit equality of a noisy batch's program and the noise-free one
def test_zero_noise_rows_in_a_noisy_batch_are_noise_free():
    data = {"study": {"samples_per_cell": 2}, "factors": {"noise": {"grid": [0.0, 50.0]},
                                                         "start_theta1_deg": {"uniform": [-5, 5]}}}
    s = rb.make_scenario_set(cfg_of(data))
    assert len(s.groups()) == 1
    quiet = np.flatnonzero(s.columns["noise"] == 0)
    ctrl = cj.AdaptiveController()
    a = cj.simulate(ctrl, s.to_scenarios(quiet, noisy=True), duration=0.3, dtype=jnp.float32)
    b = cj.simulate(ctrl, s.to_scenarios(quiet, noisy=False), duration=0.3, dtype=jnp.float32)
    assert s.to_scenarios(quiet).sensor_noise_std is None
    np.testing.assert_array_equal(np.asarray(a.q), np.asarray(b.q))
    loud = cj.simulate(ctrl, s.to_scenarios(np.arange(len(s))), duration=0.3, dtype=jnp.float32)
    noisy_rows = np.flatnonzero(s.columns["noise"] > 0)
    # the same rows without their noise (as many rows as ``quiet``: b's program): the noise reaches the loop ...
    c = cj.simulate(ctrl, s.to_scenarios(noisy_rows, noisy=False), duration=0.3, dtype=jnp.float32)
    assert not np.allclose(np.asarray(loud.u)[noisy_rows], np.asarray(c.u), rtol=0, atol=1e-3)
    # ... and only the rows whose noise is set: the quiet rows of the whole batch run as without noise
    np.testing.assert_allclose(np.asarray(loud.q)[quiet], np.asarray(b.q), rtol=0, atol=1e-6)


# --------------------------------------------------------------------- config
@pytest.mark.parametrize("data, key", [
    ({"factors": {"m_cc": 1.0}}, "factors.m_cc"),
    ({"studdy": {}}, "studdy"),
    ({"study": {"sed": 1}}, "study.sed"),
    ({"factors": {"m_c": {"unifrom": [1, 2]}}}, "factors.m_c"),
    ({"factors": {"m_c": {"uniform": [2, 1]}}}, "factors.m_c.uniform"),
    ({"factors": {"m_c": {"normal": [1, 0.1], "weights": [1]}}}, "factors.m_c.weights"),
    ({"factors": {"start_l": 1.2}}, "factors.start_l"),
    ({"factors": {"start_theta1_deg": {"uniform": [0, 95]}}}, "factors.start_theta1_deg.uniform"),
    ({"factors": {"m_c": {"normal": [1.0, 0.3]}}}, "factors.m_c.normal"),
    ({"factors": {"m_c": {"normal": [1.0, 0.3], "clip": [0.0, 2.0]}}}, "factors.m_c.clip"),
    ({"factors": {"u_max_F_l": {"grid": [20.0, 0.0]}}}, "factors.u_max_F_l.grid"),
    ({"factors": {"control_period": 0.0025}}, "factors.control_period"),
    ({"factors": {"control_period": {"uniform": [0.001, 0.01]}}}, "factors.control_period.uniform"),
    ({"factors": {"friction": {"grid": [0, 1]}}}, "factors.friction.grid[0]"),
    ({"factors": {"noise": 1.0, "control_period": 0.0}}, "factors.noise"),
    ({"simulation": {"duration": 2.0}, "metrics": {"residual_after": 3.0}}, "metrics.residual_after"),
    ({"simulation": {"duration": 1.234}}, "simulation.duration"),
    ({"controllers": {"a": {"type": "pid"}}}, "controllers.a.type"),
    ({"controllers": {"a": {"type": "lqr", "gains": "paper"}}}, "controllers.a.gains"),
    ({"controllers": {"a": {"type": "proposed", "gains": "no_such_file.json"}}}, "controllers.a.gains"),
    ({"controllers": {"a": {"type": "proposed", "gains": {"kp": [1, 2]}}}}, "controllers.a.gains"),
    ({"run": {"batch_size": 0}}, "run.batch_size"),
    ({"figures": {"cdf": ["peak_swing"]}}, "figures.cdf[0]"),
    ({"figures": {"heatmap": [{"x": "m_c", "y": "massa"}]}}, "figures.heatmap[0].y"),
    ({"criteria": {"max_final_error_x": 0.1}}, "criteria.max_final_error_x"),
])
def test_bad_config_names_the_key(data, key):
    with pytest.raises(rb.ConfigError) as err:
        rb.make_scenario_set(rb.load_config(data))
    assert str(err.value).startswith(key + ":"), str(err.value)


def test_unknown_key_suggests_the_close_name():
    with pytest.raises(rb.ConfigError, match="did you mean 'm_c'"):
        rb.load_config({"factors": {"m_cc": 1.0}})


def test_cli_bad_config_exits_2_with_one_line(tmp_path, capsys):
    p = tmp_path / "bad.toml"
    p.write_text('[factors]\nstart_l = { uniform = [0.2, 1.5] }\n')
    assert cli_main(["robustness", "--config", str(p), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "factors.start_l" in err[0]
    p.write_text("[factors\n")
    assert cli_main(["robustness", "--config", str(p), "--dry-run"]) == 2
    assert cli_main(["robustness", "--config", str(tmp_path / "missing.toml"), "--dry-run"]) == 2
    assert not (tmp_path / "o").exists()


def test_cli_dry_run_list_and_export(tmp_path, capsys):
    p = tmp_path / "c.toml"
    p.write_text('[study]\nsamples_per_cell = 2\n[factors]\nm_c = { grid = [1.0, 2.0] }\nfriction = { grid = [false, true] }\n')
    assert cli_main(["robustness", "--config", str(p), "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert "8 scenarios" in out and "friction=on" in out
    assert cli_main(["robustness", "--list-factors"]) == 0
    assert "kick_speed_deg_s" in capsys.readouterr().out
    assert cli_main(["robustness", "--config", str(p), "--export-scenarios", str(tmp_path / "s.json")]) == 0
    assert len(rb.ScenarioSet.load(tmp_path / "s.json")) == 8


def test_distribution_middle_of_each_kind():
    """The one "middle of a distribution" of the vocabulary: the LQR's design target in studies and in
    tuning (``ScenarioDistribution.nominal_target``) both read it."""
    D = rb.Distribution
    assert D("value", (0.7,)).middle == 0.7
    assert D("uniform", (0.4, 0.6)).middle == 0.5 and D("loguniform", (1.0, 9.0)).middle == 5.0
    assert D("normal", (0.5, 0.1)).middle == 0.5 and D("normal", (0.5, 0.1), clip=(0.2, 1.0)).middle == 0.6
    assert D("grid", (0.3, 0.9, 0.4)).middle == 0.6 and D("linspace", (0.0, 1.0, 5)).middle == 0.5
    assert D("choice", (30.0, 60.0, 40.0)).middle == 45.0
    from tuning.scenarios import ScenarioDistribution

    nominal = ScenarioDistribution(target_x={"uniform": [0.3, 0.7]}, target_l={"normal": [0.5, 0.1], "clip": [0.4, 0.8]})
    assert nominal.nominal_target()[1:] == pytest.approx((0.5, 0.6), abs=1e-15)


def test_auto_batch_size_shares_the_memory_budget_among_the_batches_in_flight():
    """``run.max_memory_mb`` is the budget of every batch in flight together:
    with 4 devices each running a batch, each gets a quarter (it was each
    device's own budget, so peak memory grew with the device count)."""
    cfg = cfg_of({**BASE, "simulation": {"duration": 30.0}, "run": {"max_memory_mb": 64.0}})
    sset = rb.make_scenario_set(cfg)
    one = rb.auto_batch_size(cfg, sset, in_flight=1)
    assert 4 < one < 256  # the budget binds, not the 256 cap
    four = rb.auto_batch_size(cfg, sset, in_flight=4)
    assert four == one // 4
    import jax

    assert rb.auto_batch_size(cfg, sset) == rb.auto_batch_size(cfg, sset, in_flight=jax.local_device_count())


# ------------------------------------------------------------------ summaries
def test_percentile_handles_inf_and_matches_numpy():
    v = np.array([3.0, 1.0, 2.0, 4.0])
    for q in (0, 5, 25, 50, 75, 95, 100):
        assert rb.percentile(v, q) == pytest.approx(np.percentile(v, q))
    w = np.array([1.0, 2.0, np.inf, np.inf])
    assert rb.percentile(w, 0) == 1.0 and rb.percentile(w, 100 / 3) == pytest.approx(2.0)
    assert rb.percentile(w, 50) == math.inf
    d = rb.describe(w)
    assert d["n_inf"] == 2 and d["mean"] is None and d["max"] == math.inf


def test_success_criteria():
    m = {k: np.zeros(3) for k in rb.METRICS}
    m["failed"] = np.array([0.0, 1.0, 0.0])
    m["final_error_x_m"] = np.array([-0.005, 0.0, -0.02])
    s = rb.success(m, dict(rb.DEFAULT_CRITERIA))
    assert s.tolist() == [1.0, 0.0, 0.0]


# --------------------------------------------------- runner vs single simulate
RUN = {
    "study": {"name": "spot", "seed": 0, "samples_per_cell": 1},
    "simulation": {"duration": 1.5},
    "run": {"batch_size": 2},
    "controllers": {"paper": {"type": "proposed"}, "lqr": {"type": "lqr"}},
    "factors": {"m_c": {"grid": [0.5, 1.0, 1.6]}, "start_theta2_deg": 4.7, "target_theta_s_deg": 40.0},
    "metrics": {"residual_after": 1.0},
}


@pytest.fixture(scope="module")
def spot_run(tmp_path_factory):
    out = str(tmp_path_factory.mktemp("spot") / "study")
    cfg = rb.load_config(RUN)
    summary = rb.run_study(cfg, out, progress=False)
    return cfg, out, summary


def _read_csv(path):
    with open(path) as fh:
        return list(csv.DictReader(fh))


def test_runner_outputs(spot_run, strict_json):
    cfg, out, summary = spot_run
    for f in ("metrics.csv", "summary.json", "scenarios.npz", "scenarios.csv", "plan.json", "config.toml",
              "swing_envelope.png", "cdf.png"):
        assert os.path.exists(os.path.join(out, f)) or f == "config.toml", f
    rows = _read_csv(os.path.join(out, "metrics.csv"))
    assert len(rows) == 6 and {r["controller"] for r in rows} == {"paper", "lqr"}
    js = strict_json(os.path.join(out, "summary.json"))  # no NaN / Infinity written
    strict_json(os.path.join(out, "plan.json"))
    assert jsonio.load(os.path.join(out, "summary.json")) == summary
    r = js["results"]["paper"]
    assert r["n"] == 3 and r["n_failed"] + r["n_ok"] == 3 and r["n_nonfinite"] == 0
    assert "p50" in r["metrics"]["peak_swing_deg"] and "abs_final_error_l_m" in r["metrics"]
    assert "not failed" in js["criteria"]["rule"]
    # m_c = 0.5 kg fails under the paper's gains on the frictionless plant (a finding, not a bug)
    paper = [x for x in rows if x["controller"] == "paper"]
    assert paper[0]["failed"] == "1" and float(paper[0]["fail_time_s"]) < 1.5
    # ... so what it does not have is not available (nan), while its peak swing up to the failure stays
    for col in ("final_error_x_m", "final_error_l_m", "residual_swing_deg", "settling_time_l_s",
                "swing_settling_time_s", "final_m_hat_kg", "m_hat_error_kg"):
        assert math.isnan(float(paper[0][col])), col
    assert 0.0 < float(paper[0]["peak_swing_deg"]) < 90.0
    # failed scenarios stay out of the statistics: the largest |e_l| is that of a run that did not fail
    ok_el = [abs(float(x["final_error_l_m"])) for x in rows if x["controller"] == "lqr" and x["failed"] == "0"]
    assert len(ok_el) == js["results"]["lqr"]["n_ok"] > 0
    assert js["results"]["lqr"]["metrics"]["abs_final_error_l_m"]["max"] == pytest.approx(max(ok_el), rel=1e-12)


def test_batch_metrics_find_the_non_finite_code_and_blank_failed_runs():
    """``nonfinite`` is fail_reason code 1 (cranejax.FAIL_REASONS), not any failure;
    failed rows get NaN final/settling values, the rest keep theirs."""
    T = 5
    t = np.arange(T) * 0.5
    q = np.zeros((3, T, 5))
    q[..., 1] = 0.5
    q[..., 2] = 0.4
    q[:, 1, 3] = 0.3
    reasons = np.array([0, 1, 3], np.int32)
    assert cj.FAIL_REASONS[1] == "non-finite state" and cj.FAIL_REASONS[3].startswith("swing")
    tr = cj.Trajectory(t=t, q=q, dq=np.zeros((3, T, 5)), u=np.ones((3, T, 3)), m_hat=np.full((3, T), 1.2),
                       controller_state=None, target=np.tile([0.0, 0.5, 0.5], (3, 1)),
                       failed=reasons > 0, fail_time=np.where(reasons > 0, 1.0, np.inf), fail_reason=reasons)
    m = rb.batch_metrics(tr, np.ones(3), residual_after=1.0)
    assert m["nonfinite"].tolist() == [0.0, 1.0, 0.0]
    assert m["failed"].tolist() == [0.0, 1.0, 1.0]
    assert m["final_error_l_m"][0] == pytest.approx(-0.1) and m["final_m_hat_kg"][0] == pytest.approx(1.2)
    for key in ("final_error_l_m", "final_error_theta_s_deg", "residual_swing_deg", "settling_time_x_s",
                "swing_settling_time_s", "final_m_hat_kg", "m_hat_error_kg", "arrival_time_s",
                "sway_settling_after_arrival_s", "final_sway_m"):
        assert np.isnan(m[key][1:]).all() and not np.isnan(m[key][0]), key
    assert m["peak_swing_deg"].tolist() == pytest.approx([0.3 * cj.DEG_PER_RAD] * 3)


def test_runner_matches_single_simulate_runs(spot_run):
    """Each CSV row equals a single cranejax.simulate run of that scenario
    (float32, so to float32 rounding; the batch is padded: 3 rows, batch 2)."""
    cfg, out, _ = spot_run
    sset = rb.ScenarioSet.load(os.path.join(out, "scenarios.npz"))
    rows = _read_csv(os.path.join(out, "metrics.csv"))
    ctrls = {"paper": cj.AdaptiveController(), "lqr": cj.experiments.make_controller("lqr")}
    for row in rows:
        i = int(row["scenario"])
        sc, ts = sset.scenario(i)
        tr = cj.simulate(ctrls[row["controller"]], sc, duration=1.5, control_period=ts, dtype=jnp.float32)
        m = {k: np.asarray(v, float) for k, v in cj.metrics.summary(tr, 1.0).items()}
        assert bool(m["failed"]) == (row["failed"] == "1")
        if not m["failed"]:
            assert float(row["peak_swing_deg"]) == pytest.approx(m["peak_swing"] * DEG_PER_RAD, rel=1e-4, abs=1e-4)
            assert float(row["final_error_x_m"]) == pytest.approx(m["final_error"][1], abs=1e-5)
            assert float(row["final_error_l_m"]) == pytest.approx(m["final_error"][2], abs=1e-5)
            assert float(row["final_m_hat_kg"]) == pytest.approx(m["final_m_hat"], abs=5e-4)
            assert float(row["m_hat_error_kg"]) == pytest.approx(m["final_m_hat"] - sset.columns["m_c"][i], abs=5e-4)
        else:
            assert float(row["fail_time_s"]) == pytest.approx(float(m["fail_time"]), abs=0.011)


def test_existing_study_needs_resume_and_same_config(spot_run, tmp_path):
    cfg, out, _ = spot_run
    with pytest.raises(rb.StudyError, match="--resume"):
        rb.run_study(cfg, out, progress=False)
    changed = json.loads(json.dumps(RUN))
    changed["factors"]["target_x"] = 0.45
    with pytest.raises(rb.StudyError, match="different study"):
        rb.run_study(rb.load_config(changed), out, resume=True, progress=False)
    # resuming a finished study redoes nothing and gives the same summary
    before = open(os.path.join(out, "metrics.csv"), "rb").read()
    again = rb.run_study(cfg, out, resume=True, progress=False, figures=False)
    assert open(os.path.join(out, "metrics.csv"), "rb").read() == before
    assert again["results"]["lqr"]["n"] == 3
    # new success criteria re-summarise the finished batches without simulating
    loose = json.loads(json.dumps(RUN))
    loose["criteria"] = {k: math.inf for k in rb.DEFAULT_CRITERIA}
    relaxed = rb.run_study(rb.load_config(loose), out, resume=True, progress=False, figures=False)
    for name, r in relaxed["results"].items():
        assert r["n_success"] == r["n"] - r["n_failed"]
    assert relaxed["results"]["lqr"]["n_success"] == 3 > again["results"]["lqr"]["n_success"]


def test_show_prints_a_simulate_command_that_reproduces_the_row(spot_run, tmp_path, capsys):
    """`--show I` gives the `cranejax simulate` command of row I; running it
    gives the row's numbers (metrics.json vs metrics.csv)."""
    from cranejax.robustness.cli import simulate_command

    cfg, out, _ = spot_run
    sset = rb.ScenarioSet.load(os.path.join(out, "scenarios.npz"))
    rows = _read_csv(os.path.join(out, "metrics.csv"))
    for ctrl, i in (("paper", 2), ("lqr", 1)):
        argv, why = simulate_command(cfg, sset, i, ctrl)
        assert not why and argv[:2] == ["cranejax", "simulate"]
        assert cli_main(argv[1:] + ["--no-plots", "--out", str(tmp_path / ctrl)]) == 0
        with open(tmp_path / ctrl / "metrics.json") as fh:
            m = json.load(fh)
        row = next(r for r in rows if r["controller"] == ctrl and int(r["scenario"]) == i)
        assert m["flags"]["failed"] == (row["failed"] == "1")
        assert m["peak_swing_deg"] == pytest.approx(float(row["peak_swing_deg"]), rel=1e-4)
        assert m["final_error"]["x_m"] == pytest.approx(float(row["final_error_x_m"]), abs=1e-5)
        assert m["final_error"]["l_m"] == pytest.approx(float(row["final_error_l_m"]), abs=1e-5)
        assert m["final_m_hat_kg"] == pytest.approx(float(row["final_m_hat_kg"]), abs=5e-4)
    capsys.readouterr()
    toml = tmp_path / "c.toml"
    toml.write_text('controllers = ["proposed"]\n[study]\nsamples_per_cell = 2\n'
                    '[factors]\nkick_time = 1.0\nkick_speed_deg_s = 10.0\n')
    assert cli_main(["robustness", "--config", str(toml), "--show", "1"]) == 0
    text = capsys.readouterr().out
    assert "not expressible" in text and "knock" in text and "scenario(1)" in text


def test_controller_shorthand_and_gains_paths(tmp_path, monkeypatch):
    cfg = rb.load_config({"controllers": ["proposed", "lqr"]})
    assert [c.type for c in cfg.controllers.values()] == ["proposed", "lqr"]
    with pytest.raises(rb.ConfigError, match=r"^controllers\[1\]"):
        rb.load_config({"controllers": ["proposed", "pid"]})
    # a gains path is looked up next to the config file, then in the current folder
    (tmp_path / "cfg").mkdir()
    (tmp_path / "g.json").write_text('{"phi": [30, 40, 30]}')
    monkeypatch.chdir(tmp_path)
    (tmp_path / "cfg" / "s.toml").write_text('[controllers.mine]\ntype = "proposed"\ngains = "g.json"\n')
    cfg = rb.load_config(str(tmp_path / "cfg" / "s.toml"))
    ctrl = rb.build_controller(cfg.controllers["mine"], cfg, friction=False)
    assert np.asarray(ctrl.gains.phi).tolist() == [30, 40, 30]


# --------------------------------------------------- controllers of different laws in one program
SHARED = {
    "study": {"name": "shared", "seed": 5, "samples_per_cell": 3},
    "simulation": {"duration": 2.0},
    "run": {"batch_size": 3},
    "controllers": {"paper": {"type": "proposed"}, "lqr": {"type": "lqr"}},
    "factors": {"friction": {"grid": [False, True]}, "m_c": {"loguniform": [0.6, 1.8]},
                "start_theta1_deg": {"normal": [0.0, 5.0], "clip": [-15.0, 15.0]}, "kick_time": {"uniform": [0.5, 1.5]},
                "kick_speed_deg_s": {"uniform": [0.0, 30.0]}, "kick_direction_deg": {"uniform": [0.0, 360.0]},
                "quantization": {"choice": [0.0, 1.0]}, "noise": {"choice": [0.0, 1.0]},
                "u_max_F_x": {"choice": [math.inf, 40.0]}},
}


def _batches(out):
    found = {}
    for root, _, files in os.walk(os.path.join(out, "batches")):
        for f in sorted(files):
            with np.load(os.path.join(root, f)) as z:
                found[os.path.relpath(os.path.join(root, f), out)] = {k: z[k] for k in z.files}
    return found


@pytest.mark.slow
@pytest.mark.default_xla  # bit equality of the shared program and one program per law
def test_sharing_one_program_between_laws_changes_no_result(tmp_path):
    """``run.share_programs`` (each controller run as a ``LawSwitch`` of the
    adaptive law and the LQR) against one program per law (the default):
    on this study every batch file holds the same arrays bit for bit and
    metrics.csv the same bytes (frictionless and friction groups; knocks,
    quantisation, noise, saturation).  Not a guarantee for every study: on
    the broad study the input recorded last differs in its last bits for a
    few frozen runs (``cranejax.control.switch``)."""
    shares_programs = rb.shares_programs
    runs = {}
    for share in (False, True):
        cfg = rb.load_config(dict(SHARED, run=dict(SHARED["run"], share_programs=share)))
        assert shares_programs(cfg) == share
        out = str(tmp_path / f"share_{share}")
        rb.run_study(cfg, out, progress=False, figures=False)
        runs[share] = out
    a, b = _batches(runs[False]), _batches(runs[True])
    assert sorted(a) == sorted(b) and len(a) == 4  # 2 controllers x 2 groups, one batch each
    for f in a:
        assert sorted(a[f]) == sorted(b[f])
        for k in a[f]:
            assert np.array_equal(a[f][k], b[f][k], equal_nan=True), (f, k)
    with open(os.path.join(runs[False], "metrics.csv"), "rb") as x, open(os.path.join(runs[True], "metrics.csv"), "rb") as y:
        assert x.read() == y.read()


def test_a_law_in_a_switch_runs_as_it_does_alone():
    """The controller a study that shares programs runs (``robustness.switched``: a ``LawSwitch`` of the
    adaptive law and the LQR) gives each law's own run, in this process's compilation, to 1e-12 (float64;
    bit equality with XLA's default flags is the claim of the default_xla test above): q, u, m̂ and the failure
    flags, on a batch with a knock.  Mutations that fail it: ``LawSwitch._pick`` taking the first law's values
    (the LQR row), ``switched`` returning the first controller (the LQR row)."""
    from cranejax.control.switch import LawSwitch

    ctrls = {"paper": cj.AdaptiveController(), "lqr": cj.experiments.make_controller("lqr")}
    # what a study runs: each law acting in a switch of both, in the study's order
    sw = rb.switched(ctrls, "lqr")
    assert isinstance(sw, LawSwitch) and int(sw.active) == 1 and sw.laws[1] is ctrls["lqr"]
    batch = cj.stack_scenarios([cj.scenario(m_c=0.9), cj.scenario(m_c=1.6, target=(0.3, 0.4, 0.6), kick_time=0.3,
                                                                   kick_dq=(0, 0, 0, 1.5, 0))])
    for name, law in ctrls.items():
        sw = rb.switched(ctrls, name)
        assert isinstance(sw, LawSwitch)
        a, b = (cj.simulate(c, batch, duration=1.0, dtype=jnp.float64, record_every=0.05) for c in (sw, law))
        np.testing.assert_array_equal(np.asarray(a.failed), np.asarray(b.failed))
        for key in ("q", "u", "m_hat"):
            np.testing.assert_allclose(np.asarray(getattr(a, key)), np.asarray(getattr(b, key)), rtol=1e-12,
                                       atol=1e-12, err_msg=f"{name} {key}")
    # controllers of one structure need no switch: the controller itself
    assert rb.switched({"a": ctrls["paper"], "b": cj.AdaptiveController(gains=cj.DAMPED_GAINS)}, "b").gains is cj.DAMPED_GAINS


def test_share_programs_is_a_bool():
    with pytest.raises(rb.ConfigError, match=r"^run\.share_programs"):
        rb.load_config(dict(SHARED, run={"share_programs": "yes"}))
