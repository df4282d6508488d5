"""Timing baseline: the version a competent JAX user writes first.

Dynamics by autodiff of the Lagrangian L = T - V (M(q) = Hessian of T in q', the
velocity-product and gravity terms by jacfwd/grad, q'' by ``jnp.linalg.solve``), the same
controller as every peer (``benchmarks.controller``), ``vmap`` over scenarios and
``lax.scan`` over control periods (zero-order hold, 5 RK4 plant steps of 1 ms per 5 ms
period, controller states advanced by the core's exact zero-order hold over 5 ms with the
sample held, ``benchmarks.controller.ctrl_zoh``).

Shapes: one scenario has q, dq (5,), controller state (q_v (3,), xi (3,), I ()), target
(3,); the batched rollout maps over a leading axis B.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from . import controller as ctl
from .scenario import DT, PARAMS, SUBSTEPS, TS, Params, exp1_batch, n_periods


def cargo_position(q):
    """Cargo position (3,) [m] in the world frame for one configuration q (5,)."""
    s, x, l, t1, t2 = q
    e_r = jnp.stack([jnp.cos(s), jnp.sin(s), 0.0 * s])
    e_t = jnp.stack([-jnp.sin(s), jnp.cos(s), 0.0 * s])
    e_z = jnp.stack([0.0 * s, 0.0 * s, 1.0 + 0.0 * s])
    return ((x + l * jnp.sin(t1) * jnp.cos(t2)) * e_r + l * jnp.sin(t2) * e_t
            - l * jnp.cos(t1) * jnp.cos(t2) * e_z)


def kinetic(q, dq, p: Params = PARAMS):
    """Kinetic energy T [J] of one configuration; q, dq (5,)."""
    s, x = q[0], q[1]
    ds, dx = dq[0], dq[1]
    e_r = jnp.stack([jnp.cos(s), jnp.sin(s), 0.0 * s])
    e_t = jnp.stack([-jnp.sin(s), jnp.cos(s), 0.0 * s])
    v_trolley = dx * e_r + x * ds * e_t
    v_cargo = jax.jvp(cargo_position, (q,), (dq,))[1]
    return (0.5 * p.J * ds ** 2 + 0.5 * p.m_t * v_trolley @ v_trolley
            + 0.5 * p.m_c * v_cargo @ v_cargo)


def potential(q, p: Params = PARAMS):
    """Potential energy V = m_c g z_cargo [J]; q (5,)."""
    _, _, l, t1, t2 = q
    return p.m_c * p.g * (-l * jnp.cos(t1) * jnp.cos(t2))


def mass_matrix(q, p: Params = PARAMS):
    """M(q) (5, 5) = d^2 T / dq'^2 (T is quadratic in q', so any q' gives the same)."""
    return jax.hessian(kinetic, argnums=1)(q, jnp.zeros_like(q), p)


def bias_forces(q, dq, p: Params = PARAMS):
    """C(q, dq) dq + G(q) (5,) from Lagrange: d/dt dT/dq' - dT/dq + dV/dq."""
    dtdqd = lambda qq: jax.grad(kinetic, argnums=1)(qq, dq, p)
    mixed = jax.jacfwd(dtdqd)(q) @ dq
    return mixed - jax.grad(kinetic, argnums=0)(q, dq, p) + jax.grad(potential)(q, p)


def accel(q, dq, u, p: Params = PARAMS):
    """q'' (5,) = M^-1 (U - C dq - G)."""
    return jnp.linalg.solve(mass_matrix(q, p), u - bias_forces(q, dq, p))


def rk4_step(q, dq, u, h=DT, p: Params = PARAMS):
    """One classical RK4 step of size h [s] of (q, dq) with input u held."""
    def f(y):
        return (y[1], accel(y[0], y[1], u, p))

    def add(y, k, c):
        return (y[0] + c * k[0], y[1] + c * k[1])

    y = (q, dq)
    k1 = f(y)
    k2 = f(add(y, k1, 0.5 * h))
    k3 = f(add(y, k2, 0.5 * h))
    k4 = f(add(y, k3, h))
    return tuple(yi + (h / 6.0) * (a + 2 * b + 2 * c + d)
                 for yi, a, b, c, d in zip(y, k1, k2, k3, k4))


def control_period(state, target, l0, p: Params = PARAMS):
    """One sampled-data period of one scenario: sample q, compute u, hold it for 5 steps."""
    q, dq, ctrl = state
    q_act = q[:3]
    u = ctl.control_law(jnp, q_act, target, l0, ctrl, p=p)
    ctrl = ctl.ctrl_zoh(jnp, ctrl, q_act, target, TS)
    q, dq = jax.lax.fori_loop(0, SUBSTEPS, lambda _, y: rk4_step(*y, u, DT, p), (q, dq))
    return (q, dq, ctrl), u


def rollout_one(q0, dq0, target, n: int, p: Params = PARAMS):
    """Closed-loop rollout of one scenario for n control periods; returns final (q, dq, ctrl)."""
    state = (q0, dq0, ctl.initial_ctrl_state(jnp, q0))
    step = lambda s, _: (control_period(s, target, q0[2], p)[0], None)
    return jax.lax.scan(step, state, None, length=n)[0]


def make_rollout(batch: int, duration_s: float, dtype=jnp.float32, p: Params = PARAMS):
    """Jitted batched rollout of Exp. 1 and its inputs.

    Returns (fn, args): ``fn(*args)`` runs ``batch`` scenarios for ``duration_s`` seconds and
    returns the final state pytree (q (B, 5), dq (B, 5), ctrl).  float64 needs x64 enabled.
    """
    n = n_periods(duration_s)
    fn = jax.jit(jax.vmap(lambda q0, dq0, tg: rollout_one(q0, dq0, tg, n, p)))
    args = tuple(jnp.asarray(a) for a in exp1_batch(batch, dtype))
    return fn, args


def open_loop(q0, dq0, u_seq, p: Params = PARAMS):
    """Open-loop RK4 (1 ms) of one scenario under inputs u_seq (N, 5), one per step.

    Returns q at every step end (N, 5) and dq (N, 5).  Used to check the MuJoCo model.
    """
    def step(y, u):
        y = rk4_step(y[0], y[1], u, DT, p)
        return y, y

    _, (qs, dqs) = jax.lax.scan(step, (q0, dq0), u_seq)
    return qs, dqs
