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


@pytest.mark.parametrize("estimator", ["paper", "integral"])
def test_adaptive_law_output_has_zero_velocity_derivative(estimator):
    sc = jax.tree.map(jnp.asarray, cj.scenario())
    ctrl = cj.AdaptiveController(estimator=estimator, friction_feedforward=cj.PAPER_FRICTION)
    q = jnp.array([0.2, 0.1, 0.35, 0.1, -0.2])
    dq = jnp.array([0.3, -0.2, 0.1, 0.5, 0.4])
    state = ctrl.init(q, sc.target).replace(I=jnp.asarray(0.7), xi=jnp.array([0.1, 0.2, 0.3]))
    J = jax.jacfwd(lambda v: _applied_force(ctrl, sc, state, q, v))(dq)
    assert J.shape == (3, 5)
    np.testing.assert_array_equal(J, np.zeros((3, 5)))
    # ... and it does depend on positions (the test can fail)
    Jq = jax.jacfwd(lambda p: _applied_force(ctrl, sc, state, p, dq))(q)
    assert np.abs(np.asarray(Jq)).max() > 1.0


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
    st = cj.AdaptiveState(qv=jnp.array([0.1, 0.15, 0.35]), xi=jnp.array([0.4, -0.1, 0.2]), I=jnp.asarray(-0.3), l0=jnp.asarray(0.3))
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
    st = cj.AdaptiveState(qv=jnp.array([0.1, 0.15, 0.35]), xi=jnp.array([0.4, -0.1, 0.2]), I=jnp.asarray(0.0), l0=jnp.asarray(0.3))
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
