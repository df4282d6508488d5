"""The equations of motion: closed form = Lagrangian autodiff = the paper's
(corrected) appendix; M symmetric positive definite; energy conservation."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import cranejax as cj

pytestmark = pytest.mark.usefixtures("strict_promotion")


def random_states(n, seed=0):
    rng = np.random.default_rng(seed)
    lo = np.array([-math.pi, -1.0, 0.05, -1.4, -1.4])
    hi = np.array([math.pi, 1.5, 1.0, 1.4, 1.4])
    q = rng.uniform(lo, hi, size=(n, 5))
    dq = rng.normal(size=(n, 5)) * np.array([1.0, 1.0, 1.0, 2.0, 2.0])
    u = rng.normal(size=(n, 3)) * np.array([20.0, 20.0, 10.0])
    params = [cj.CraneParams(m_c=float(rng.uniform(0.3, 5)), m_t=float(rng.uniform(2, 20)),
                             J=float(rng.uniform(1, 15)), g=float(rng.uniform(9.7, 9.9))) for _ in range(n)]
    return q, dq, u, params


def paper_mass_matrix(p, q):
    """M(q) of Appendix B with the correction M23 = m_c s1 c2 (docs/model.md §3)."""
    _, x, l, t1, t2 = q
    mc, mt = p.m_c, p.m_t
    s1, c1, s2, c2 = math.sin(t1), math.cos(t1), math.sin(t2), math.cos(t2)
    m11 = p.J + (mc + mt) * x**2 + mc * l**2 * s2**2 + mc * l**2 * c2**2 * s1**2 + 2 * mc * x * l * c2 * s1
    m12 = -mc * l * s2
    m13 = mc * x * s2
    m14 = -mc * l**2 * c2 * s2 * c1
    m15 = mc * l**2 * s1 + mc * l * x * c2
    m23 = mc * s1 * c2
    m24 = mc * l * c2 * c1
    m25 = -mc * l * s2 * s1
    return np.array([
        [m11, m12, m13, m14, m15],
        [m12, mc + mt, m23, m24, m25],
        [m13, m23, mc, 0, 0],
        [m14, m24, 0, mc * l**2 * c2**2, 0],
        [m15, m25, 0, 0, mc * l**2],
    ])


def paper_equations(p, q, dq, ddq):
    """Left-hand sides of the paper's eqs. (50)-(54), corrected as docs/model.md §3
    lists (hoist gravity sign, stray l in M23/eq. 51, +2 m_c l l̇ θ̇2 in eq. 54)
    plus the evident typos of eq. (51) (dots lost in transcription: θ̈2, l̇)."""
    _, x, l, t1, t2 = q
    ds, dx, dl, d1, d2 = dq
    a_s, a_x, a_l, a1, a2 = ddq
    mc, mt, g = p.m_c, p.m_t, p.g
    s1, c1, s2, c2 = math.sin(t1), math.cos(t1), math.sin(t2), math.cos(t2)
    M = paper_mass_matrix(p, q)
    e50 = (M[0] @ ddq
           + (2 * (mc + mt) * x + 2 * mc * l * c2 * s1) * dx * ds
           + (2 * mc * l * s2**2 + 2 * mc * l * c2**2 * s1**2 + 2 * mc * x * c2 * s1) * dl * ds
           + (2 * mc * x * l * c2 * c1 + 2 * mc * l**2 * c2**2 * s1 * c1) * ds * d1
           + (2 * mc * l**2 * s2 * c2 * c1**2 - 2 * mc * x * l * s1 * s2) * ds * d2
           - 2 * mc * l * dl * d1 * c1 * c2 * s2
           + (2 * mc * l * s1 + 2 * mc * x * c2) * dl * d2
           + mc * l**2 * d1**2 * c2 * s1 * s2
           + 2 * mc * l**2 * d1 * d2 * c1 * s2**2
           - mc * l * x * d2**2 * s2)
    e51 = (-mc * l * a_s * s2 + (mc + mt) * a_x + mc * a_l * c2 * s1 + mc * l * a1 * c2 * c1 - mc * l * a2 * s2 * s1
           - (mc * l * c2 * s1 + (mc + mt) * x) * ds**2 - 2 * mc * dl * ds * s2 - 2 * mc * l * ds * d2 * c2
           + 2 * mc * dl * d1 * c1 * c2 - 2 * mc * dl * d2 * s1 * s2
           - mc * l * d1**2 * c2 * s1 - 2 * mc * l * d1 * d2 * c1 * s2 - mc * l * d2**2 * c2 * s1)
    e52 = (mc * x * a_s * s2 + mc * a_x * c2 * s1 + mc * a_l
           - (mc * x * c2 * s1 + mc * l * c2**2 * s1**2 + mc * l * s2**2) * ds**2
           + 2 * mc * ds * dx * s2 + 2 * mc * l * ds * d1 * c2 * c1 * s2 - 2 * mc * l * ds * d2 * s1
           - mc * l * d2**2 - mc * l * d1**2 * c2**2 - mc * g * c1 * c2)
    e53 = (-mc * l**2 * a_s * c2 * c1 * s2 + mc * l * a_x * c2 * c1 + mc * l**2 * a1 * c2**2
           - (mc * l**2 * c2**2 * c1 * s1 + mc * l * x * c1 * c2) * ds**2
           - 2 * mc * l * dl * ds * c1 * s2 * c2 - 2 * mc * l**2 * ds * d2 * c2**2 * c1
           + 2 * mc * l * dl * d1 * c2**2 - 2 * mc * l**2 * d1 * d2 * s2 * c2 + mc * l * g * c2 * s1)
    e54 = ((mc * l**2 * s1 + mc * l * x * c2) * a_s - mc * l * a_x * s2 * s1 + mc * l**2 * a2
           + (mc * l * x * s1 * s2 - mc * l**2 * c1**2 * s2 * c2) * ds**2
           + 2 * mc * l * dx * ds * c2 + 2 * mc * l * dl * ds * s1 + 2 * mc * l**2 * ds * d1 * c1 * c2**2
           + mc * l**2 * d1**2 * c2 * s2 + 2 * mc * l * dl * d2 + mc * l * g * c1 * s2)
    return np.array([e50, e51, e52, e53, e54])


@pytest.fixture(scope="module")
def states():
    return random_states(40)


def test_closed_form_equals_lagrangian(states):
    q, dq, u, params = states
    P = jax.tree.map(lambda *xs: jnp.asarray(np.stack(xs)), *params)
    q, dq, u = jnp.asarray(q), jnp.asarray(dq), jnp.asarray(u)
    both = jax.jit(jax.vmap(lambda p, q, dq, u: (
        (cj.mass_matrix(p, q), cj.lagrangian_mass_matrix(p, q)),
        (cj.bias_forces(p, q, dq), cj.lagrangian_bias_forces(p, q, dq)),
        (cj.forward_dynamics(p, q, dq, u), cj.lagrangian_forward_dynamics(p, q, dq, u)))))
    (M, M_ref), (h, h_ref), (a, a_ref) = both(P, q, dq, u)
    np.testing.assert_allclose(M, M_ref, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(h, h_ref, rtol=1e-11, atol=1e-11)
    np.testing.assert_allclose(a, a_ref, rtol=1e-9, atol=1e-9)


def test_mass_matrix_matches_paper_appendix_b(states):
    q, _, _, params = states
    for i in range(len(q)):
        np.testing.assert_allclose(cj.mass_matrix(params[i], jnp.asarray(q[i])), paper_mass_matrix(params[i], q[i]),
                                   rtol=1e-12, atol=1e-12)


def test_corrected_paper_equations_50_to_54(states):
    """M q̈ + h from our model equals the corrected printed eqs. at random (q, q̇, q̈)."""
    q, dq, _, params = states
    rng = np.random.default_rng(1)
    for i in range(len(q)):
        ddq = rng.normal(size=5)
        ours = np.asarray(
            cj.mass_matrix(params[i], jnp.asarray(q[i])) @ ddq + cj.bias_forces(params[i], jnp.asarray(q[i]), jnp.asarray(dq[i]))
        )
        np.testing.assert_allclose(ours, paper_equations(params[i], q[i], dq[i], ddq), rtol=1e-10, atol=1e-10)


def test_hoist_gravity_sign():
    """At rest the cable force must be F_l = −m_c g (gravity lengthens the cable)."""
    p = cj.CraneParams(m_c=2.0)
    q = jnp.array([0.3, 0.5, 0.4, 0.0, 0.0])
    ddq = cj.forward_dynamics(p, q, jnp.zeros(5), jnp.array([0.0, 0.0, -2.0 * 9.8]))
    np.testing.assert_allclose(ddq, np.zeros(5), atol=1e-12)
    assert float(cj.bias_forces(p, q, jnp.zeros(5))[2]) == pytest.approx(-2.0 * 9.8)


def test_mass_matrix_symmetric_positive_definite(states):
    q, _, _, params = states
    for i in range(len(q)):
        M = np.asarray(cj.mass_matrix(params[i], jnp.asarray(q[i])))
        np.testing.assert_array_equal(M, M.T)
        assert np.linalg.eigvalsh(M).min() > 0


def test_energy_conserved_with_zero_input():
    """Frictionless, U = 0: T + V drifts by < 1e-8 relative over 3 s (RK4, 0.5 ms, float64)."""
    p = cj.CraneParams()
    from cranejax.sim.integrate import plant_step

    q0 = jnp.array([0.1, 0.4, 0.5, 0.4, -0.3])
    dq0 = jnp.array([0.5, 0.2, 0.1, -0.5, 0.8])
    u = jnp.zeros(3)

    def body(y, _):
        y = plant_step(p, y[0], y[1], u, 5e-4)
        return y, cj.total_energy(p, *y)

    _, E = jax.lax.scan(body, (q0, dq0), None, length=6000)
    E0 = float(cj.total_energy(p, q0, dq0))
    drift = float(jnp.max(jnp.abs(E - E0))) / abs(E0)
    print(f"relative energy drift over 3 s: {drift:.2e}")
    assert drift < 1e-8


def test_schur_complement_is_jib_and_trolley_only(states):
    """The documented structure behind the fast solve: S = diag(J + m_t x², m_t)."""
    q, _, _, params = states
    for i in range(5):
        M = np.asarray(cj.mass_matrix(params[i], jnp.asarray(q[i])))
        S = M[:2, :2] - M[:2, 2:] @ np.linalg.solve(M[2:, 2:], M[2:, :2])
        p = params[i]
        np.testing.assert_allclose(S, np.diag([p.J + p.m_t * q[i][1] ** 2, p.m_t]), rtol=1e-9, atol=1e-9)


def test_public_functions_accept_leading_batch_axes(states):
    q, dq, u, params = states
    p = params[0]
    Mb = cj.mass_matrix(p, q.reshape(4, 10, 5))
    ab = cj.forward_dynamics(p, q.reshape(4, 10, 5), dq.reshape(4, 10, 5), u.reshape(4, 10, 3))
    assert Mb.shape == (4, 10, 5, 5) and ab.shape == (4, 10, 5)
    np.testing.assert_allclose(Mb[1, 3], cj.mass_matrix(p, jnp.asarray(q[13])), rtol=1e-14)
    np.testing.assert_allclose(ab[1, 3], cj.forward_dynamics(p, jnp.asarray(q[13]), jnp.asarray(dq[13]), jnp.asarray(u[13])),
                               rtol=1e-12)
    per = cj.CraneParams(m_c=np.array([0.5, 2.0]))
    h = cj.bias_forces(per, q[:2], dq[:2])
    np.testing.assert_allclose(h[1], cj.bias_forces(cj.CraneParams(m_c=2.0), jnp.asarray(q[1]), jnp.asarray(dq[1])), rtol=1e-13)


def test_closed_form_module_has_the_public_shapes(states):
    """``cranejax.plant.dynamics`` (no vmap: arrays of rows) returns what the
    public, vmapped functions return for a batch: M (B, 5, 5), h (B, 5)."""
    from cranejax.plant import dynamics

    q, dq, _, params = states
    p = params[0]
    M = dynamics.mass_matrix(p, jnp.asarray(q))
    assert M.shape == cj.mass_matrix(p, q).shape == (len(q), 5, 5)
    np.testing.assert_allclose(M, cj.mass_matrix(p, q), rtol=1e-14)
    np.testing.assert_allclose(M[7], paper_mass_matrix(p, q[7]), rtol=1e-12, atol=1e-12)
    h = dynamics.bias_forces(p, jnp.asarray(q), jnp.asarray(dq))
    assert h.shape == (len(q), 5)
    np.testing.assert_allclose(h, cj.bias_forces(p, q, dq), rtol=1e-13)
