"""Derivatives of the friction stage and of friction steps (issue 24), float64.

The implicit friction stage v = z − c M(q)⁻¹ P f(Pᵀv) is differentiated by
the implicit function theorem (``cranejax.sim.friction``), not through its
Newton sweeps.  Its JVP and VJP are checked against central differences of
a converged solve, with respect to the explicit velocities z, the positions
q, the plant's m_t, J, m_c and the 9 friction parameters, in every regime
(one batch row each, so one compilation covers them all): sticking,
creeping near the knee, breakaway from rest, sliding, a start on tanh's
saturated branch beyond a root near its knee, and exactly v = 0.  Then a
window of plant steps (the fit's replay) against central differences of the
simulator itself, forward (``jax.jacfwd``) and reverse."""

from __future__ import annotations

import zlib
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import cranejax as cj
from cranejax.internal import friction as fr_mod
from cranejax.internal import plant_step

jax.config.update("jax_enable_x64", True)
F64 = jnp.float64
C = fr_mod.GAMMA * 1e-3  # a stage of the 1 ms step
CONVERGED = 25  # sweeps for the reference solve (the simulator uses NEWTON_ITERATIONS)
FR = cj.PAPER_FRICTION
BASE = cj.CraneParams(m_c=0.8, friction=FR)


def _regimes():
    """(names, q (5, R), z (5, R), guess (3, R)): one batch row per regime.
    Velocities in units of the trolley's Coulomb level c f₁/m_t and the
    hoist's c f₁ N₂₂; swing angles nonzero, so the three rows couple."""
    ut = C * FR.f1[1] / BASE.m_t
    uh = C * FR.f1[2] / BASE.m_c
    rows = {  # (trolley z, hoist z, slew z, trolley guess, hoist guess)
        "sticking": (0.4 * ut, -0.3 * uh, 0.01, 0.0, 0.0),
        "creeping": (0.97 * ut, 0.98 * uh, -0.02, 0.97 * ut, 0.98 * uh),
        "breakaway": (1.3 * ut, -1.6 * uh, 0.05, 0.0, 0.0),
        "sliding": (6.0 * ut, -9.0 * uh, 0.4, 6.0 * ut, -9.0 * uh),
        "saturated start": (0.9 * ut, 0.3 * uh, 0.0, 0.3 * ut, 1.5 * uh),
        "rest": (0.0, 0.0, 0.0, 0.0, 0.0),
    }
    names = list(rows)
    R = len(names)
    v = np.array([rows[n] for n in names]).T
    q = np.array([[0.3, 0.4, 0.5, 0.12, -0.07]] * R).T
    q[3, -1] = q[4, -1] = 0.0  # at rest exactly: no swing, so every row is exactly 0
    z = np.zeros((5, R))
    z[0], z[1], z[2], z[4] = v[2], v[0], v[1], 0.003 * (np.arange(R) != R - 1)
    guess = np.stack([z[0], v[3], v[4]])
    return names, jnp.asarray(q), jnp.asarray(z), jnp.asarray(guess)


NAMES, Q, Z, GUESS = _regimes()


def _plant(m_c, m_t, J, theta):
    """CraneParams with traced masses, inertia and friction θ (9,) = (f₁, f₂, f₃)
    (built by unflattening: validation is for user input, not tracers)."""
    return jax.tree.unflatten(jax.tree.structure(BASE), [m_c, m_t, J, BASE.g, BASE.l_min, BASE.l_max,
                                                         theta[:3], theta[3:6], theta[6:]])


def _params(x):
    """CraneParams from the differentiated inputs ``x`` (plant (3,) = m_t, J, m_c; theta (9,))."""
    m_t, J, m_c = x["plant"]
    return _plant(m_c, m_t, J, x["theta"])


def _stage(x, iterations):
    """The stage's (v (5, R), f (3, R)) as one (8, R) array."""
    p = _params(x)
    q = tuple(x["q"][i] for i in range(5))
    trig = (jnp.sin(q[3]), jnp.cos(q[3]), jnp.sin(q[4]), jnp.cos(q[4]))
    z = tuple(x["z"][i] for i in range(5))
    v, _, f = fr_mod.solve_friction(p, q, trig, z, C, tuple(GUESS[i] for i in range(3)), iterations=iterations)
    return jnp.concatenate([jnp.stack(v), jnp.stack(f)])


X0 = {"q": Q, "z": Z, "plant": jnp.asarray([BASE.m_t, BASE.J, BASE.m_c], F64),
      "theta": jnp.asarray(np.concatenate([FR.f1, FR.f2, FR.f3]), F64)}


def _direction(key, like, scale):
    return jax.tree.map(lambda x, s: s * jax.random.normal(key, x.shape, F64), like, scale)


#: each input group's direction scale: the FD step is 1e-6 of it
SCALES = {"q": 0.1, "z": 1e-3, "plant": jnp.asarray([8.0, 6.8, 0.8]), "theta": X0["theta"]}


@pytest.fixture(scope="module")
def stage_fns():
    f = jax.jit(lambda x: _stage(x, CONVERGED))
    jvp = jax.jit(lambda x, d: jax.jvp(lambda y: _stage(y, CONVERGED), (x,), (d,)))
    vjp = jax.jit(lambda x, u: jax.vjp(lambda y: _stage(y, CONVERGED), x)[1](u)[0])
    return f, jvp, vjp


def _group_direction(group, key):
    zero = jax.tree.map(jnp.zeros_like, X0)
    d = dict(zero)
    d[group] = _direction(key, X0[group], SCALES[group])
    return d


def _central(f, x, d, h=1e-6):
    plus = jax.tree.map(lambda a, b: a + h * b, x, d)
    minus = jax.tree.map(lambda a, b: a - h * b, x, d)
    return (f(plus) - f(minus)) / (2 * h)


def test_stage_regimes_are_the_ones_named(stage_fns):
    """The rows are in the regimes they are named after (f₂v of the trolley
    and hoist rows), so the derivative tests below cover them."""
    out = np.asarray(stage_fns[0](X0))
    f2v = np.abs(np.asarray(FR.f2)[1:, None] * out[1:3])
    i = {n: k for k, n in enumerate(NAMES)}
    assert np.all(f2v[:, i["sticking"]] < 0.5)
    assert np.all((f2v[:, i["creeping"]] > 0.5) & (f2v[:, i["creeping"]] < 4))
    assert np.all(f2v[:, i["breakaway"]] > 2) and np.all(f2v[:, i["sliding"]] > 10)
    assert np.all(f2v[:, i["saturated start"]] < 2)
    assert np.all(out[:, i["rest"]] == 0.0)


@pytest.mark.parametrize("group", ["z", "q", "plant", "theta"])
def test_stage_jvp_matches_central_differences(group, stage_fns):
    """JVP of (v, f) along a random direction of one input group equals the
    central difference of the converged solve, ≤ 1e-6 relative per regime
    (row), and is finite (also at v = 0 exactly)."""
    f, jvp, _ = stage_fns
    d = _group_direction(group, jax.random.PRNGKey(zlib.crc32(group.encode()) % 1000))  # not hash(): salted per process
    _, t = jvp(X0, d)
    fd = _central(f, X0, d)
    t, fd = np.asarray(t), np.asarray(fd)
    assert np.all(np.isfinite(t))
    for k, name in enumerate(NAMES):
        ref = np.linalg.norm(fd[:, k])
        err = np.linalg.norm(t[:, k] - fd[:, k])
        print(f"{group} {name}: |jvp| {np.linalg.norm(t[:, k]):.3e}, rel err {err / max(ref, 1e-300):.1e}")
        assert err <= 1e-6 * ref or (ref == 0.0 and err == 0.0), name


def test_stage_vjp_is_the_transpose_and_matches_central_differences(stage_fns):
    """VJP with a random cotangent u: ⟨vjp(u), d⟩ = ⟨u, jvp(d)⟩ to rounding
    and = ⟨u, central difference along d⟩ to 1e-6, for every input group;
    every cotangent finite (a row exactly at rest included)."""
    f, jvp, vjp = stage_fns
    u = jax.random.normal(jax.random.PRNGKey(7), (8, len(NAMES)), F64)
    g = vjp(X0, u)
    assert all(np.all(np.isfinite(np.asarray(x))) for x in jax.tree.leaves(g))
    dot = lambda a, b: sum(float(jnp.vdot(x, y)) for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)))
    for group in SCALES:
        d = _group_direction(group, jax.random.PRNGKey(11))
        lhs, rhs = dot(g, d), float(jnp.vdot(u, jvp(X0, d)[1]))
        fd = float(jnp.vdot(u, _central(f, X0, d)))
        print(f"{group}: vjp·d {lhs:.9e}, u·jvp {rhs:.9e}, u·fd {fd:.9e}")
        assert abs(lhs - rhs) <= 1e-12 * abs(rhs)
        assert abs(lhs - fd) <= 1e-6 * abs(fd)


# --- a window of plant steps: the simulator itself, 3 sweeps per stage ------

WINDOW = 4  # control periods of 5 plant steps of 1 ms


def _window(x):
    """Positions and velocities (WINDOW, 10) at each period's end of a replay
    with held inputs from a start where the trolley slides to a stop, the
    hoist breaks away and the slew creeps; ``x`` = (q0, dq0, theta)."""
    p = _plant(BASE.m_c, BASE.m_t, BASE.J, x["theta"])
    u = jnp.asarray([[20.0, 10.0, -12.0], [20.0, -5.0, -20.0], [35.0, -60.0, 0.0], [35.0, 20.0, -7.8]], F64)

    def period(y, ui):
        def step(y, _):
            return plant_step(p, y[0], y[1], ui, 1e-3), None

        y, _ = jax.lax.scan(step, y, None, length=5)
        return y, jnp.concatenate(y)

    return jax.lax.scan(period, (x["q0"], x["dq0"]), u)[1]


W0 = {"q0": jnp.asarray([0.1, 0.3, 0.4, 0.05, -0.03], F64), "dq0": jnp.asarray([0.0, 0.04, 0.0, 0.1, 0.0], F64),
      "theta": X0["theta"]}


def _window_fns(iterations, reverse=True):
    """(replay, its jacfwd, its VJP or None), traced with ``iterations`` sweeps
    per friction stage (the simulator's ``solve_friction`` patched for the
    trace); ``reverse=False``: no VJP (not compiled)."""
    window = lambda x: _window(x)  # a new function: no trace shared with another sweep count
    # the replay's values and its jacfwd from one compiled program (the values as jacfwd's aux output: the primal
    # of the JVP, bit-identical to the replay compiled alone, measured), one compilation of the window fewer
    both = jax.jit(jax.jacfwd(lambda x: (lambda y: (y, y))(window(x)), has_aux=True))
    vjp = jax.jit(lambda x, u: jax.vjp(window, x)[1](u)[0])
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(fr_mod, "solve_friction", partial(fr_mod.solve_friction, iterations=iterations))
        both(W0)  # trace now, under the patch
        if reverse:
            vjp(W0, jnp.zeros((WINDOW, 10), F64))
    return (lambda x: both(x)[1]), (lambda x: both(x)[0]), vjp if reverse else None


def _window_errors(fns):
    """Relative error of each column of jacfwd against central differences,
    {(input, index): error}, for the columns above the difference's rounding
    floor (ε·|output|/step: the hoist's f₃ moves the window by ~1e-12 only)."""
    f, jac, _ = fns
    J, out = jac(W0), np.asarray(f(W0))
    errs = {}
    for key, x in W0.items():
        Jk = np.asarray(J[key])
        assert np.all(np.isfinite(Jk))
        for j in range(x.shape[0]):
            h = 1e-6 * max(abs(float(x[j])), 0.1 if key != "theta" else 1.0)
            e = jnp.zeros_like(x).at[j].set(h)
            fd = np.asarray((f({**W0, key: x + e}) - f({**W0, key: x - e})) / (2 * h))
            floor = np.finfo(np.float64).eps * np.linalg.norm(out) / h
            if np.linalg.norm(fd) < 1e5 * floor:
                print(f"d window / d {key}[{j}]: |fd| {np.linalg.norm(fd):.1e} below 1e5 × rounding floor, skipped")
                continue
            errs[key, j] = np.linalg.norm(Jk[..., j] - fd) / np.linalg.norm(fd)
            print(f"d window / d {key}[{j}]: rel err {errs[key, j]:.1e}")
    return errs


@pytest.mark.slow
def test_window_jacfwd_matches_central_differences_with_converged_sweeps():
    """With 10 sweeps per stage (converged: the simulator's values to
    rounding), ``jax.jacfwd`` of the replay w.r.t. the 9 friction parameters
    and the start equals central differences, ≤ 1e-6 relative per column
    (measured 2026-12-21: ≤ 9.9e-7, 17 columns; the slew's and hoist's f₃
    move this window too little for a difference to resolve),
    through a stop and a breakaway of the trolley and a creeping hoist."""
    errs = _window_errors(_window_fns(10, reverse=False))  # forward mode only: no VJP compiled
    assert len(errs) >= 17 and max(errs.values()) <= 1e-6, {k: v for k, v in errs.items() if v > 1e-6}


@pytest.mark.slow
def test_window_jacfwd_of_the_simulator_differs_by_the_newton_residual_only():
    """With the simulator's ``NEWTON_ITERATIONS`` = 3 sweeps the replay's
    values are those of sweeps that have not fully converged in the knee
    passages (the trolley stops and breaks away in this window), and the
    implicit-function derivative is that of the exact root: against central
    differences of the 3-sweep map it differs by the Newton residual's
    derivative.  Measured 2026-12-21: worst columns trolley and hoist f₁
    1.1e-4, trolley start velocity 2.5e-5 (the same column 5.6e-10 with 10
    sweeps), the rest ≤ 1e-6.  Reverse mode equals forward mode to rounding."""
    fns = _window_fns(fr_mod.NEWTON_ITERATIONS)
    errs = _window_errors(fns)
    assert len(errs) >= 17 and max(errs.values()) <= 3e-4, {k: v for k, v in errs.items() if v > 3e-4}
    _, jac, vjp = fns
    J = jac(W0)
    u = jax.random.normal(jax.random.PRNGKey(5), (WINDOW, 10), F64)
    g = vjp(W0, u)
    for key in W0:
        np.testing.assert_allclose(np.asarray(g[key]), np.einsum("ti,ti...->...", np.asarray(u), np.asarray(J[key])),
                                   rtol=1e-9, atol=1e-12 * float(np.abs(np.asarray(g[key])).max()))




@pytest.mark.slow  # four compilations of friction steps: 112 s under -n 2 at load 3-8 (2026-12-24), out of the quick subset
def test_rematerialised_step_keeps_values_bit_identical(monkeypatch):
    """The friction step runs under ``jax.checkpoint`` (nothing saved,
    ``prevent_cse`` off: ``friction._rematerialised``), which only changes
    what reverse mode keeps: reverse mode traces the checkpoint, and two
    plant steps' values (a ``lax.scan`` of them) are bit-identical to the
    step without it.  (With ``prevent_cse`` on, XLA fused the forward
    differently and values moved by ~5e-16 on 2026-12-21; on 2026-12-24 they
    were bit-equal either way, so this test no longer tells the two settings
    apart: a step that changes its values, e.g. scaled by 1 + 2⁻⁵², fails it.)  That the
    rematerialised VJP is right is checked by the window tests above (VJP
    against the transposed ``jacfwd``, which ``jax.checkpoint`` leaves alone)."""

    forces = jnp.asarray([[20.0, 10.0, -12.0], [35.0, -60.0, 0.0]], F64)  # the trolley slides, then reverses

    def two_steps(x, scan):
        """The two steps unrolled (``scan=False``: a checkpoint per step in the pullback's trace) or as a
        ``lax.scan`` of the steps, the library's form (``plant_steps_rows``), one step body compiled once:
        the values are compared on that (compiled in 3.3 s against 5.9 s unrolled, measured 2026-12-24)."""
        p = _plant(BASE.m_c, BASE.m_t, BASE.J, x["theta"])
        if scan:
            step = lambda y, force: (plant_step(p, y[0], y[1], force, 1e-3), None)
            q, dq = jax.lax.scan(step, (x["q0"], x["dq0"]), forces)[0]
        else:
            q, dq = x["q0"], x["dq0"]
            for force in forces:
                q, dq = plant_step(p, q, dq, force, 1e-3)
        return jnp.concatenate([q, dq])

    def run():
        fn = lambda x, scan=False: two_steps(x, scan)  # a new function: traced again under the patch
        pullback = str(jax.make_jaxpr(lambda x: jax.vjp(fn, x)[1](jnp.ones(10, F64)))(W0))
        return np.asarray(jax.jit(partial(fn, scan=True))(W0)), pullback.count("differentiated=True")

    value, marks = run()
    monkeypatch.setattr(fr_mod, "_rematerialised", lambda step: step)
    value0, marks0 = run()
    assert np.array_equal(value, value0)
    assert marks >= 2 and marks0 == 0, (marks, marks0)
