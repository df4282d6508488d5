"""Measurement delay, actuator lag and rate limits in the sampled loop."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import same_leaves
from scipy.integrate import solve_ivp
from test_simulate import (
    FAST_FILTER,
    _exact_filter_maps,
    _gains_arrays,
    _independent_law,
    _independent_plant,
)

import cranejax as cj
from cranejax.control.base import Measurement

F64 = jnp.float64


def _independent_delayed_lagged_loop(gains, m_c, q0, target, seconds, period, delay, tau, rate):
    """The sampled-data loop with delay and actuator dynamics, written
    independently in NumPy/SciPy: at instant k the law reads the positions
    sampled at instant max(k − delay, 0); its command u_c is held over the
    period while scipy's DOP853 (rtol = atol = 1e-12) integrates the plant
    together with the applied input u_a' = clip((u_c − u_a)/τ, −r, r)
    (u_a(0) = the first command); the filter of eq. (6) is advanced exactly
    (expm, sample held).  Positions (5,) and u_a (3,) at whole ``seconds``."""
    p = cj.CraneParams(m_c=m_c)
    G = _gains_arrays(gains)
    qd = np.asarray(target, dtype=float)
    E = _exact_filter_maps(G, period)
    tau, rate = np.asarray(tau, float), np.asarray(rate, float)
    z = np.concatenate([q0, np.zeros(5)])
    qv, xi, I, l0 = np.array([0.0, 0.0, q0[2]]), np.zeros(3), 0.0, q0[2]
    samples = []  # positions at every control instant
    ua = None
    per_second = round(1.0 / period)
    out_q, out_u = [z[:5].copy()], []
    for k in range(round(seconds[-1] / period)):
        samples.append(z[:5].copy())
        q = samples[max(k - delay, 0)]
        u, s = _independent_law(G, q, qv, xi, I, qd, l0)
        if ua is None:
            ua = u.copy()
            out_u.append(ua.copy())
        w = G["kv1"] * s + G["kv2"] * qd
        nxt = np.array([E[i] @ np.array([qv[i], xi[i], w[i]]) for i in range(3)])
        qv, xi, I = nxt[:, 0], nxt[:, 1], I + period * (q[2] - qd[2])

        def rhs(_, y, u=u):
            a = y[10:]
            return np.concatenate([y[5:10], _independent_plant(p, y[:5], y[5:10], a),
                                   np.clip((u - a) / tau, -rate, rate)])

        sol = solve_ivp(rhs, (0.0, period), np.concatenate([z, ua]), method="DOP853", rtol=1e-12, atol=1e-12)
        z, ua = sol.y[:10, -1], sol.y[10:, -1]
        if (k + 1) % per_second == 0:
            out_q.append(z[:5].copy())
            out_u.append(ua.copy())
    return np.array(out_q), np.array(out_u)


@pytest.mark.slow
@pytest.mark.parametrize("rate", [(np.inf,) * 3, (150.0, 400.0, 3000.0)], ids=["lag", "lag+rate"])
def test_delay_lag_rate_match_independent_sampled_loop(rate):
    """Delay 2 periods, lags 30/25/12 ms (and rate limits that bind on every
    axis), float64: cranejax's sampled loop against the independent one at
    each whole second of a 3 s move with a heavy swinging cargo.

    The applied input is exact at every RK4 stage, but the plant's RK4 sees
    an input that changes on the lag's time scale: its error is O(dt⁴/τ⁴)
    (measured 1.4e-8 at dt = 1 ms, 8e-10 at 0.5 ms: fourth order), so the
    1e-9 match is asserted at dt = 0.25 ms and the default 1 ms is held to 1e-7."""
    period, delay = 0.005, 2
    tau = (0.03, 0.025, 0.012)
    start, target, mass = (0.0, 0.1, 0.3, 0.1, -0.15), (0.6, 0.45, 0.5), 2.0
    sc = cj.scenario(m_c=mass, start=start, target=target, delay=delay, actuator_lag=tau, rate_limit=rate)
    ctrl = cj.AdaptiveController(gains=FAST_FILTER)
    seconds = np.arange(4, dtype=float)
    ref_q, ref_u = _independent_delayed_lagged_loop(FAST_FILTER, mass, np.asarray(start, float), target, seconds,
                                                   period, delay, tau, rate)
    errs = {}
    for dt, tol in ((1e-3, 1e-7), (2.5e-4, 1e-9)):
        tr = cj.simulate(ctrl, sc, duration=3.0, dt=dt, control_period=period, dtype=F64, record_every=1.0)
        assert not bool(tr.failed)
        err = np.abs(np.asarray(tr.q) - ref_q).max()
        err_u = np.abs(np.asarray(tr.u) - ref_u).max() / np.abs(ref_u).max()
        errs[dt] = (err, err_u, tol)
    print("max |cranejax − independent| (q, relative u_a):", errs)
    # the features matter: the same move without them (no delay, no lag, no rate limit: inert in the program
    # the 1 ms run above compiled, so none compiled for it) is far from the reference
    off = cj.scenario(m_c=mass, start=start, target=target, delay=0, actuator_lag=(0.0,) * 3, rate_limit=(np.inf,) * 3)
    plain = cj.simulate(ctrl, off, duration=3.0, control_period=period, dtype=F64, record_every=1.0)
    assert np.abs(np.asarray(plain.q) - ref_q).max() > 1e-3
    for dt, (err, err_u, tol) in errs.items():
        assert err < tol and err_u < tol, (dt, err, err_u)


@pytest.fixture(scope="module")
def plain_run():
    ctrl = cj.AdaptiveController(gains=FAST_FILTER)
    sc = cj.scenario(m_c=1.4, sensor_resolution=(6e-4, 1.3e-5, 6e-6, 8e-4, 8e-4), sensor_noise_std=(1e-4,) * 5)
    return ctrl, sc, cj.simulate(ctrl, sc, duration=1.0)



def test_off_is_bit_identical(plain_run):
    """No delay (None or 0) and no actuator dynamics: the arrays equal (==)
    those of a run without the features, float32, with sensors on."""
    ctrl, sc, ref = plain_run
    for kw in ({"delay": 0}, {"delay": None, "actuator_lag": None, "rate_limit": None}):
        tr = cj.simulate(ctrl, sc.replace(**kw), duration=1.0)
        assert same_leaves(tr, ref), kw


def test_delay_reads_an_older_sample():
    """With delay d and a static law, the command at instant k is the
    delay-free law's command on the sample of instant k − d; d = 1 in a
    batch beside d = 0 and d = 3 (per-scenario delays)."""
    ctrl = cj.build_controller("lqr")
    scs = cj.stack_scenarios([cj.scenario(delay=d) for d in (0, 1, 3)])
    tr = cj.simulate(ctrl, scs, duration=0.2, record_every=0.005, dtype=F64)
    q, dq, u = (np.asarray(x) for x in (tr.q, tr.dq, tr.u))
    for b, d in enumerate((0, 1, 3)):
        for k in (5, 17, 30):
            meas = Measurement(q=jnp.asarray(q[b, k - d]), dq=jnp.asarray(dq[b, k - d]))
            expect = np.asarray(ctrl.force(None, meas, jnp.asarray(scs.target[b])))
            np.testing.assert_allclose(u[b, k], expect, rtol=1e-12, atol=1e-9)


def test_lag_and_rate_bounds_applied_input():
    """The recorded (applied) input never moves faster than the rate limit,
    and a lag delays the response to a step command."""
    ctrl = cj.build_controller("lqr")
    r = np.array([20.0, 50.0, 400.0])
    sc = cj.scenario(actuator_lag=(0.05, 0.05, 0.02), rate_limit=r)
    tr = cj.simulate(ctrl, sc, duration=2.0, record_every=0.005, dtype=F64)
    du = np.abs(np.diff(np.asarray(tr.u), axis=0)) / 0.005
    assert (du <= r * (1 + 1e-9)).all()
    assert (du.max(axis=0) > 0.9 * r).any()  # the limit binds somewhere


def test_a_batch_with_lags_and_no_rate_limit_simulates():
    """``scenarios_from_arrays`` with a (B, 3) ``actuator_lag`` and no
    ``rate_limit``: the unlimited rate takes the batch's shape, and each row
    runs as its own single scenario.  Before the fix the rate limit was an
    unbatched (3,) leaf and ``simulate`` failed in vmap (mutation that fails
    it: ``np.full(3, np.inf)`` for the missing rate limit)."""
    ctrl = cj.build_controller("lqr")
    lag = np.array([[0.05, 0.05, 0.02], [0.01, 0.02, 0.0]])
    sc = cj.scenarios_from_arrays(actuator_lag=lag)
    assert np.shape(sc.rate_limit) == (2, 3) and np.isinf(sc.rate_limit).all()
    tr = cj.simulate(ctrl, sc, duration=0.2, dtype=F64)
    for b in range(2):
        one = cj.simulate(ctrl, cj.scenario(actuator_lag=lag[b]), duration=0.2, dtype=F64)
        np.testing.assert_allclose(np.asarray(tr.q[b]), np.asarray(one.q), rtol=1e-10, atol=1e-12)


def test_bad_values_are_one_line_errors():
    with pytest.raises(ValueError, match="delay must be a whole number"):
        cj.scenario(delay=1.5)
    with pytest.raises(ValueError, match="rate_limit .* needs actuator_lag > 0"):
        cj.scenario(rate_limit=(1.0, np.inf, np.inf))
    with pytest.raises(ValueError, match="actuator_lag must be >= 0"):
        cj.scenario(actuator_lag=(-0.1, 0, 0))
    with pytest.raises(ValueError, match="actuator_lag must be 0 .* or >= dt"):
        cj.simulate(cj.build_controller("lqr"), cj.scenario(actuator_lag=(1e-4, 0, 0)), duration=0.1)
    with pytest.raises(ValueError, match="delay needs sampled control"):
        cj.simulate(cj.build_controller("lqr"), cj.scenario(delay=1), duration=0.1, continuous=True)


@pytest.mark.slow  # 45-94 s under -n 2 on the loaded 2-core machine (2026-12-21): out of the quick subset
def test_gradient_through_lag_is_finite_and_matches_differences():
    """d(final trolley error)/dτ_x through the lagged loop against central differences."""
    ctrl = cj.build_controller("lqr")

    def final_x(tau_x):
        sc = cj.scenario(actuator_lag=(0.02, 0.02, 0.02))
        sc = sc.replace(actuator_lag=jnp.stack([jnp.asarray(0.02, F64), tau_x, jnp.asarray(0.02, F64)]))
        return cj.simulate(ctrl, sc, duration=0.5, dtype=F64).q[-1, 1]

    # the gradient and the differences' values from one compiled program (no forward rollout compiled apart)
    value_and_grad = jax.jit(jax.value_and_grad(final_x))
    g = float(value_and_grad(jnp.asarray(0.03, F64))[1])
    h = 1e-5
    f = lambda tau: float(value_and_grad(jnp.asarray(tau, F64))[0])
    fd = (f(0.03 + h) - f(0.03 - h)) / (2 * h)
    assert np.isfinite(g) and abs(g - fd) <= 1e-5 * max(1.0, abs(fd)), (g, fd)


@pytest.mark.slow  # 45-94 s under -n 2 on the loaded 2-core machine (2026-12-21): out of the quick subset
def test_gradient_finite_with_a_failed_lagged_scenario():
    """A lagged, delayed scenario that fails beside one that does not: the batch gradient stays finite.  The
    failed row stays finite (it fails a limit), so this does not test the finite-cotangent guard:
    test_simulate.py::test_gradient_finite_with_failed_scenario does, with a row that overflows."""
    ctrl = cj.AdaptiveController(gains=cj.DAMPED_GAINS)
    scs = cj.stack_scenarios([cj.scenario(delay=1, actuator_lag=(0.02, 0.02, 0.02)),
                              cj.scenario(delay=1, actuator_lag=(0.0, 0.0, 0.0))])

    def loss(c):
        tr = cj.simulate(c, scs, duration=1.0, dtype=F64)
        return jnp.sum(jnp.where(tr.failed[:, None], 0.0, tr.q[:, -1, 1])), tr.failed

    # the failure flags of the differentiated run itself (its aux output), not of a forward run compiled apart
    g, failed = jax.grad(loss, has_aux=True)(ctrl)
    assert np.asarray(failed).tolist() == [True, False]
    leaves = [np.asarray(x) for x in jax.tree.leaves(g)]
    assert all(np.isfinite(x).all() for x in leaves) and max(np.abs(x).max() for x in leaves) > 0
