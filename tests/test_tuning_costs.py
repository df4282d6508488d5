"""Cost terms and aggregation (tuning.costs) on synthetic trajectories with
known answers, plus the failure penalty / gradient masking of the objective."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import cranejax
from tuning import costs as C
from tuning.scenarios import ScenarioDistribution

jax.config.update("jax_enable_x64", True)

T_END, N = 4.0, 401  # samples every 10 ms


def make_traj(B=3, th1=0.0, th2=0.0, e=(0.0, 0.0, 0.0), u=None, m_hat=1.0, l=0.5, failed=None):
    t = jnp.linspace(0.0, T_END, N)
    target = jnp.tile(jnp.asarray([0.7, 0.5, 0.5]), (B, 1))
    q = jnp.zeros((B, N, 5))
    q = q.at[..., :3].set(target[:, None, :] + jnp.asarray(e))
    q = q.at[..., 2].set(jnp.broadcast_to(jnp.asarray(l), (B, N)) + e[2])
    q = q.at[..., 3].set(jnp.broadcast_to(th1, (B, N)))
    q = q.at[..., 4].set(jnp.broadcast_to(th2, (B, N)))
    if u is None:
        u = jnp.zeros((B, N, 3))
    failed = jnp.zeros(B, bool) if failed is None else jnp.asarray(failed)
    return cranejax.Trajectory(t=t, q=q, dq=jnp.zeros_like(q), u=jnp.broadcast_to(u, (B, N, 3)),
                               m_hat=jnp.full((B, N), m_hat), controller_state=None, target=target,
                               failed=failed, fail_time=jnp.where(failed, 1.0, jnp.inf))


@pytest.fixture(scope="module")
def scen():
    return ScenarioDistribution(m_c=1.5).sample(3, 0)


S = C.CostSettings(settle_time=2.0, cable_margin=0.05)


def test_swing_terms(scen):
    t = jnp.linspace(0.0, T_END, N)
    traj = make_traj(th1=0.1, th2=-0.05)
    np.testing.assert_allclose(C.swing_ise(traj, scen, S), (0.01 + 0.0025) * T_END, rtol=1e-12)
    np.testing.assert_allclose(C.swing_peak(traj, scen, S), 0.1, rtol=1e-12)
    np.testing.assert_allclose(C.swing_residual(traj, scen, S), 0.0125, rtol=1e-12)
    # residual window: a swing that stops before settle_time costs nothing there
    th = jnp.where(t < 1.5, 0.2, 0.0)
    traj = make_traj(th1=th)
    np.testing.assert_allclose(C.swing_residual(traj, scen, S), 0.0, atol=0)
    assert float(C.swing_ise(traj, scen, S)[0]) == pytest.approx(0.04 * 1.5, rel=1e-2)
    # window after the horizon: empty, 0
    late = C.CostSettings(settle_time=10.0)
    np.testing.assert_allclose(C.swing_residual(make_traj(th1=0.3), scen, late), 0.0)


def test_position_terms(scen):
    traj = make_traj(e=(0.1, -0.02, 0.01))
    w = C.CostSettings(position_axis_weights=(1.0, 2.0, 3.0))
    want = (0.01 + 2 * 0.0004 + 3 * 0.0001)
    np.testing.assert_allclose(C.position_ise(traj, scen, w), want * T_END, rtol=1e-12)
    np.testing.assert_allclose(C.final_error(traj, scen, w), want, rtol=1e-12)


def test_effort_terms_remove_the_hover_force(scen):
    m_g = np.asarray(scen.plant.m_c) * np.asarray(scen.plant.g)
    u = jnp.stack([jnp.full((3, N), 2.0), jnp.full((3, N), -3.0), jnp.asarray(-m_g)[:, None] + 1.0 + jnp.zeros((3, N))], -1)
    traj = make_traj(u=u)
    np.testing.assert_allclose(C.effort(traj, scen, S), (4 + 9 + 1) * T_END, rtol=1e-12)
    np.testing.assert_allclose(C.effort_peak(traj, scen, S), 3.0, rtol=1e-12)
    lim = C.CostSettings(u_limit=(1.0, 1.0, 100.0))
    np.testing.assert_allclose(C.saturation(traj, scen, lim), (1 + 4) * T_END, rtol=1e-12)


def test_mass_and_cable_terms(scen):
    traj = make_traj(m_hat=2.0)
    np.testing.assert_allclose(C.mass_error(traj, scen, S), 0.25, rtol=1e-12)  # true 1.5 kg
    near = make_traj(l=0.98)  # l_max = 1: distance 0.02 < margin 0.05
    np.testing.assert_allclose(C.cable_margin(near, scen, S), 0.03**2 * T_END, rtol=1e-9)
    np.testing.assert_allclose(C.cable_margin(make_traj(l=0.5), scen, S), 0.0)


def test_aggregation():
    c = jnp.asarray([1.0, 5.0, 2.0, 8.0, 3.0, 0.0, 4.0, 6.0, 7.0, 9.0])
    assert float(C.aggregate(c, "mean")) == pytest.approx(4.5)
    assert float(C.aggregate(c, "worst")) == 9.0
    assert float(C.aggregate(c, "cvar", 0.2)) == pytest.approx(8.5)  # mean of the worst 2
    assert float(C.aggregate(c, "cvar", 0.25)) == pytest.approx(8.0)  # ceil(2.5) = 3 worst
    assert float(C.aggregate(c, "cvar", 1.0)) == pytest.approx(4.5)
    g = jax.grad(lambda c: C.aggregate(c, "cvar", 0.2))(c)
    np.testing.assert_allclose(g, np.where(np.asarray(c) >= 8.0, 0.5, 0.0))
    with pytest.raises(ValueError):
        C.aggregate(c, "median")


def test_objective_failure_penalty_and_mask(scen):
    weights = {n: 0.0 for n in C.TERMS}
    weights.update(swing_peak=2.0, swing_ise=3.0)
    obj = C.Objective(weights=weights, failure_penalty=50.0)
    traj = make_traj(th1=jnp.asarray([0.1, 0.2, 0.3])[:, None] * jnp.ones(N), failed=[False, True, False])
    costs, terms = obj.scenario_costs(traj, scen)
    assert set(terms) == {"swing_peak", "swing_ise"}
    np.testing.assert_allclose(costs, 2.0 * np.array([0.1, 0.2, 0.3]) + 3.0 * np.array([0.01, 0.04, 0.09]) * T_END
                               + np.array([0, 50, 0]), rtol=1e-9)
    assert set(obj.scenario_costs(traj, scen, report_all=True)[1]) == set(C.TERMS)

    def total(scale, mode):
        o = obj.replace(failed=mode)
        tr = make_traj(th1=scale * jnp.asarray([0.1, 0.2, 0.3])[:, None] * jnp.ones(N), failed=[False, True, False])
        return jnp.sum(o.scenario_costs(tr, scen)[0] * jnp.asarray([0.0, 1.0, 0.0]))

    assert float(jax.grad(total)(1.0, "penalize")) != 0.0
    assert float(jax.grad(total)(1.0, "mask")) == 0.0


def test_objective_validation():
    with pytest.raises(ValueError, match="unknown cost term"):
        C.Objective(weights={"swing": 1.0})
    with pytest.raises(ValueError, match="swing_ise"):
        C.Objective(weights={"swing_ise": -1.0})
    with pytest.raises(ValueError, match="aggregate"):
        C.Objective(aggregate="max")
    with pytest.raises(ValueError, match="cvar_alpha"):
        C.Objective(aggregate="cvar", cvar_alpha=0.0)
    assert math.isclose(C.Objective().weights["swing_residual"], C.DEFAULT_WEIGHTS["swing_residual"])


def test_acceptance_surrogate(scen):
    """∫ a(t − t_w)·relu(sway − tol)²/tol² dt: the sway of the metric, zero
    inside the tolerance or before t_w, differentiable in the swing."""
    s = C.CostSettings(acceptance_window=1.0, sway_tolerance=0.005)
    sway = 0.5 * math.sin(0.1)  # l sinθ1 cosθ2 with θ2 = 0
    a = float(jax.nn.sigmoid(5.0)) ** 3  # every axis at its target: (b − 0)/(0.2 b) = 5
    got = C.acceptance(make_traj(th1=0.1), scen, s)
    # from t_w = 1 s on, plus the trapezoid half step (10 ms) that ramps up to it
    np.testing.assert_allclose(got, a * ((sway - 0.005) / 0.005) ** 2 * (T_END - 1.0 + 0.005), rtol=1e-9)
    np.testing.assert_allclose(C.acceptance(make_traj(th1=0.005), scen, s), 0.0, atol=0)  # 2.5 mm: inside
    np.testing.assert_allclose(C.acceptance(make_traj(th1=0.1), scen, C.CostSettings()), 0.0, atol=0)  # t_w 5 s > 4 s
    far = C.acceptance(make_traj(th1=0.1, e=(0.0, 0.2, 0.0)), scen, s)  # the trolley 0.2 m off: not arrived
    assert float(far[0]) < 1e-6 * float(got[0])
    g = jax.grad(lambda th: C.acceptance(make_traj(th1=th), scen, s)[0])(0.1)
    assert float(g) > 0
