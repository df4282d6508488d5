"""The adaptive law: velocity-free by construction, equations as printed."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import cranejax as cj
from cranejax.control.barrier import barrier_force, barrier_potential
from cranejax.internal import measurement as _measure

pytestmark = pytest.mark.usefixtures("strict_promotion")
TARGET = jnp.array([math.pi / 4, 0.5, 0.5])


def _applied_force(ctrl, sc, state, q, dq):
    """The force exactly as the simulator computes it from the plant state."""
    meas = _measure(sc, q, dq, jnp.int32(0), type(ctrl).reads_velocity)
    return ctrl.force(state, meas, sc.target)


#: Every adaptive-family law with its swing terms / schedule nonzero, so that
#: the new code paths (swing_force, signals, effective) are the ones tested.
SCHEDULE = np.random.default_rng(3).normal(size=(17, 8)) * 0.05
LAWS = {
    "proposed": lambda **o: cj.AdaptiveController(**o),
    "swing_feedback": lambda **o: cj.SwingFeedbackController(k_swing=(2.0, 1.0), **o),
    "enhanced_coupling": lambda **o: cj.EnhancedCouplingController(lam=(-0.5, -0.2), **o),
    "scheduled": lambda **o: cj.ScheduledController(k_swing=(2.0, 1.0), schedule=SCHEDULE, **o),
    "friction_swing": lambda **o: cj.FrictionSwingController(k_swing=(2.0, 1.0), k_i=(3.0, 20.0),
                                                             dither=(5.0, 70.0, -20.0), **o),
}
ADAPTIVE_LAWS = sorted(LAWS)
COMBOS = [(law, est, ff) for law in ADAPTIVE_LAWS for est in ("paper", "integral") for ff in (False, True)]


def _law(law, estimator, ff, **options):
    return LAWS[law](estimator=estimator, friction_feedforward=cj.PAPER_FRICTION if ff else None, **options)


@pytest.mark.parametrize("law,estimator,ff", COMBOS)
def test_adaptive_law_output_has_zero_velocity_derivative(law, estimator, ff):
    sc = jax.tree.map(jnp.asarray, cj.scenario())
    ctrl = _law(law, estimator, ff)
    q = jnp.array([0.2, 0.1, 0.35, 0.1, -0.2])
    dq = jnp.array([0.3, -0.2, 0.1, 0.5, 0.4])
    state = ctrl.init(q, sc.target).replace(I=jnp.asarray(0.7), xi=jnp.array([0.1, 0.2, 0.3]))
    if hasattr(state, "dk"):  # friction_swing: its dither switched on (phase 1: sign +1)
        state = state.replace(dk=jnp.asarray(1.0))
    J = jax.jacfwd(lambda v: _applied_force(ctrl, sc, state, q, v))(dq)
    assert J.shape == (3, 5)
    np.testing.assert_array_equal(J, np.zeros((3, 5)))
    # ... and it does depend on positions (the test can fail)
    Jq = np.asarray(jax.jacfwd(lambda p: _applied_force(ctrl, sc, state, p, dq))(q))
    assert np.abs(Jq).max() > 1.0
    # the swing-aware laws read the swing angles on the slew and the trolley; the paper's law never does
    swing = Jq[:2, 3:]
    if law == "proposed":
        np.testing.assert_array_equal(swing, 0.0)
    else:
        assert abs(swing[0, 1]) > 0.1 and abs(swing[1, 0]) > 0.1, swing  # θ2 → τs, θ1 → Fx
    if law == "swing_feedback":  # exactly the added terms: dτs/dθ2 = k_swing[0], dFx/dθ1 = k_swing[1]
        np.testing.assert_allclose(swing, [[0.0, 2.0], [1.0, 0.0]], rtol=0, atol=1e-12)
    if law == "enhanced_coupling":  # θs + λ0·θ2 in place of θs: dτs/dθ2 = λ0·dτs/dθs, dFx/dθ1 = λ1·dFx/dx
        np.testing.assert_allclose(swing, [[0.0, -0.5 * Jq[0, 0]], [-0.2 * Jq[1, 1], 0.0]], rtol=1e-12, atol=1e-12)


def test_lqr_does_read_velocity():
    """Sanity check that the zero-derivative test above can fail."""
    sc = jax.tree.map(jnp.asarray, cj.scenario())
    ctrl = cj.LQRController.design()
    q = jnp.array([0.2, 0.1, 0.35, 0.1, -0.2])
    J = jax.jacfwd(lambda v: _applied_force(ctrl, sc, ctrl.init(q, sc.target), q, v))(jnp.zeros(5))
    assert np.abs(np.asarray(J)).max() > 1.0


def test_adaptive_controller_never_receives_velocity():
    """The simulator hands output-feedback laws ``dq=None``."""
    sc = jax.tree.map(jnp.asarray, cj.scenario())
    meas = _measure(sc, sc.q0, sc.dq0, jnp.int32(0), cj.AdaptiveController.reads_velocity)
    assert meas.dq is None


def test_control_law_equations_10_to_12():
    g = cj.PAPER_GAINS
    ctrl = cj.AdaptiveController(mcp0=0.2)
    q = jnp.array([0.3, 0.2, 0.4, 0.05, 0.02])
    st = cj.AdaptiveState(
        qv=jnp.array([0.1, 0.15, 0.35]), xi=jnp.array([0.4, -0.1, 0.2]), I=jnp.asarray(-0.3), l0=jnp.asarray(0.3)
    )
    u = np.asarray(ctrl.force(st, cj.Measurement(q), TARGET))
    e = np.asarray(q[:3] - TARGET)
    I2 = 0.09
    m_hat = 0.2 + 9.8 * (0.4 - 0.3) / 0.4 + 0.15 * I2 / (1 + I2) * e[2]
    y = float(barrier_force(g.kl, 0.4, 0.5, 0.01, 1.0))
    expected = [-35 * e[0] + 12 * (0.1 - 0.3), -86 * e[1] + 1.6 * (0.15 - 0.2),
                -220 * e[2] - y + 2 * (0.35 - 0.4) - m_hat * 9.8]
    np.testing.assert_allclose(u, expected, rtol=1e-12)
    assert float(ctrl.mass_estimate(st, cj.Measurement(q), TARGET)) == pytest.approx(m_hat, rel=1e-12)


def test_filter_realisation_matches_second_order_form():
    """Eq. (6) realises eq. (5): m_v q̈_v = −k1(q_v − q) + k2(q_d − q_v) − φ q̇_v."""
    g = cj.PAPER_GAINS
    ctrl = cj.AdaptiveController()
    q = jnp.array([0.3, 0.2, 0.4, 0.0, 0.0])
    st = cj.AdaptiveState(
        qv=jnp.array([0.1, 0.15, 0.35]), xi=jnp.array([0.4, -0.1, 0.2]), I=jnp.asarray(0.0), l0=jnp.asarray(0.3)
    )
    meas = cj.Measurement(q)
    d = ctrl.rates(st, meas, TARGET)
    # q̇_v from the state by eq. (6), independently of ``rates``
    dqv = (st.xi - g.phi * st.qv) / g.mv
    np.testing.assert_allclose(d.qv, dqv, rtol=1e-12)
    # q̈_v of the realisation, (ξ̇ − φ q̇_v)/m_v with both rates from ``rates``,
    # against eq. (5) with the q̇_v above
    ddqv = (d.xi - g.phi * d.qv) / g.mv
    rhs = (-g.kv1 * (st.qv - q[:3]) + g.kv2 * (TARGET - st.qv) - g.phi * dqv) / g.mv
    np.testing.assert_allclose(ddqv, rhs, rtol=1e-12)
    assert float(d.I) == pytest.approx(float(q[2] - TARGET[2]))


def test_barrier_force_is_derivative_of_potential():
    for l in (0.05, 0.3, 0.5, 0.9):
        ad = jax.grad(lambda x: barrier_potential(0.01, x, 0.5, 0.01, 1.0))(jnp.asarray(l))
        assert float(barrier_force(0.01, jnp.asarray(l), 0.5, 0.01, 1.0)) == pytest.approx(float(ad), rel=1e-10, abs=1e-14)


def test_barrier_at_plain_numbers_is_numpy_and_equals_jax():
    """At Python floats the barrier is evaluated by NumPy (``cranejax.rest_point`` bisects on it ~60 times;
    op by op in JAX that cost 0.23 s of a warm ``cranejax simulate --experiment 1``), to the same values as
    in JAX; with a JAX array among the arguments it stays in JAX (traceable).  Fails if ``_xp`` always
    picks jax.numpy (the result is then a jax.Array)."""
    for fn in (barrier_force, barrier_potential):
        for l in (0.05, 0.3, 0.5, 0.9):
            plain = fn(0.01, l, 0.5, 0.01, 1.0)
            assert not isinstance(plain, jax.Array), (fn.__name__, type(plain))
            traced = fn(0.01, jnp.asarray(l, jnp.float64), 0.5, 0.01, 1.0)
            assert isinstance(traced, jax.Array)
            assert float(plain) == pytest.approx(float(traced), rel=1e-14, abs=1e-16)


def test_filter_initial_conditions():
    q0 = jnp.array([0.2, 0.1, 0.3, 0.0, 0.0])
    paper = cj.AdaptiveController().init(q0, TARGET)
    np.testing.assert_array_equal(paper.qv, [0.0, 0.0, 0.3])
    np.testing.assert_array_equal(paper.xi, [0.0, 0.0, 0.0])
    plant = cj.AdaptiveController(filter_init="plant").init(q0, TARGET)
    np.testing.assert_array_equal(plant.qv, [0.2, 0.1, 0.3])
    vv = cj.AdaptiveController(filter_init="plant").virtual_velocity(plant)
    np.testing.assert_allclose(vv, 0.0, atol=1e-15)


def test_bad_options_raise():
    with pytest.raises(ValueError, match="estimator"):
        cj.AdaptiveController(estimator="magic")
    with pytest.raises(ValueError, match="filter_init"):
        cj.AdaptiveController(filter_init="zero")
    with pytest.raises(ValueError, match=r"Gains.kp"):
        cj.PAPER_GAINS.replace(kp=np.array([1.0, -2.0, 3.0]))
    with pytest.raises(ValueError, match=r"Gains.km1"):
        cj.PAPER_GAINS.replace(km1=np.nan)


def test_gains_json_round_trip(tmp_path):
    path = tmp_path / "g.json"
    cj.PAPER_GAINS.save(path)
    back = cj.Gains.load(path)
    for k, v in cj.PAPER_GAINS.to_dict().items():
        np.testing.assert_array_equal(np.asarray(getattr(back, k)), v)
    with pytest.raises(ValueError, match="unknown gain field"):
        cj.Gains.from_dict({"kq": [1, 2, 3]})
    with pytest.raises(ValueError, match="list of 3"):
        cj.Gains.from_dict({"kp": [1, 2]})


def test_controllers_satisfy_the_protocol():
    """The adaptive law and the LQR are ``cj.Controller``s; an object missing
    a method or ``reads_velocity`` is not; and a law written against the
    protocol alone (a PD law on positions) runs in ``simulate``."""
    from cranejax.common.pytree import pytree_dataclass

    assert isinstance(cj.AdaptiveController(), cj.Controller)
    assert isinstance(cj.LQRController.design(), cj.Controller)

    @pytree_dataclass
    class PD:
        kp: jnp.ndarray = 20.0
        reads_velocity = False

        def init(self, q0, target):
            return q0[:3]  # the previous sample, for a backward difference

        def rates(self, state, meas, target):
            return jnp.zeros_like(state)

        def advance(self, state, meas, target, period):
            return cj.rk4_advance(self, state, meas, target, period)

        def force(self, state, meas, target):
            return -self.kp * (meas.q[:3] - target) + jnp.array([0.0, 0.0, -9.8])

        def mass_estimate(self, state, meas, target):
            return jnp.asarray(1.0, meas.q.dtype)

    class NoRates:
        reads_velocity = False

        def init(self, q0, target): ...
        def force(self, state, meas, target): ...
        def mass_estimate(self, state, meas, target): ...

    class NoFlag:
        def init(self, q0, target): ...
        def force(self, state, meas, target): ...
        def rates(self, state, meas, target): ...
        def advance(self, state, meas, target, period): ...
        def mass_estimate(self, state, meas, target): ...

    assert isinstance(PD(), cj.Controller)
    assert not isinstance(NoRates(), cj.Controller) and not isinstance(NoFlag(), cj.Controller)
    tr = cj.simulate(PD(), cj.scenario(), duration=0.2, dtype=jnp.float64)
    assert tr.u.shape == (21, 3) and np.isfinite(np.asarray(tr.q)).all()
    np.testing.assert_allclose(tr.m_hat, 1.0)


# ------------------------------------------------------- each law × estimator × friction feed-forward
QUICK = {("proposed", "paper", False), ("swing_feedback", "integral", True), ("enhanced_coupling", "paper", True),
         ("scheduled", "integral", False)}  # one per law in the quick subset, every option value covered


@pytest.mark.parametrize("law,estimator,ff", [c if c in QUICK else pytest.param(*c, marks=pytest.mark.slow)
                                              for c in COMBOS])
def test_every_law_runs_with_either_estimator_and_friction_feedforward(law, estimator, ff):
    """A light and a heavy cargo swinging at the start, 0.5 s closed loop
    (sampled, float64): finite and not failed.  The feed-forward runs on a
    plant with the paper's friction, which it compensates (on a frictionless
    plant it adds the friction force the plant does not have)."""
    from tuning.config import SANE_GAINS

    ctrl = _law(law, estimator, ff, gains=cj.Gains.from_dict(SANE_GAINS), filter_init="plant")
    plant = cj.CraneParams(friction=cj.PAPER_FRICTION if ff else None)
    batch = cj.stack_scenarios([cj.scenario(plant=plant, m_c=m, start=(0.0, 0.0, 0.3, 0.2, -0.2),
                                            target=(0.6, 0.5, 0.5)) for m in (0.5, 3.0)])
    with jax.numpy_dtype_promotion("standard"):
        tr = cj.simulate(ctrl, batch, duration=0.5, record_every=0.05, dtype=jnp.float64)
    assert np.isfinite(np.asarray(tr.q)).all() and np.isfinite(np.asarray(tr.u)).all()
    assert not np.asarray(tr.failed).any()
    assert np.abs(np.asarray(tr.u)).max() > 1.0  # it did act


# ------------------------------------------------------- the exact zero-order-hold filter update
def _zoh_reference(k, qv, xi, s, qd, h):
    """(q_v, ξ) after h s with the input held, per axis by scipy.linalg.expm
    of the augmented 3×3 matrix [[A, b w], [0, 0]] of eq. (6)."""
    from scipy.linalg import expm

    out = []
    for i in range(3):
        K = k.kv1[i] + k.kv2[i]
        w = k.kv1[i] * s[i] + k.kv2[i] * qd[i]
        M = np.array([[-k.phi[i] / k.mv[i], 1.0 / k.mv[i], 0.0], [-K, 0.0, w], [0.0, 0.0, 0.0]])
        out.append(expm(M * h) @ np.array([qv[i], xi[i], 1.0]))
    out = np.array(out)
    return out[:, 0], out[:, 1]


H = 0.005
#: (φ, m_v, k_v1, k_v2) per axis: the filter's poles λ solve m_v λ² + φ λ + k_v1 + k_v2 = 0.
FILTERS = {
    "paper (underdamped, slow)": [(0.1, 1.0, 12.0, 5.0), (0.1, 1.0, 1.6, 0.5), (0.1, 1.0, 2.0, 0.5)],
    "sane (overdamped, h|λ| 1.2-2)": [(25.0, 0.1, 200.0, 5.0), (40.0, 0.1, 300.0, 5.0), (30.0, 0.1, 1000.0, 5.0)],
    # (τ² − K/m_v)·h² = 0 and ±1.25e-5: the closed form's series branch (|d| < 1e-4)
    "critical and near it (series branch)": [(2.0, 1.0, 0.5, 0.5), (2.0, 1.0, 0.25, 0.25), (2.0, 1.0, 1.0, 0.5)],
    "very fast, h|λ| = 50": [(1000.0, 0.1, 90.0, 10.0), (0.1, 0.1, 9.0e6, 1.0e6), (200.0, 0.02, 1.0e5, 1.0)],
}


def _filter_gains(axes):
    phi, mv, kv1, kv2 = (np.array(c, dtype=float) for c in zip(*axes))
    return cj.PAPER_GAINS.replace(phi=phi, mv=mv, kv1=kv1, kv2=kv2)


@pytest.mark.parametrize("case", sorted(FILTERS))
def test_advance_is_the_exact_zero_order_hold(case):
    """``AdaptiveController.advance`` (closed form per axis) against the matrix
    exponential of the filter with the sample held, float64, ≤ 1e-12."""
    k = _filter_gains(FILTERS[case])
    poles = [np.roots([mv, phi, kv1 + kv2]) for phi, mv, kv1, kv2 in FILTERS[case]]
    if case.startswith("very fast"):
        assert max(H * np.abs(p).max() for p in poles) == pytest.approx(50.0, rel=1e-3)
    ctrl = cj.AdaptiveController(gains=k)
    q = np.array([0.3, 0.2, 0.45, 0.05, -0.02])
    qd = np.asarray(TARGET)
    st = cj.AdaptiveState(qv=jnp.array([0.1, -0.15, 0.35]), xi=jnp.array([0.4, -0.1, 0.2]), I=jnp.asarray(-0.3),
                          l0=jnp.asarray(0.3))
    with jax.numpy_dtype_promotion("standard"):
        new = ctrl.advance(st, cj.Measurement(jnp.asarray(q)), TARGET, H)
    qv_ref, xi_ref = _zoh_reference(k, np.asarray(st.qv), np.asarray(st.xi), q[:3], qd, H)
    np.testing.assert_allclose(np.asarray(new.qv), qv_ref, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(np.asarray(new.xi), xi_ref, rtol=1e-12, atol=1e-12 * np.abs(xi_ref).max())
    assert float(new.I) == pytest.approx(-0.3 + H * (q[2] - qd[2]), rel=1e-15)
    assert float(new.l0) == 0.3


def test_advance_gradient_is_finite_and_continuous_at_critical_damping():
    """At τ² = K/m_v exactly (the closed form's branch point) the gradient
    with respect to the gains is finite and equals its limit from either side."""
    q = jnp.array([0.3, 0.2, 0.45, 0.0, 0.0])
    st = cj.AdaptiveState(qv=jnp.array([0.1, -0.15, 0.35]), xi=jnp.array([0.4, -0.1, 0.2]), I=jnp.asarray(0.0),
                          l0=jnp.asarray(0.3))

    def out(phi):  # φ = 2 is critical on every axis (m_v = 1, K = 1)
        k = cj.PAPER_GAINS.replace(phi=phi, mv=jnp.ones(3), kv1=jnp.full(3, 0.5), kv2=jnp.full(3, 0.5))
        new = cj.AdaptiveController(gains=k).advance(st, cj.Measurement(q), TARGET, 0.3)
        return jnp.sum(new.qv ** 2) + jnp.sum(new.xi)

    with jax.numpy_dtype_promotion("standard"):
        g0 = np.asarray(jax.grad(out)(jnp.full(3, 2.0)))
        sides = [np.asarray(jax.grad(out)(jnp.full(3, 2.0 + d))) for d in (-1e-3, 1e-3)]
    assert np.isfinite(g0).all() and np.abs(g0).max() > 1e-3
    for g in sides:  # the series and the cosh / cos branches meet smoothly
        np.testing.assert_allclose(g, g0, rtol=2e-3)
