"""``cranejax fit``: recovery of a different plant from short synthetic logs, the output plant file, bad inputs.

One fit (2 logs × 6 s of the worked example's true crane, one held-out log)
runs once for the module; the bad-input cases fail before anything compiles.
"""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys

import numpy as np
import pytest
from helpers import run_bound_env

from cranejax.cli import main

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
EXAMPLE = os.path.join(ROOT, "configs", "fit_example")
TRUE = {"trolley_f1": 3.0, "hoist_f1": 2.5}
CARGO = [0.7]

# One 6 s fit log (12 windows) and a 2 s held-out log of a crane that differs from the base plant in the cargo and
# the trolley's and hoist's Coulomb levels f1 (every other value is the base plant's, so the model can match it),
# fitted with those three free: small enough for the suite, and a mismatch-free check of the ±3 SE claim. The
# recovery of m_t and J is not covered here (docs/fit.md: measured on larger logs).
FIT_TOML = """plant = "{base}"
[logs]
fit = ["{logs}/run_0.csv"]
validate = ["{logs}/validate_0.csv"]
[windows]
length = 0.5
[params]
m_c = {{start = "hoist", per_log = true, lo = 0.05, hi = 20.0}}
trolley_f1 = {{lo = 0.0, hi = 50.0}}
hoist_f1 = {{lo = 0.0, hi = 50.0}}
[solver]
max_steps = 100
"""


def _run(argv):
    try:
        return main(argv)
    except SystemExit as exc:  # argparse
        return exc.code


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    sys.path.insert(0, EXAMPLE)
    try:
        import make_logs
    finally:
        sys.path.remove(EXAMPLE)
    from cranejax.fit import synth
    from cranejax.plant.description import load_plant

    true, base = (load_plant(os.path.join(EXAMPLE, f"{n}_plant.toml")) for n in ("true", "base"))
    f = base.params.friction
    plant = base.params.replace(friction=f.replace(f1=np.array([f.f1[0], TRUE["trolley_f1"], TRUE["hoist_f1"]])))
    folder = str(tmp_path_factory.mktemp("logs"))
    for k, (name, m_c, seconds) in enumerate((("run_0", CARGO[0], 6.0), ("validate_0", 1.1, 2.0))):
        log = synth.make_log(plant.replace(m_c=m_c), make_logs.targets(k, int(seconds / 2.0)), 2.0,
                             resolution=true.sensor_resolution, noise_std=true.sensor_noise_std, seed=100 + k,
                             control_period=true.control_period, dt=true.dt)
        synth.write_log(os.path.join(folder, f"{name}.csv"), log)
    return folder


def _config(folder, logs, text=None):
    path = os.path.join(folder, "fit.toml")
    with open(path, "w") as fh:
        fh.write(text if text is not None else FIT_TOML.format(base=os.path.join(EXAMPLE, "base_plant.toml"),
                                                                  logs=logs))
    return path


@pytest.fixture(scope="module")
def fitted(logs, tmp_path_factory):
    """``cranejax fit`` in a subprocess at LLVM level 1 (``helpers.run_bound_env``: its time is the solver's
    steps, not compilation; the same CLI in process is test_fit_frictionless's)."""
    folder = str(tmp_path_factory.mktemp("fit"))
    out = os.path.join(folder, "out")
    proc = subprocess.run([sys.executable, "-m", "cranejax", "fit", "--config", _config(folder, logs), "--out", out],
                          env=run_bound_env(), capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    with open(os.path.join(out, "fit.json")) as fh:
        return out, json.load(fh)


@pytest.mark.slow  # the suite's fit: 2-7 min, out of the quick subset
def test_the_fit_improves_on_the_start(fitted):
    _, body = fitted
    rows = {r["name"]: r for r in body["parameters"]}
    assert body["cost"] < 1e-3 * body["cost_start"]
    assert body["validation"]["fitted"]["rms"] < 0.1 * body["validation"]["start"]["rms"]
    for name, true in TRUE.items():  # from 1.0 (the base plant's) towards the truth
        assert abs(rows[name]["value"] - true) < 0.5 * abs(1.0 - true), rows[name]


@pytest.mark.slow  # the suite's fit: 2-7 min, out of the quick subset
def test_recovers_a_different_plant(fitted):
    """The issue's targets on a model-matched problem: m_c within 3 %, f1 within 5 %, truth inside ±3 SE
    (none of these three may be flagged: the log identifies them), and the solve converged."""
    _, body = fitted
    assert body["converged"], body["message"]
    rows = {r["name"]: r for r in body["parameters"]}
    for name, true in [*TRUE.items(), *((f"m_c[{i}]", m) for i, m in enumerate(CARGO))]:
        r = rows[name]
        tol = 0.03 if name.startswith("m_") else 0.05
        assert abs(r["value"] - true) <= tol * true, (name, r)
        assert not r["warning"], (name, r)
        assert 0 < r["se"] and abs(r["value"] - true) <= 3 * r["se"], (name, r)


def test_synthetic_log_inputs_are_the_applied_ones():
    """Each row of a synthetic log, its input held over one control period from the true state, gives the next
    row's true state, at the joins of the set-point moves too (the input logged at a join is the next move's).
    The moves last 2 s, as the ``logs`` fixture's do: the same rollout program (one compilation for both)."""
    import jax

    jax.config.update("jax_enable_x64", True)
    from cranejax.fit import synth
    from cranejax.plant.description import load_plant
    from cranejax.sim.integrate import plant_steps_rows

    true = load_plant(os.path.join(EXAMPLE, "true_plant.toml"))
    plant = true.params.replace(m_c=0.9)
    log = synth.make_log(plant, [(0.3, 0.5, 0.4), (-0.2, 0.3, 0.6), (0.1, 0.6, 0.5)], 2.0,
                         control_period=true.control_period, dt=true.dt)
    n_sub = round(true.control_period / true.dt)
    step = jax.jit(lambda q, dq, u: plant_steps_rows(plant, tuple(q), tuple(dq), tuple(u), true.dt, n_sub)[0])
    rows = len(log["t"])
    n = round(2.0 / true.control_period)  # rows per move
    assert rows == 3 * n + 1 and np.allclose(np.diff(log["t"]), true.control_period)
    for k in (0, n - 1, n, n + 1, 2 * n - 1, 2 * n, 2 * n + 1, rows - 2):  # the joins are rows n and 2n
        q_next = np.array(step(log["q_true"][k], log["dq"][k], log["u"][k]))
        assert np.allclose(q_next, log["q_true"][k + 1], rtol=0, atol=1e-12), k


@pytest.mark.slow  # the suite's fit: 2-7 min, out of the quick subset
def test_outputs_and_plant_file_simulates(fitted, tmp_path):
    out, body = fitted
    names = [r["name"] for r in body["parameters"]]
    cov, corr = np.array(body["covariance"]["matrix"]), np.array(body["correlation"])
    assert body["covariance"]["names"] == names and cov.shape == corr.shape == (len(names), len(names))
    assert np.allclose(np.sqrt(np.diag(cov)), [r["se"] for r in body["parameters"]], rtol=1e-9)
    assert np.allclose(cov, cov.T) and np.allclose(np.diag(corr), 1.0) and np.all(np.abs(corr) <= 1 + 1e-9)
    for name in ("plant.toml", "parameters.csv", "fit.json", "fit.png"):
        assert os.path.getsize(os.path.join(out, name)) > 0
    with open(os.path.join(out, "parameters.csv")) as fh:
        table = list(csv.DictReader(fh))
    assert {r["name"] for r in table} == {r["name"] for r in body["parameters"]}
    from cranejax.plant.description import load_plant

    d = load_plant(os.path.join(out, "plant.toml"))
    rows = {r["name"]: r for r in body["parameters"]}
    assert abs(float(d.params.friction.f1[1]) - rows["trolley_f1"]["value"]) < 1e-6 * rows["trolley_f1"]["value"]
    assert abs(float(d.params.m_c) - rows["m_c[0]"]["value"]) < 1e-6  # one fit log: its cargo is the file's
    sim_out = str(tmp_path / "sim")
    assert _run(["simulate", "--plant", os.path.join(out, "plant.toml"), "--duration", "0.2", "--no-plots",
                 "--out", sim_out]) == 0
    assert os.path.exists(os.path.join(sim_out, "trajectory.csv"))


# ---------------------------------------------------------------- bad inputs
def _bad_log(src, dst, edit):
    with open(src) as fh:
        rows = list(csv.reader(fh))
    rows = edit(rows)
    with open(dst, "w", newline="") as fh:
        csv.writer(fh).writerows(rows)


def _drop(col):
    def edit(rows):
        j = rows[0].index(col)
        return [r[:j] + r[j + 1:] for r in rows]
    return edit


def _set(row, col, value):
    def edit(rows):
        rows[row][rows[0].index(col)] = value
        return rows
    return edit


def _short(rows):
    return rows[:40]


BAD_LOGS = {
    "missing column": (_drop("F_l"), ["'F_l'", "missing"]),
    "t not increasing": (_set(10, "t", "0.0"), ["row 11", "'t'", "does not increase"]),
    "NaN row": (_set(5, "x", "nan"), ["row 6", "'x'", "NaN"]),
    "uneven sampling": (_set(20, "t", "0.0962"), ["row 21", "uneven sampling"]),
    "shorter than a window": (_short, ["shorter than one window"]),
    "not a number": (_set(7, "tau_s", "abc"), ["row 8", "'tau_s'", "not a number"]),
}


@pytest.mark.parametrize("case", sorted(BAD_LOGS))
def test_bad_log_exit_2_one_line(case, logs, tmp_path, capsys):
    edit, words = BAD_LOGS[case]
    bad = str(tmp_path / "bad.csv")
    _bad_log(os.path.join(logs, "run_0.csv"), bad, edit)
    text = FIT_TOML.format(base=os.path.join(EXAMPLE, "base_plant.toml"), logs=str(tmp_path)).replace(
        f"{tmp_path}/run_0.csv", bad).replace(f'validate = ["{tmp_path}/validate_0.csv"]', "validate = []")
    out = str(tmp_path / "out")
    assert _run(["fit", "--config", _config(str(tmp_path), logs, text), "--out", out]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert "bad.csv" in err, err
    for w in words:
        assert w in err, (w, err)
    assert not os.path.exists(out)


BAD_CONFIGS = {
    "unknown parameter": ("trolley_f1 = {lo = 0.0, hi = 50.0}", "trolley_f11 = {lo = 0.0}",
                          ["params.trolley_f11", "unknown parameter"]),
    "lo >= hi": ("trolley_f1 = {lo = 0.0, hi = 50.0}", "trolley_f1 = {lo = 5.0, hi = 1.0}",
                 ["params.trolley_f1", "lo", "hi"]),
    "start outside bounds": ("trolley_f1 = {lo = 0.0, hi = 50.0}", "trolley_f1 = {start = 200.0, lo = 0.0, hi = 50.0}",
                             ["params.trolley_f1.start", "outside the bounds"]),
    "unknown section": ("[windows]", "[window]", ["window", "unknown"]),
    "free_start not a bool": ("length = 0.5", "length = 0.5\nfree_start = 1", ["windows.free_start", "true or false"]),
}


@pytest.mark.parametrize("case", sorted(BAD_CONFIGS))
def test_bad_config_exit_2_one_line(case, logs, tmp_path, capsys):
    old, new, words = BAD_CONFIGS[case]
    text = FIT_TOML.format(base=os.path.join(EXAMPLE, "base_plant.toml"), logs=logs)
    assert old in text
    out = str(tmp_path / "out")
    assert _run(["fit", "--config", _config(str(tmp_path), logs, text.replace(old, new)), "--out", out]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "fit.toml" in err, err
    for w in words:
        assert w in err, (w, err)


def test_residual_scale_combines_quantisation_and_noise():
    """σ = sqrt(r²/12 + n²): the rounding error of a step-r encoder is uniform on ±r/2 (variance
    r²/12) and independent noise adds its variance, checked in closed form and against the spread of
    drawn errors; an exact, noiseless sensor gets the 1e-6 floor (m or rad).
    Mutation that fails it: ``s = np.sqrt(r * r / 12) + n`` (σ's added, not variances) in ``fit.run.residual_scale``."""
    from cranejax.fit.run import residual_scale

    r, n = [1.2e-3, 0, 3e-3, 0, 0], [0, 0, 4e-4, 0, 1e-3]
    s = residual_scale(r, n)
    np.testing.assert_allclose(s, [1.2e-3 / np.sqrt(12), 1e-6, np.sqrt(3e-3**2 / 12 + 4e-4**2), 1e-6, 1e-3], rtol=1e-12)
    rng = np.random.default_rng(0)
    truth = rng.uniform(-5.0, 5.0, 400_000)  # positions, m
    err = 3e-3 * np.round(truth / 3e-3) - truth + rng.normal(0.0, 4e-4, truth.size)  # quantised, then noisy
    assert abs(s[2] / err.std() - 1) < 0.01, (s[2], err.std())  # the sampling error of the std is ~0.1 %
    np.testing.assert_allclose(residual_scale(r, None), [1.2e-3 / np.sqrt(12), 1e-6, 3e-3 / np.sqrt(12), 1e-6, 1e-6],
                               rtol=1e-12)  # no noise: the quantisation alone


# ---------------------------------------------------------------- a parameter driven to its bound comes back
# A toy model behind the fit's own solver (``Problem.solve``: Levenberg–Marquardt, the constraint layer's
# log-sigmoid map, the block Jacobian): per window q(t) = q0 + dq0·t + (sin(5t/√J) − 0.01·c·t³)·(1, 2, 3, 4, 5),
# J on (0.5, 100) and c (in the slot of slew f3) on (1e-9, 50), noise-free data at J = 1, c = 0.5.  c's column is
# weak against the start's residual (J off), as slew f3's is on the worked example, so a step from J = 0.6 that
# nobody bounds puts c at 1e-9, where dc/dz ≈ c vanishes and nothing brings it back (the solver before this fix
# ended there: J 0.998, c 1.0e-9, cost 1.1e5).  Both remedies are checked on their own: the bounded step
# (STEP_FACTOR) and release-and-refit (on the worked example neither alone was enough, docs/fit.md).
TOY_TRUE = (1.0, 0.5)
TOY_START = (0.6, 1.0)


def _toy_shape(t, J, c):
    import jax.numpy as jnp

    return jnp.sin(5.0 * t / jnp.sqrt(J)) - 0.01 * c * t ** 3


def _toy(W=4, noise=None, seed=0, start_noise=0.0, free_start=True):
    """The toy problem with W windows; ``noise`` = (iid σ, per-window offset σ) in units of the residual scale;
    ``start_noise``: σ (same units) of the noise on each window's logged start position (the true start is exact)."""
    import jax

    jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp

    from cranejax.fit import model
    from cranejax.plant.params import CraneParams, Friction

    class Toy(model.Problem):
        def simulate(self, params, q0, dq0, u):
            t = (self.h * self.sub) * (jnp.arange(u.shape[0]) + 1.0)
            return q0 + dq0 * t[:, None] + _toy_shape(t, params.J, params.friction.f3[0])[:, None] * jnp.arange(1.0, 6.0)

    n, h, scale = 40, 0.05, 1e-3
    rng = np.random.default_rng(seed)
    q0, dq = rng.normal(size=(W, 5)), rng.normal(size=(W, 5))
    t = h * (np.arange(n) + 1.0)
    y = (q0[:, None, :] + dq[:, None, :] * t[None, :, None]
         + np.asarray(_toy_shape(jnp.asarray(t), *TOY_TRUE))[None, :, None] * np.arange(1.0, 6.0))
    if noise is not None:
        y = y + scale * (noise[0] * rng.normal(size=y.shape) + noise[1] * rng.normal(size=(W, 1, 5)))
    q0_log = q0 + scale * start_noise * rng.normal(size=q0.shape)
    wins = model.Windows(q0_log, dq, np.zeros((W, n, 3)), y, np.zeros(W, int), np.arange(W) * n)
    base = CraneParams(m_c=1.0, m_t=8.0, J=6.8, friction=Friction(np.ones(3), np.full(3, 30.0), np.ones(3)))
    specs = [model.Spec("J", TOY_START[0], 0.5, 100.0), model.Spec("slew_f3", TOY_START[1], 1e-9, 50.0)]
    return Toy(base, specs, wins, 1, 1, h, np.full(5, scale), free_start=free_start)


@pytest.fixture(scope="module")
def toy_problem():
    return _toy()


def _toy_solve(pb, release):
    zg, zv, info = pb.solve(pb.z_of(TOY_START), None, 200, 1e-8, 1e-8, release=release)
    return np.asarray(pb.values(zg)), pb.cost(zg, zv), info


def test_toy_unbounded_steps_pin_the_weak_parameter(toy_problem, monkeypatch):
    """The control case: without the step bound and without release, c ends at its floor (what the old solver
    did), so the two tests below start from a problem that does pin."""
    from cranejax.fit import model

    monkeypatch.setattr(model, "STEP_FACTOR", float("inf"))
    vals, cost, _ = _toy_solve(toy_problem, release=False)
    assert vals[1] < 1e-6 and cost > 1e3, (vals, cost)


def test_toy_bounded_steps_keep_the_weak_parameter_off_its_bound(toy_problem):
    vals, cost, info = _toy_solve(toy_problem, release=False)
    assert np.allclose(vals, TOY_TRUE, rtol=1e-6), (vals, info)
    assert cost < 1e-12


def test_toy_release_and_refit_brings_a_pinned_parameter_back(toy_problem, monkeypatch):
    """Unbounded steps pin c; the release sets it back to its start, the refit finds the truth and is kept."""
    from cranejax.fit import model

    monkeypatch.setattr(model, "STEP_FACTOR", float("inf"))
    vals, cost, info = _toy_solve(toy_problem, release=True)
    assert [r["params"] for r in info["released"]][:1] == [["slew_f3"]] and info["released"][0]["kept"], info
    assert info["released"][0]["cost_before"] > 1e3
    assert np.allclose(vals, TOY_TRUE, rtol=1e-6), (vals, info)
    assert cost < 1e-12


def test_heldout_subproblem_matches_the_masked_solve(toy_problem):
    """The held-out error (``windowed_error``: a sub-problem of the held-out windows with the other globals held)
    equals the masked solve over the whole problem that it replaced (the same windows and parameters)."""
    from types import SimpleNamespace

    import jax.numpy as jnp

    from cranejax.fit.run import windowed_error

    pb = toy_problem
    z = pb.z_of((1.2, 0.4))  # off the truth: the held-out windows' velocities have something to absorb
    val_w, g_val = np.array([0.0, 0.0, 1.0, 1.0]), np.zeros(2)
    cfg = SimpleNamespace(max_steps=100, rtol=1e-10, atol=1e-10)
    got = windowed_error(pb, z, val_w, g_val, cfg)
    zg, zv, _ = pb.solve(z, None, 100, 1e-10, 1e-10, val_w, g_val)
    r = pb.residual_array(zg, zv)[val_w > 0]
    assert np.allclose(np.asarray(pb.values(jnp.asarray(zg))), (1.2, 0.4), rtol=1e-12)  # held
    assert got["rms"] > 1.0 and np.isclose(got["rms"], np.sqrt(np.mean(r * r)), rtol=1e-6), (got, r)
    assert windowed_error(pb, z, val_w, g_val, cfg)["rms"] == got["rms"]  # the cached sub-problem, reused


# 7-8 s (two 60-window solves, each its own solver compilation): out of the quick subset, where
# test_freed_window_starts_make_the_gauss_newton_se_honest checks the same estimator both ways (the window-clustered
# SE over 1.6x the Gauss-Newton one with an error shared by each window, 0.7-1.4x without)
@pytest.mark.slow
def test_robust_se_sees_offsets_shared_by_a_window():
    """Each window starts at the logged position, so its noise offsets the whole window.  With iid noise the
    window-clustered sandwich SE agrees with the Gauss–Newton one; with an offset per window (3× the noise), the
    Gauss–Newton SE (independent residuals) is too small for c, whose column t³ does not average out over a window
    (J's, a sine, nearly does)."""
    from cranejax.fit import model

    ratios = {}
    for label, noise in (("iid", (1.0, 0.0)), ("offset", (1.0, 3.0))):
        pb = _toy(W=60, noise=noise, seed=3, free_start=False)  # the offsets are in the samples, not the start
        zg, zv, _ = pb.solve(pb.z_of(TOY_TRUE), None, 100, 1e-10, 1e-10)
        _, cov, _, _, cov_rob = model.covariance(pb, zg, zv, robust=True)
        ratios[label] = np.sqrt(np.diag(cov_rob) / np.diag(cov))
    assert np.all((0.7 < ratios["iid"]) & (ratios["iid"] < 1.4)), ratios
    assert ratios["offset"][1] > 2.5 and np.all(ratios["offset"] > 0.9), ratios


def test_freed_window_starts_make_the_gauss_newton_se_honest():
    """The logged start of a window is itself a noisy sample (here σ = the samples' noise, the true start exact).
    Held at it (``free_start=False``), its error offsets the whole window: σ² comes out above 1 and the
    Gauss–Newton SE of c is less than half the window-clustered one (the control case, so the problem does show
    the issue).  With the start positions freed and pinned by their own measurement (the default), σ² ≈ 1, the two
    SEs agree, the truth is within ±3 Gauss–Newton SE, and the start-measurement residuals are unit noise, as drawn.
    Measured: held, σ² 1.31 and SE ratios (clustered / Gauss–Newton) 1.43 (J), 2.71 (c); freed, σ² 1.02, ratios
    1.17, 1.20, start residuals' RMS 1.03.  Mutations that fail it, in ``Problem._build``'s ``window``: the freed
    start not applied (``q0 + 0 * zvw[5:]``: σ² 1.31); the start-measurement residual weighted 10×
    (``10 * zvw[5:]``: the start held near the logged one, σ² 1.28) or 1/10 (its RMS 0.11, not 1)."""
    from cranejax.fit import model

    got = {}
    for free in (False, True):
        pb = _toy(W=40, noise=(1.0, 0.0), seed=11, start_noise=1.0, free_start=free)
        zg, zv, _ = pb.solve(pb.z_of(TOY_TRUE), None, 100, 1e-10, 1e-10)
        vals, cov, sigma2, _, cov_rob = model.covariance(pb, zg, zv, robust=True)
        se = np.sqrt(np.diag(cov))
        got[free] = {"sigma2": sigma2, "ratio": np.sqrt(np.diag(cov_rob)) / se,
                     "err_over_se": np.abs(vals - np.array(TOY_TRUE)) / se,
                     "start_rms": float(np.sqrt(np.mean(pb.residual_array(zg, zv)[:, pb.n_sim:] ** 2))) if free else None}
    fixed, freed = got[False], got[True]
    assert fixed["sigma2"] > 1.12 and fixed["ratio"][1] > 1.6, got  # the control: the shared start error is there
    assert 0.95 < freed["sigma2"] < 1.05, got  # 8000 residuals: the sampling spread of σ² is about 0.016
    assert np.all((0.7 < freed["ratio"]) & (freed["ratio"] < 1.4)), got
    assert np.all(freed["err_over_se"] < 3.0), got
    assert 0.8 < freed["start_rms"] < 1.2, got  # 200 unit-noise measurements, less the part the fit explains


def test_each_parameter_lands_in_its_own_slot():
    """``model.slot`` (shared by ``Problem.plant_of`` and ``Problem.hold``): every kind of global placed at a
    distinct value comes out in the right field of the window's plant (values chosen by hand, per log for m_c).
    Mutation that fails it: ``(AXES.index(axis), int(k[1:]) - 1)`` (axis and coefficient swapped) in ``slot``."""
    from cranejax.fit import model

    pb = _toy(W=3)
    pb.windows.log[:] = [0, 1, 2]
    names = [("m_t", None), ("J", None), ("m_c", 1), ("m_c", 2), ("slew_f1", None), ("trolley_f3", None),
             ("hoist_f2", None), ("trolley_f1", None)]
    specs = [model.Spec(n, 1.0, 1e-9, 100.0, log) for n, log in names]
    sub = model.Problem(pb.base, specs, pb.windows, 3, 1, pb.h, pb.scale)
    vals = [9.1, 7.3, 1.7, 0.6, 2.2, 4.4, 55.0, 3.3]
    p0, p1, p2 = (sub.plant_values(vals, k) for k in range(3))
    assert (p0.m_t, p0.J) == (9.1, 7.3) and (p0.m_c, p1.m_c, p2.m_c) == (1.0, 1.7, 0.6)  # log 0: the base's m_c
    np.testing.assert_array_equal(p0.friction.f1, [2.2, 3.3, 1.0])
    np.testing.assert_array_equal(p0.friction.f2, [30.0, 30.0, 55.0])
    np.testing.assert_array_equal(p0.friction.f3, [1.0, 4.4, 1.0])
    shared = model.Problem(pb.base, [model.Spec("m_c", 1.0, 1e-9, 100.0)], pb.windows, 3, 1, pb.h, pb.scale)
    assert [shared.plant_values([2.5], k).m_c for k in range(3)] == [2.5, 2.5, 2.5]


def test_a_start_at_its_bound_is_flagged():
    """``run.start_at_bound``: a start within CAP_FLOOR (1e-6) × |start| of a bound is flagged, one a little
    farther is not (cases by hand).  Mutation that fails it: an absolute tolerance (``tol = model.CAP_FLOOR``):
    2e-9 above a 1e-9 floor is then flagged."""
    from cranejax.fit import model
    from cranejax.fit.run import start_at_bound

    starts = [1e-9 * (1 + 1e-9), 2e-9, 0.5, 50.0 * (1 - 1e-8), 50.0 * (1 - 1e-5)]
    specs = [model.Spec("slew_f3", v, 1e-9, 50.0) for v in starts]
    assert start_at_bound(specs, starts).tolist() == [True, False, False, True, False]
    inf = model.Spec("m_t", 3.0, 1.0, float("inf"))
    assert start_at_bound([inf], [3.0]).tolist() == [False]


def test_free_start_key_reaches_the_problem(logs, tmp_path):
    """``windows.free_start``: default true (10 window parameters: velocity and position, 5 start-measurement
    residuals more per window); false gives the fixed starts (5, and the samples' residuals only).  Nothing is
    compiled.  Mutation that fails it: ``"free_start": (boolean, False)`` in ``fit.config.SCHEMAS``."""
    from cranejax.fit.config import load_fit_config
    from cranejax.fit.run import prepare

    text = FIT_TOML.format(base=os.path.join(EXAMPLE, "base_plant.toml"), logs=logs)
    got = {}
    for label, t in (("default", text), ("false", text.replace("length = 0.5", "length = 0.5\nfree_start = false"))):
        folder = tmp_path / label
        folder.mkdir()
        pb = prepare(load_fit_config(_config(str(folder), logs, t)))[-1]
        got[label] = (pb.free_start, pb.n_l, pb.n_r, pb.zv_start().shape)
    n = 100  # 0.5 s windows of 5 ms rows
    assert got["default"] == (True, 10, 5 * n + 5, (got["default"][3][0], 10)), got
    assert got["false"] == (False, 5, 5 * n, (got["false"][3][0], 5)), got


def test_the_solve_compiles_the_block_pass_once():
    """The solver's host callback reuses the executable of the block pass that the start's column scaling
    compiled.  Through ``jax.jit``'s cache it compiled the same program a second time (13 s idle, about 50 s
    loaded, on the mid-size example).  Counted with JAX's own compile events, so that the check does not
    rest on the code under test.  Mutation that fails it: ``self.blocks = jax.jit(blocks)`` (checked: 2)."""
    import compile_events

    before = compile_events.snapshot()["names"].get("jit(blocks)", 0)
    pb = _toy()
    pb.solve(pb.z_of(TOY_START), None, 5, 1e-8, 1e-8, release=False)
    assert compile_events.snapshot()["names"].get("jit(blocks)", 0) - before == 1
