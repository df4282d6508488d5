"""``cranejax export``: the C99 and Python code match cranejax's controller.

The exported ``step`` is driven with measurement sequences and compared with
what cranejax's controller output for the same samples:

- fast tests: random-walk measurement sequences (400 periods) against the JAX
  controller's own ``force``/``advance`` (``jax.lax.scan``), every law;
- slow tests: the measurement and applied-input sequences of 30 s float64
  closed-loop runs (quantised, noisy sensors; friction; saturation), every law,
  recorded by ``cranejax.export.record.closed_loop_sequences``.

``friction_swing`` runs with k_i / i_limit small enough that its integral
clamp is reached (asserted from the measurements alone, ``_integral_clamp``),
and once more with a nonzero dither on all three axes, each sign held for 3 samples and faded
below a swing peak of 0.5 rad (``friction_swing_dither``).

Bounds (docs/export.md): double, max |Δu| ≤ 1e-9 N (N·m); float,
max_k |Δu_k,i| ≤ 1e-4 · max_k |u_k,i| per axis; looser for the friction
feed-forward option (see the tests).
"""

import functools
import importlib.util
import math
import shutil
import subprocess

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import cranejax
from cranejax.export import export
from cranejax.export.record import closed_loop_sequences

CC = shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")
needs_cc = pytest.mark.skipif(CC is None, reason="no C compiler (cc, gcc or clang) on PATH; .ci/run installs gcc")
SWING = "docs/tuning/swing_laws"
TABLE_II = (0.036 * math.pi / 180, 1.3e-5, 6e-6, 0.045 * math.pi / 180, 0.045 * math.pi / 180)

HARNESS = r"""
#include <stdio.h>
#include "ctl.h"
int main(void)
{
    ctl_state s; ctl_real q0[5], qd[3], m[CTL_N_MEAS], u[3]; double x; int i;
    for (i = 0; i < 5; ++i) { if (scanf("%lf", &x) != 1) return 1; q0[i] = (ctl_real)x; }
    for (i = 0; i < 3; ++i) { if (scanf("%lf", &x) != 1) return 1; qd[i] = (ctl_real)x; }
    ctl_init(&s, q0, qd);
    for (;;) {
        for (i = 0; i < CTL_N_MEAS; ++i) { if (scanf("%lf", &x) != 1) return 0; m[i] = (ctl_real)x; }
        ctl_step(&s, m, u);
        printf("%.17g %.17g %.17g\n", (double)u[0], (double)u[1], (double)u[2]);
    }
}
"""


#: the cases of ``_controllers``, named here so that collecting the tests builds no controller
CASES = ("proposed_paper", "proposed_tuned_ff", "swing_feedback", "enhanced_coupling", "scheduled", "lqr",
         "friction_swing", "friction_swing_paper_opts", "friction_swing_dither")


@functools.cache
def _controllers() -> dict:
    """case → (controller, u_max) for every law, with the options varied (built once per process: the
    LQR's design compiles)."""
    paper_law = cranejax.load_controller(f"{SWING}/paper_law.json")
    cases = [
        ("proposed_paper", cranejax.AdaptiveController(), None),  # paper estimator and filter start
        ("proposed_tuned_ff", paper_law.replace(friction_feedforward=cranejax.PAPER_FRICTION), None),
        ("swing_feedback", cranejax.load_controller(f"{SWING}/swing_feedback.json"), (60.0, 40.0, 60.0)),
        ("enhanced_coupling", cranejax.load_controller(f"{SWING}/enhanced_coupling.json"), None),
        ("scheduled", cranejax.load_controller(f"{SWING}/scheduled.json"), None),
        ("lqr", cranejax.LQRController.design(), (60.0, 60.0, 60.0)),
        ("friction_swing", _friction_swing(), None),
        ("friction_swing_paper_opts", _friction_swing().replace(estimator="paper", filter_init="paper"),
         (40.0, 200.0, 60.0)),
        ("friction_swing_dither", _friction_swing().replace(dither=np.array([1.5, 60.0, -20.0]), dither_periods=3,
                                                            dither_gate=0.5, dither_tau=0.3), None),
    ]
    assert tuple(c[0] for c in cases) == CASES
    return {name: (controller, u_max) for name, controller, u_max in cases}


def _friction_swing():
    """The shipped robust file with non-default compensation and an integral
    whose clamp (0.5 rad·s, 0.2 m·s) a move reaches within a second or two."""
    c = cranejax.load_controller("docs/tuning/robust/friction_swing.json")
    return c.replace(f_c=np.array([2.0, 50.0, 30.0]), eps=np.array([0.004, 0.006, 0.01]),
                     k_i=np.array([4.0, 40.0]), i_limit=np.array([2.0, 8.0]))


def _integral_clamp(meas, target, k_i, i_limit, period=5e-3):
    """From the measurements alone (not the code under test): the samples at
    which the clamped integral I_a of (θs, x) sits at its bound i_limit/k_i,
    and the largest |Δu| (N·m, N) the clamp makes in −k_i·I_a against an
    unclamped integral, per axis."""
    e = np.asarray(meas)[:, :2] - np.asarray(target)[:2]
    lim = np.asarray(i_limit) / np.asarray(k_i)
    clamped, free = np.zeros(2), np.zeros(2)
    at_bound, gap = np.zeros(2, int), np.zeros(2)
    for e_k in e:  # I_a used at sample k is the one from before it
        at_bound += np.abs(clamped) >= lim
        gap = np.maximum(gap, np.abs(np.asarray(k_i) * (free - clamped)))
        clamped, free = np.clip(clamped + period * e_k, -lim, lim), free + period * e_k
    return at_bound, gap


def _build(tmp, controller, u_max):
    """Export into ``tmp``; compile the C in double and float; import the Python module."""
    export(controller, tmp, name="ctl", u_max=u_max)
    (tmp / "h.c").write_text(HARNESS)
    exes = {}
    for real in ("double", "float"):
        exe = tmp / f"ctl_{real}"
        subprocess.run([CC, "-std=c99", "-O2", "-Wall", "-Wextra", "-pedantic", "-Werror", f"-DCTL_REAL={real}",
                        "-o", str(exe), str(tmp / "h.c"), str(tmp / "ctl.c"), "-lm"], check=True, capture_output=True)
        exes[real] = exe
    spec = importlib.util.spec_from_file_location(f"ctl_{tmp.name}", tmp / "ctl.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return exes, mod


def _run_c(exe, q0, target, meas):
    rows = [" ".join(repr(float(v)) for v in list(q0) + list(target))]
    rows += [" ".join(repr(float(v)) for v in row) for row in meas]
    out = subprocess.run([str(exe)], input="\n".join(rows) + "\n", capture_output=True, text=True, check=True).stdout
    return np.array([[float(v) for v in line.split()] for line in out.splitlines()])


def _run_py(mod, q0, target, meas):
    state, us = mod.init(list(q0), list(target)), []
    for row in meas:
        state, u = mod.step(state, [float(v) for v in row])
        us.append(u)
    return np.array(us)


def _check(u_ref, exes, mod, q0, target, meas, double_abs=1e-9, float_rel=1e-4):
    assert np.all(np.isfinite(u_ref)) and np.max(np.abs(u_ref)) > 1.0  # a sequence that exercises the law
    peak = np.max(np.abs(u_ref), axis=0)
    u_d = _run_c(exes["double"], q0, target, meas)
    u_f = _run_c(exes["float"], q0, target, meas)
    u_p = _run_py(mod, q0, target, meas)
    assert u_d.shape == u_ref.shape == u_p.shape == u_f.shape
    err = {"c double": np.max(np.abs(u_d - u_ref)), "python": np.max(np.abs(u_p - u_ref)),
           "c float (rel)": np.max(np.abs(u_f - u_ref) / peak)}
    assert err["c double"] <= double_abs, err
    assert err["python"] <= double_abs, err
    if float_rel is not None:
        assert err["c float (rel)"] <= float_rel, err
    return err


def _reference(controller, q0, target, meas, period, u_max):
    """cranejax's controller on ``meas`` (N, 5|10): the sampled loop's control stage, in float64."""
    u_max = jnp.full(3, jnp.inf) if u_max is None else jnp.asarray(u_max, jnp.float64)
    rv = type(controller).reads_velocity

    def tick(cs, m):
        meas_ = cranejax.Measurement(q=m[:5], dq=m[5:] if rv else None)
        u = jnp.clip(controller.force(cs, meas_, target), -u_max, u_max)
        return controller.advance(cs, meas_, target, period), u

    cs0 = controller.init(jnp.asarray(q0), target)
    return np.asarray(jax.lax.scan(tick, cs0, jnp.asarray(meas))[1])


@pytest.mark.parametrize("case", CASES)
@needs_cc
def test_export_matches_controller_on_random_walks(case, tmp_path):
    """Every law (and the estimator, filter start, feed-forward and clamp
    options): C double / Python to 1e-9, C float to 1e-4 relative."""
    controller, u_max = _controllers()[case]
    rng = np.random.default_rng(7)
    n = 400
    q0 = np.array([0.0, 0.0, 0.3, 0.05, -0.05])
    target = np.array([math.pi / 4, 0.5, 0.5])
    steps = np.cumsum(rng.normal(0, [0.004, 0.002, 0.001, 0.004, 0.004], (n, 5)), axis=0)
    q = q0 + steps + np.linspace(0, 1, n)[:, None] * np.r_[target, 0, 0] * np.r_[1, 1, 0.4, 0, 0]
    meas = np.concatenate([q, np.gradient(q, 5e-3, axis=0)], axis=1) if controller.reads_velocity else q
    u_ref = _reference(controller, q0, jnp.asarray(target), meas, 5e-3, u_max)
    if case.startswith("friction_swing"):
        at_bound, gap = _integral_clamp(meas, target, controller.k_i, controller.i_limit)
        assert np.all(at_bound > 0) and np.all(gap > 0.1), (at_bound, gap)
    if case.endswith("_dither"):  # the dither is in the reference: w·d·(0, +1 ×3, −1 ×3, …) against the law without it
        u_off = _reference(controller.replace(dither=np.zeros(3)), q0, jnp.asarray(target), meas, 5e-3, u_max)
        k = np.arange(n)
        sign = np.where(k == 0, 0.0, np.where(((k - 1) // 3) % 2 == 0, 1.0, -1.0))
        peak = np.maximum.accumulate(np.r_[np.abs(q0[3:]).max(), np.abs(meas[:-1, 3:5]).max(axis=1)]
                                     * np.exp(k * 5e-3 / 0.3)) * np.exp(-k * 5e-3 / 0.3)  # E_k, decaying peak
        w = np.minimum(1.0, peak / 0.5)
        assert 0.05 < w.min() and w.max() < 1.0  # the fade acts on every sample after the first
        np.testing.assert_allclose(u_ref - u_off, (w * sign)[:, None] * np.array([1.5, 60.0, -20.0]), rtol=0,
                                   atol=1e-9)
    exes, mod = _build(tmp_path, controller, u_max)
    _check(u_ref, exes, mod, q0, target, meas, 1e-9, 5e-4 if case.endswith("_ff") else 1e-4)


@pytest.mark.slow
@pytest.mark.parametrize("case", CASES)
@needs_cc
def test_export_matches_closed_loop_30s(case, tmp_path):
    """30 s float64 closed loops of the simulator (Table II quantisation plus
    noise; friction for the feed-forward case; saturation where u_max is set):
    the exported code fed the recorded measurements reproduces the applied u."""
    controller, u_max = _controllers()[case]
    friction = case in ("proposed_paper", "proposed_tuned_ff") or case.startswith("friction_swing")
    plant = cranejax.CraneParams(friction=cranejax.PAPER_FRICTION) if friction else cranejax.CraneParams()
    sc = cranejax.scenario(plant=plant, start=(0.0, 0.0, 0.3, 0.1, -0.12), u_max=u_max or (math.inf,) * 3,
                           sensor_resolution=TABLE_II, sensor_noise_std=tuple(r / 2 for r in TABLE_II), seed=11)
    meas, u, q0, target = closed_loop_sequences(controller, sc, duration=30.0)
    assert meas.shape == (6000, 10 if controller.reads_velocity else 5)
    if case.startswith("friction_swing"):  # the clamp is reached on both axes and changes u far beyond the bounds
        at_bound, gap = _integral_clamp(meas, target, controller.k_i, controller.i_limit)
        assert np.all(at_bound >= 50) and np.all(gap > 0.1), (at_bound, gap)
    exes, mod = _build(tmp_path, controller, u_max)
    # The friction feed-forward f1·tanh(f2·v) at the virtual velocity v (trolley f1·f2 ≈ 2.9e5 N·s/m)
    # amplifies the rounding of v where v ≈ 0, as in a stall under friction: double agrees to 3.7e-8 N
    # (the rounding of the filter state, not the code), float is unusable there (docs/export.md).
    ff = case.endswith("_ff")
    err = _check(u, exes, mod, q0, target, meas, 1e-7 if ff else 1e-9, None if ff else 1e-4)
    print(case, err)


def test_export_cli_writes_four_files_and_refuses_bad_input(tmp_path, capsys):
    from cranejax.cli import main

    out = tmp_path / "rig"
    assert main(["export", "--gains", f"{SWING}/swing_feedback.json", "--out", str(out), "--name", "trolley"]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["trolley.c", "trolley.h", "trolley.md", "trolley.py"]
    sheet = (out / "trolley.md").read_text()
    assert "swing_feedback" in sheet and "0.005" in sheet and "k_swing" in sheet
    assert "| m_c | [0.5, 3.0] |" in sheet and "| friction | False |" in sheet  # the file's tuned_for record
    assert main(["export", "--gains", "docs/tuning/robust/friction_swing.json", "--out", str(out), "--name", "fs"]) == 0
    fs = (out / "fs.md").read_text()
    assert "Law: **friction_swing**" in fs and "| i_limit | 20, 20 | N·m on θs; N on x |" in fs
    assert "| eps | 0.005, 0.009429526445, 0.01715403936 | rad; m |" in fs and "|I_a| ≤ (20 rad·s, 4 m·s)" in fs
    assert "s->ia[i]" in (out / "fs.c").read_text() and "DITHER" not in (out / "fs.c").read_text()  # none: as before
    assert main(["export", "--gains", "docs/tuning/robust/friction_swing_dither.json", "--out", str(out),
                 "--name", "fd"]) == 0
    fd = (out / "fd.md").read_text()
    assert "| dither | 0, 76.04281529, 0 | N·m; N |" in fd and "| dither_periods | 4 | control periods per sign" in fd
    assert "then +1 for 4 sample(s), −1 for 4" in fd and "period 8·T_s = 0.04 s" in fd
    assert "s->dk" in (out / "fd.c").read_text() and "DITHER_PERIODS = 4.0" in (out / "fd.py").read_text()
    ff = cranejax.load_controller(f"{SWING}/paper_law.json").replace(friction_feedforward=cranejax.PAPER_FRICTION)
    export(ff, tmp_path / "ff", name="ff")
    assert "Build in double" in (tmp_path / "ff" / "ff.md").read_text()
    assert main(["export", "--gains", f"{SWING}/swing_feedback.json", "--out", str(out), "--name", "9bad"]) == 2
    assert main(["export", "--gains", f"{SWING}/swing_feedback.json", "--out", str(out), "--control-period", "-1"]) == 2
    assert main(["export", "--gains", str(tmp_path / "missing.json"), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 3 and err[0].startswith("cranejax export: error: --name") and "--control-period" in err[1]


def test_zoh_coefficients_are_the_simulators():
    """The precomputed transition reproduces AdaptiveController.advance exactly
    (deviation form) for the shipped swing-feedback gains."""
    from cranejax.export.spec import zoh_matrix

    c = cranejax.load_controller(f"{SWING}/swing_feedback.json")
    z = zoh_matrix(c.gains, 5e-3)
    target = jnp.asarray([0.7, 0.4, 0.5])
    meas = cranejax.Measurement(q=jnp.asarray([0.1, 0.2, 0.45, 0.0, 0.0]))
    st = c.init(jnp.asarray([0.0, 0.0, 0.3, 0.0, 0.0]), target).replace(qv=jnp.asarray([0.2, -0.1, 0.4]),
                                                                       xi=jnp.asarray([1.0, 2.0, -3.0]))
    new = c.advance(st, meas, target, 5e-3)
    g = c.gains
    qs = (g.kv1 * meas.q[:3] + g.kv2 * target) / (g.kv1 + g.kv2)
    dev = np.stack([np.asarray(st.qv - qs), np.asarray(st.xi - g.phi * qs)], -1)
    got = np.einsum("aij,aj->ai", z, dev) + np.stack([qs, g.phi * qs], -1)
    np.testing.assert_allclose(got, np.stack([new.qv, new.xi], -1), rtol=0, atol=1e-12)
