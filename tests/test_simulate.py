"""Closed-loop simulation: batching, precision, failures, accuracy."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import radau_refs
from scipy.integrate import solve_ivp
from test_dynamics import paper_equations, paper_mass_matrix

import cranejax as cj
from cranejax.common.units import RAD_PER_DEG

F64 = jnp.float64
DAMPED = cj.DAMPED_GAINS


def _scenarios():
    return [
        cj.scenario(),
        cj.scenario(m_c=1.7, target=(0.3, 0.4, 0.6)),
        cj.scenario(m_c=0.6, start=(0.1, 0.1, 0.4, 0.1, -0.1), kick_time=0.5, kick_dq=(0, 0, 0, 0.3, -0.2)),
    ]


def test_batch_equals_loop_of_singles():
    ctrl = cj.AdaptiveController(gains=DAMPED)
    singles = _scenarios()
    batch = cj.stack_scenarios(singles)
    tb = cj.simulate(ctrl, batch, duration=1.0, dtype=F64)
    assert tb.q.shape == (3, 101, 5) and tb.t.shape == (101,)
    for i, sc in enumerate(singles):
        ts = cj.simulate(ctrl, sc, duration=1.0, dtype=F64)
        np.testing.assert_allclose(tb.q[i], ts.q, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(tb.m_hat[i], ts.m_hat, rtol=1e-12, atol=1e-12)


def test_float32_vs_float64_drift():
    """Reported, and bounded: float32 stays within 1e-3 of float64 over 5 s."""
    ctrl = cj.AdaptiveController(gains=DAMPED)
    t32 = cj.simulate(ctrl, cj.scenario(), duration=5.0, dtype=jnp.float32)
    t64 = cj.simulate(ctrl, cj.scenario(), duration=5.0, dtype=F64)
    assert t32.q.dtype == jnp.float32 and t64.q.dtype == jnp.float64
    drift = np.abs(np.asarray(t32.q, dtype=float) - np.asarray(t64.q)).max(axis=0)
    print("max |float32 − float64| over 5 s per coordinate:", drift)
    assert drift.max() < 1e-3


@pytest.fixture(scope="module")
def failing_batch():
    """Scenario 1 gets a knock so large that the cargo flips past 90°."""
    scs = _scenarios()
    scs[1] = cj.scenario(m_c=1.7, target=(0.3, 0.4, 0.6), kick_time=0.2, kick_dq=(0, 0, 0, 25.0, 0))
    return scs


def test_failed_scenario_is_frozen_and_isolated(failing_batch):
    ctrl = cj.AdaptiveController(gains=DAMPED)
    tb = cj.simulate(ctrl, cj.stack_scenarios(failing_batch), duration=1.0, dtype=F64)
    np.testing.assert_array_equal(np.asarray(tb.failed), [False, True, False])
    np.testing.assert_array_equal(np.asarray(tb.fail_reason), [0, 3, 0])  # the swing reached 90°
    assert 0.2 < float(tb.fail_time[1]) < 0.6
    assert np.isinf(np.asarray(tb.fail_time)[[0, 2]]).all()
    assert np.isfinite(np.asarray(tb.q)).all() and np.isfinite(np.asarray(tb.u)).all()
    # frozen after failure
    k = int(np.searchsorted(tb.t, float(tb.fail_time[1]))) + 1
    np.testing.assert_array_equal(tb.q[1, k:], np.broadcast_to(tb.q[1, -1], tb.q[1, k:].shape))
    # the others are unaffected
    for i in (0, 2):
        ts = cj.simulate(ctrl, failing_batch[i], duration=1.0, dtype=F64)
        np.testing.assert_allclose(tb.q[i], ts.q, rtol=1e-12, atol=1e-12)


def test_fail_reason_names_the_first_broken_bound():
    """A cable kicked out through l_max is reason 2; a non-finite state is
    reason 1 even when it is also out of bounds; a healthy state is 0."""
    ctrl = cj.AdaptiveController(gains=DAMPED)
    cable = cj.scenario(kick_time=0.1, kick_dq=(0, 0, 20.0, 0, 0))  # hoist payout at 20 m/s from l = 0.3 m
    tr = cj.simulate(ctrl, cable, duration=0.5, dtype=F64)
    assert bool(tr.failed) and int(tr.fail_reason) == 2, cj.FAIL_REASONS[int(tr.fail_reason)]
    assert cj.FAIL_REASONS[2].startswith("cable")
    assert float(np.max(tr.q[:, 2])) < cable.plant.l_max  # frozen before it left
    from cranejax.internal import failure_code as _failure

    sc = cj.scenario()
    cs = ctrl.init(sc.q0, sc.target)
    nan_and_out = jnp.asarray([0.0, 0.0, 5.0, jnp.nan, 0.0])
    assert int(_failure(sc, nan_and_out, sc.dq0, cs)) == 1
    assert int(_failure(sc, jnp.asarray([0.0, 0.0, 0.5, 1.6, 0.0]), sc.dq0, cs)) == 3
    assert int(_failure(sc, sc.q0, sc.dq0, cs)) == 0


@pytest.mark.slow
def test_gradient_finite_with_failed_scenario(failing_batch):
    """The batch of ``failing_batch`` (one row flips past 90°: finite, frozen) plus a row whose kick of 1e200 rad/s
    overflows its state to non-finite values: the gradient of the healthy rows' cost is finite and equals the
    gradient of the same cost on the healthy rows alone (the failed rows add nothing).  Without the finite-cotangent
    guard (``rollout._finite_grad_bwd`` returning its cotangents unchanged) the overflowing row's backward pass
    (0 × ∞) makes every gain's gradient NaN (seen failing); the row that only flips does not need the guard."""
    overflow = cj.scenario(m_c=1.0, kick_time=0.2, kick_dq=(0, 0, 0, 1e200, 0))
    batch, healthy = cj.stack_scenarios([*failing_batch, overflow]), cj.stack_scenarios(failing_batch[::2])

    def cost(gains, scs):
        tr = cj.simulate(cj.AdaptiveController(gains=gains), scs, duration=1.0, dtype=F64, record_every=0.05)
        per = jnp.mean(tr.q[..., 3] ** 2 + tr.q[..., 4] ** 2, axis=-1)
        return jnp.sum(jnp.where(tr.failed, 0.0, per)), (tr.failed, tr.fail_reason)

    grad = jax.jit(jax.grad(cost, has_aux=True))
    g0 = jax.tree.map(jnp.asarray, DAMPED)
    g, (failed, reason) = grad(g0, batch)
    assert np.asarray(failed).tolist() == [False, True, False, True]
    assert int(reason[3]) == 1  # the overflowing row failed as non-finite
    g_ok, (failed_ok, _) = grad(g0, healthy)
    assert not np.asarray(failed_ok).any()
    leaves, leaves_ok = jax.tree.leaves(g), jax.tree.leaves(g_ok)
    assert all(np.isfinite(np.asarray(x)).all() for x in leaves)
    assert max(float(jnp.abs(x).max()) for x in leaves) > 0
    for x, y in zip(leaves, leaves_ok, strict=True):
        np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=1e-10, atol=1e-15)


def _independent_law(G, q, qv, xi, I, qd, l0, k_swing=(0.0, 0.0), lam=(0.0, 0.0)):
    """(u (3,), filter input s (3,)) of the law written out from the paper's
    equations in NumPy: eqs. (10)–(12) with the barrier of eq. (15) and the
    estimator of eq. (14), on the signals s = (θs + λ0 θ2, x + λ1 θ1, l)
    (λ = 0: the paper's), plus the swing feedback (k_θ2→τs θ2, k_θ1→Fx θ1)."""
    g, lm, lM = 9.8, 0.01, 1.0
    s = q[:3] + np.array([lam[0] * q[4], lam[1] * q[3], 0.0])
    e = s - qd
    el, l = e[2], q[2]
    a, b = math.atan(l - lm), math.atan(lM - l)
    y = -G["kl"] * (b / (1 + (l - lm) ** 2) - a / (1 + (lM - l) ** 2)) / (a * a * b * b) * el**2 + 2 * G["kl"] * el / (a * b)
    m_hat = g * (l - l0) / G["km1"] + G["km2"] * I**2 / (1 + I**2) * el
    u = -G["kp"] * e + G["kv1"] * (qv - s) + np.array([k_swing[0] * q[4], k_swing[1] * q[3], 0.0])
    u[2] += -y - m_hat * g
    return u, s


def _independent_plant(p, q, dq, u):
    """q̈ of the corrected printed plant (Appendix B M(q), eqs. 50–54)."""
    U = np.concatenate([u, [0.0, 0.0]])
    return np.linalg.solve(paper_mass_matrix(p, q), U - paper_equations(p, q, dq, np.zeros(5)))


def _gains_arrays(gains):
    return {k: np.asarray(v, dtype=float) for k, v in gains.to_dict().items()}


def _independent_closed_loop(gains, m_c, q0, target, t_eval):
    """NumPy closed loop of the printed law on the corrected printed plant
    (Appendix B M(q), eqs. 50–54), integrated by scipy's DOP853 at 1e-12."""
    p = cj.CraneParams(m_c=m_c)
    G = _gains_arrays(gains)
    qd = np.asarray(target, dtype=float)
    l0 = q0[2]

    def rhs(_, z):
        q, dq, qv, xi, I = z[:5], z[5:10], z[10:13], z[13:16], z[16]
        u, qa = _independent_law(G, q, qv, xi, I, qd, l0)
        dqv = (xi - G["phi"] * qv) / G["mv"]
        dxi = -(G["kv1"] + G["kv2"]) * qv + G["kv1"] * qa + G["kv2"] * qd
        return np.concatenate([dq, _independent_plant(p, q, dq, u), dqv, dxi, [q[2] - qd[2]]])

    z0 = np.concatenate([q0, np.zeros(5), [0.0, 0.0, q0[2]], np.zeros(3), [0.0]])
    sol = solve_ivp(rhs, (0, t_eval[-1]), z0, method="DOP853", rtol=1e-12, atol=1e-12, t_eval=t_eval)
    return sol.y[:5].T


def _exact_filter_maps(G, period):
    """Per axis, the exact one-period map of the filter of eq. (6) with the
    sample held: ``scipy.linalg.expm`` of its augmented 3 × 3 matrix on
    [q_v, ξ, w], w = k_v1 s + k_v2 q_d held (``G``: ``_gains_arrays``)."""
    from scipy.linalg import expm

    K = G["kv1"] + G["kv2"]
    A = [np.array([[-G["phi"][i] / G["mv"][i], 1.0 / G["mv"][i], 0.0], [-K[i], 0.0, 1.0], [0.0, 0.0, 0.0]])
         for i in range(3)]
    return [expm(a * period) for a in A]


def _independent_sampled_loop(gains, m_c, q0, target, seconds, period, k_swing=(0.0, 0.0), lam=(0.0, 0.0)):
    """The sampled-data closed loop, independently: at each instant k·Ts the
    law above reads the positions; its input is held while scipy's DOP853
    (rtol = atol = 1e-12) integrates the plant over the period and the
    filter of eq. (6) is advanced exactly, by ``scipy.linalg.expm`` of its
    augmented matrix per axis, with the sample held.  Positions (5,) at the
    whole ``seconds``."""
    p = cj.CraneParams(m_c=m_c)
    G = _gains_arrays(gains)
    qd = np.asarray(target, dtype=float)
    E = _exact_filter_maps(G, period)
    z = np.concatenate([q0, np.zeros(5)])
    qv, xi, I, l0 = np.array([0.0, 0.0, q0[2]]), np.zeros(3), 0.0, q0[2]
    per_second = round(1.0 / period)
    out = [z[:5].copy()]
    for k in range(round(seconds[-1] / period)):
        q = z[:5]
        u, s = _independent_law(G, q, qv, xi, I, qd, l0, k_swing, lam)
        w = G["kv1"] * s + G["kv2"] * qd
        nxt = np.array([E[i] @ np.array([qv[i], xi[i], w[i]]) for i in range(3)])
        qv, xi, I = nxt[:, 0], nxt[:, 1], I + period * (q[2] - qd[2])
        sol = solve_ivp(lambda _, y: np.concatenate([y[5:], _independent_plant(p, y[:5], y[5:], u)]),
                        (0.0, period), z, method="DOP853", rtol=1e-12, atol=1e-12)
        z = sol.y[:, -1]
        if (k + 1) % per_second == 0:
            out.append(z[:5].copy())
    return np.array(out)


@pytest.mark.parametrize("gains,mass,start,target,duration", [
    (DAMPED, 1.3, (0.0, 0.1, 0.3, 0.05, -0.05), (0.6, 0.4, 0.55), 5.0),
    (cj.PAPER_GAINS, 1.0, (0.0, 0.0, 0.3, 0.0, 0.0), (math.pi / 4, 0.5, 0.5), 2.0),
])
def test_continuous_mode_matches_independent_closed_loop(gains, mass, start, target, duration):
    tr = cj.simulate(cj.AdaptiveController(gains=gains), cj.scenario(m_c=mass, start=start, target=target),
                     duration=duration, continuous=True, dtype=F64, record_every=1.0)
    seconds = np.arange(int(duration) + 1, dtype=float)
    np.testing.assert_array_equal(tr.t, seconds)
    ref = _independent_closed_loop(gains, mass, np.asarray(start, dtype=float), target, seconds)
    err = np.abs(np.asarray(tr.q) - ref).max()
    print(f"max |cranejax − independent| at whole seconds: {err:.2e}")
    assert err < 1e-6


#: Tuned-like gains (tuning.config.SANE_GAINS with lighter virtual masses) whose fast filter poles
#: give Ts·|λ| = 2.5, 4.0, 2.8 at Ts = 5 ms: one RK4 step per period, the update this replaced,
#: is inaccurate there (2.6e-2 in the issue) and unstable on the trolley axis (Ts·|λ| > 2.79).
FAST_FILTER = cj.Gains(kp=[35.0, 86.0, 400.0], kv1=[200.0, 300.0, 1000.0], kv2=[5.0, 5.0, 5.0],
                       phi=[25.0, 40.0, 30.0], mv=[0.05, 0.05, 0.05], km1=1.12, km2=0.15, kl=0.01)


@pytest.mark.parametrize("law,extra", [
    ("proposed", {}),
    pytest.param("swing_feedback", {"k_swing": (2.0, 1.0)}, marks=pytest.mark.slow),
    pytest.param("enhanced_coupling", {"lam": (-0.5, -0.2)}, marks=pytest.mark.slow),
])
def test_sampled_mode_matches_independent_sampled_data_loop(law, extra):
    """The default sampled mode (5 ms zero-order hold, 1 ms RK4 plant, float64)
    against ``_independent_sampled_loop`` (exact plant over each period, filter
    by expm), at each whole second of a 5 s move with a heavy swinging cargo."""
    period = 0.005
    poles = [np.roots([mv, phi, k1 + k2]) for phi, mv, k1, k2 in
             zip(FAST_FILTER.phi, FAST_FILTER.mv, FAST_FILTER.kv1, FAST_FILTER.kv2)]
    h_lam = [period * np.abs(r).max() for r in poles]
    assert 2.0 < min(h_lam) and max(h_lam) < 5.0, h_lam
    start, target, mass = (0.0, 0.1, 0.3, 0.1, -0.15), (0.6, 0.45, 0.5), 2.0
    tr = cj.simulate(cj.build_controller(law, gains=FAST_FILTER, **extra),
                     cj.scenario(m_c=mass, start=start, target=target),
                     duration=5.0, control_period=period, dtype=F64, record_every=1.0)
    seconds = np.arange(6, dtype=float)
    np.testing.assert_array_equal(tr.t, seconds)
    ref = _independent_sampled_loop(FAST_FILTER, mass, np.asarray(start, dtype=float), target, seconds, period,
                                    **extra)
    err = np.abs(np.asarray(tr.q) - ref).max()
    print(f"{law}: max |cranejax sampled − independent sampled-data loop| at whole seconds: {err:.2e}")
    assert np.abs(ref[-1, 3:]).max() < np.abs(ref[0, 3:]).max()  # a real move that damps the swing
    # measured 4.6e-12 to 9.1e-12; with one RK4 step of the filter per period (the update this
    # replaced) the proposed law's run diverges on these gains (failed, 0.73 off at the end)
    assert err < 1e-9


@pytest.mark.slow  # 45-94 s under -n 2 on the loaded 2-core machine (2026-12-21): out of the quick subset
def test_friction_integration_matches_stiff_reference():
    """Open-loop plant with the paper's stiff friction: the IMEX plant step
    (friction implicit) against scipy's Radau at tight tolerance over 1 s.
    Errors measured here: 2.7e-6 at 1 ms, 3.4e-7 at 0.25 ms (the input is held
    at its midpoint value over each step, itself a second-order error; the
    Strang split this replaced had 5.5e-3 and 1.3e-3).  The closed-loop
    convergence test is in ``test_friction.py``."""
    pj = jax.tree.map(lambda x: jnp.asarray(x, F64), cj.CraneParams(friction=cj.PAPER_FRICTION))
    from cranejax.sim.integrate import plant_step

    c = radau_refs.OPEN_LOOP  # Radau's state after 1 s, committed (radau_refs; test_radau_refs.py solves it again)
    amp, freq, bias, q0 = c["amp"], c["freq"], c["bias"], c["q0"]
    ref = radau_refs.load()["open_loop"]

    def run(dt):
        def body(y, k):  # input held over each step at its midpoint value
            u = jnp.asarray(bias) + jnp.asarray(amp) * jnp.sin(jnp.asarray(freq) * (k + 0.5) * dt)
            return plant_step(pj, y[0], y[1], u, dt), None

        (q, dq), _ = jax.lax.scan(body, (jnp.asarray(q0), jnp.zeros(5)), jnp.arange(round(1 / dt), dtype=F64))
        return max(np.abs(np.asarray(q) - ref[:5]).max(), np.abs(np.asarray(dq) - ref[5:]).max())

    err_1ms, err_quarter = run(1e-3), run(2.5e-4)
    print(f"friction vs Radau after 1 s: max state error {err_1ms:.2e} at dt = 1 ms, {err_quarter:.2e} at 0.25 ms")
    assert err_1ms < 1e-5
    assert err_quarter < 0.25 * err_1ms  # converges (second order or better)


def test_kick_changes_swing_rate_at_kick_time():
    sc = cj.scenario(kick_time=0.5, kick_dq=(0, 0, 0, 0.4, -0.4))
    lqr = cj.LQRController.design()
    base = cj.simulate(lqr, cj.scenario(), duration=1.0, dtype=F64)
    kicked = cj.simulate(lqr, sc, duration=1.0, dtype=F64)
    i = int(np.searchsorted(base.t, 0.5))
    np.testing.assert_allclose(kicked.q[:i + 1], base.q[:i + 1], atol=1e-14)
    jump = np.asarray(kicked.dq[i + 1] - base.dq[i + 1])
    assert jump[3] > 0.2 and jump[4] < -0.2


@pytest.mark.slow  # 45-94 s under -n 2 on the loaded 2-core machine (2026-12-21): out of the quick subset
def test_sensor_quantisation():
    from cranejax.internal import measurement as _measure

    res = np.array([0.036, 0.013e-3, 0.006e-3, 0.045, 0.045]) * np.array([RAD_PER_DEG, 1, 1, RAD_PER_DEG, RAD_PER_DEG])
    sc = jax.tree.map(jnp.asarray, cj.scenario(sensor_resolution=res))
    q = jnp.array([0.12345, 0.23456, 0.34567, 0.01234, -0.02345])
    m = _measure(sc, q, None, jnp.int32(0), False).q
    np.testing.assert_allclose(np.asarray(m) / res, np.round(np.asarray(m) / res), atol=1e-9)
    assert np.abs(np.asarray(m - q)).max() <= res.max() / 2 + 1e-15
    noisy = cj.scenario(sensor_noise_std=(1e-3,) * 5, seed=3)
    t1 = cj.simulate(cj.AdaptiveController(gains=DAMPED), noisy, duration=0.2, dtype=F64)
    t2 = cj.simulate(cj.AdaptiveController(gains=DAMPED), noisy, duration=0.2, dtype=F64)
    t3 = cj.simulate(cj.AdaptiveController(gains=DAMPED), cj.scenario(), duration=0.2, dtype=F64)
    np.testing.assert_array_equal(t1.u, t2.u)  # reproducible from the seed
    assert np.abs(np.asarray(t1.u - t3.u)).max() > 1e-3


def test_saturation_limits_input():
    sc = cj.scenario(u_max=(5.0, 5.0, 30.0))
    tr = cj.simulate(cj.AdaptiveController(gains=DAMPED), sc, duration=0.5, dtype=F64)
    assert np.abs(np.asarray(tr.u)).max(axis=(0,)).tolist() <= [5.0, 5.0, 30.0]
    assert float(np.abs(np.asarray(tr.u[:, 0])).max()) == pytest.approx(5.0)


@pytest.mark.slow  # 45-94 s under -n 2 on the loaded 2-core machine (2026-12-21): out of the quick subset
def test_sampled_converges_to_continuous_as_period_shrinks():
    ctrl = cj.AdaptiveController(gains=DAMPED)
    cont = cj.simulate(ctrl, cj.scenario(), duration=2.0, continuous=True, dtype=F64, record_every=0.01)
    errs = []
    for Ts in (0.005, 0.001):
        s = cj.simulate(ctrl, cj.scenario(), duration=2.0, control_period=Ts, dtype=F64, record_every=0.01)
        errs.append(np.abs(np.asarray(s.q - cont.q)).max())
    print("sampled vs continuous, Ts = 5 ms, 1 ms:", errs)
    assert errs[1] < errs[0] / 3


@pytest.mark.parametrize("kw,match", [
    (dict(control_period=0.0045), "control_period"),
    (dict(duration=1.003), "duration"),
    (dict(record_every=0.007), "record_every"),
    (dict(dt=-1.0), "dt"),
])
def test_bad_time_settings(kw, match):
    with pytest.raises(ValueError, match=match):
        cj.simulate(cj.AdaptiveController(), cj.scenario(), **{"duration": 1.0, **kw})


@pytest.mark.parametrize("kw,match", [
    (dict(m_c=-1.0), "m_c"),
    (dict(start=(0, 0, 1.2, 0, 0)), "l\\(0\\)"),
    (dict(target=(0, 0, 0.005)), "l_d"),
    (dict(start=(0, 0, 0.3, 2.0, 0)), "swing"),
    (dict(target=(float("nan"), 0.5, 0.5)), "target"),
    (dict(u_max=(1.0, -1.0, 1.0)), "u_max"),
])
def test_bad_scenarios(kw, match):
    with pytest.raises(ValueError, match=match):
        cj.scenario(**kw)


@pytest.mark.parametrize("kw,match", [
    (dict(m_t=0.0), "m_t"), (dict(J=-2.0), "J"), (dict(g=float("inf")), "g"), (dict(l_max=0.005), "l_max"),
])
def test_bad_params(kw, match):
    with pytest.raises(ValueError, match=match):
        cj.CraneParams(**kw)


def test_rest_point_prediction_matches_long_damped_run():
    """docs/model.md §8: the faithful estimator's only rest point is biased; a long
    well-damped frictionless run converges to the predicted l*, m̂_c*."""
    ctrl = cj.AdaptiveController(gains=DAMPED)
    for m_c in (1.0, 2.0):
        sc = cj.scenario(m_c=m_c)
        rp = cj.rest_point(ctrl, sc.plant, 0.3, sc.target)
        tr = cj.simulate(ctrl, sc, duration=60.0, dtype=F64, record_every=0.5)
        print(f"m_c={m_c}: predicted l*={rp['l']:.5f} m, m̂*={rp['m_hat']:.4f} kg; "
              f"simulated l={float(tr.q[-1, 2]):.5f}, m̂={float(tr.m_hat[-1]):.4f}")
        assert abs(rp["e_l"]) > 0.03  # genuinely biased
        assert float(tr.q[-1, 2]) == pytest.approx(rp["l"], abs=1e-3)
        assert float(tr.m_hat[-1]) == pytest.approx(rp["m_hat"], abs=2e-2)
        np.testing.assert_allclose(tr.q[-1, :2], np.asarray(sc.target)[:2], atol=2e-3)


def test_integral_estimator_reaches_target_and_true_mass():
    g = DAMPED.replace(km2=np.asarray(3.0))
    ctrl = cj.AdaptiveController(gains=g, estimator="integral")
    tr = cj.simulate(ctrl, cj.scenario(m_c=1.5), duration=60.0, dtype=F64, record_every=0.5)
    assert not bool(tr.failed)
    assert abs(float(tr.q[-1, 2]) - 0.5) < 2e-3
    assert float(tr.m_hat[-1]) == pytest.approx(1.5, abs=0.03)
