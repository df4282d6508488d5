"""The crane's Lagrangian and the equations of motion derived from it by autodiff.

This module is the single source of truth for the physics.  Coordinates
q = (θs, x, l, θ1, θ2) (rad, m, m, rad, rad); inputs U = (τs, Fx, Fl, 0, 0).

Kinematics (inertial frame, z up; the jib frame rotates by θs about z with
e_r = (cos θs, sin θs, 0), e_t = (−sin θs, cos θs, 0)):

- trolley (mass m_t) at x·e_r;
- cargo (point mass m_c) at (x + l sinθ1 cosθ2)·e_r + (l sinθ2)·e_t − (l cosθ1 cosθ2)·e_z.

T = ½Jθ̇s² + ½m_t|v_t|² + ½m_c|v_c|²,  V = m_c·g·z_c.  Lagrange's equations give
M(q) q̈ + C(q, q̇) q̇ + G(q) = U with

    M(q)   = ∂²T/∂q̇²
    h(q,q̇) = C(q,q̇) q̇ + G(q) = (∂²T/∂q̇∂q) q̇ − ∂T/∂q + ∂V/∂q.

These autodiff versions are slow but unambiguous; ``_dynamics`` holds the
closed form used in simulation, tested equal to these.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from .params import CraneParams


def trolley_position(q):
    """Inertial trolley position, m, shape (3,)."""
    s, x = q[0], q[1]
    return jnp.stack([x * jnp.cos(s), x * jnp.sin(s), jnp.zeros_like(x)])


def cargo_position(q):
    """Inertial cargo position, m, shape (3,), for q of shape (5,)."""
    s, x, l, t1, t2 = q[0], q[1], q[2], q[3], q[4]
    rho = x + l * jnp.sin(t1) * jnp.cos(t2)
    eta = l * jnp.sin(t2)
    zeta = -l * jnp.cos(t1) * jnp.cos(t2)
    cs, ss = jnp.cos(s), jnp.sin(s)
    return jnp.stack([rho * cs - eta * ss, rho * ss + eta * cs, zeta])


def kinetic_energy(params: CraneParams, q, dq):
    """T(q, q̇), J.  q, dq of shape (5,)."""
    v_t = jax.jvp(trolley_position, (q,), (dq,))[1]
    v_c = jax.jvp(cargo_position, (q,), (dq,))[1]
    return 0.5 * params.J * dq[0] ** 2 + 0.5 * params.m_t * jnp.dot(v_t, v_t) + 0.5 * params.m_c * jnp.dot(v_c, v_c)


def potential_energy(params: CraneParams, q):
    """V(q) = m_c·g·z_cargo, J (zero with the cargo at the trolley's height)."""
    return params.m_c * params.g * cargo_position(q)[2]


def total_energy(params: CraneParams, q, dq):
    """T + V, J.  Conserved by the frictionless plant with U = 0."""
    return kinetic_energy(params, q, dq) + potential_energy(params, q)


def lagrangian_mass_matrix(params: CraneParams, q):
    """M(q) = ∂²T/∂q̇², shape (5, 5), by autodiff of the kinetic energy."""
    return jax.hessian(kinetic_energy, argnums=2)(params, q, jnp.zeros_like(q))


def lagrangian_bias_forces(params: CraneParams, q, dq):
    """h = C(q,q̇)q̇ + G(q), shape (5,), by autodiff of the Lagrangian."""
    dT_ddq = lambda q_: jax.grad(kinetic_energy, argnums=2)(params, q_, dq)
    mixed = jax.jvp(dT_ddq, (q,), (dq,))[1]
    dT_dq = jax.grad(kinetic_energy, argnums=1)(params, q, dq)
    dV_dq = jax.grad(potential_energy, argnums=1)(params, q)
    return mixed - dT_dq + dV_dq


def lagrangian_forward_dynamics(params: CraneParams, q, dq, u):
    """q̈ = M⁻¹(U − h) with U = (u, 0, 0), dense solve; u shape (3,)."""
    U = jnp.concatenate([u, jnp.zeros(2, dtype=u.dtype)])
    return jnp.linalg.solve(lagrangian_mass_matrix(params, q), U - lagrangian_bias_forces(params, q, dq))
