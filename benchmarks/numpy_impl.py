"""NumPy peers: the closed loop vectorised over the batch, and a per-scenario solve_ivp.

``rollout_numpy``: the same sampled-data loop as ``reference_jax`` (5 ms zero-order hold,
RK4 at 1 ms, controller states by the exact zero-order hold of the core), with NumPy arrays of shape (B, ...)
and the hand-derived dynamics of ``closed_form`` (unrolled batched Cholesky, no LAPACK
call).  The Python loop runs over time steps only, never over scenarios.

``rollout_solve_ivp``: one scenario, plain ``scipy.integrate.solve_ivp`` (RK45, adaptive)
on the 12-state continuous closed loop (plant q, dq and controller q_v, xi, I), i.e.
*continuous* control, not sampled-data: it integrates a different (continuous-time) closed
loop, so its final state is not expected to match the sampled-data peers.
"""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp

from . import closed_form as cf
from . import controller as ctl
from .scenario import DT, SUBSTEPS, TS, exp1_batch, n_periods


def rk4_step(q, dq, u, h=DT):
    """One RK4 step of size h [s] for the batch; q, dq, u (B, 5)."""
    def f(q_, dq_):
        return dq_, cf.accel(np, q_, dq_, u)

    k1q, k1v = f(q, dq)
    k2q, k2v = f(q + 0.5 * h * k1q, dq + 0.5 * h * k1v)
    k3q, k3v = f(q + 0.5 * h * k2q, dq + 0.5 * h * k2v)
    k4q, k4v = f(q + h * k3q, dq + h * k3v)
    return (q + (h / 6.0) * (k1q + 2 * k2q + 2 * k3q + k4q),
            dq + (h / 6.0) * (k1v + 2 * k2v + 2 * k3v + k4v))


def rollout_numpy(q0, dq0, target, n: int):
    """Sampled-data closed loop for n control periods.

    q0, dq0 (B, 5), target (B, 3), all one float dtype.  Returns final (q, dq) (B, 5).
    """
    q, dq = q0.copy(), dq0.copy()
    l0 = q0[:, 2].copy()
    c = ctl.initial_ctrl_state(np, q0)
    for _ in range(n):
        q_act = q[:, :3].copy()
        u = ctl.control_law(np, q_act, target, l0, c)
        c = ctl.ctrl_zoh(np, c, q_act, target, TS)
        for _ in range(SUBSTEPS):
            q, dq = rk4_step(q, dq, u)
    return q, dq


def make_rollout(batch: int, duration_s: float, dtype=np.float32):
    """(fn, args) with ``fn(*args)`` running Exp. 1 x batch; see ``rollout_numpy``."""
    n = n_periods(duration_s)
    return (lambda q0, dq0, tg: rollout_numpy(q0, dq0, tg, n)), exp1_batch(batch, dtype)


def continuous_rhs(_t, y, target, l0):
    """d/dt of y = (q (5), dq (5), q_v (3), xi (3), I) (17,) under continuous control."""
    q, dq = y[0:5], y[5:10]
    c = (y[10:13], y[13:16], y[16])
    u = ctl.control_law(np, q[:3], target, l0, c)
    d_c = ctl.ctrl_derivative(np, c, q[:3], target)
    ddq = cf.accel(np, q, dq, u)
    return np.concatenate([dq, ddq, d_c[0], d_c[1], [d_c[2]]])


def rollout_solve_ivp(q0, dq0, target, duration_s: float, rtol=1e-8, atol=1e-10):
    """One scenario (q0, dq0 (5,), target (3,)) with continuous control, RK45 adaptive.

    Returns (final q (5,), final dq (5,), number of RHS evaluations).
    """
    q0 = np.asarray(q0, np.float64)
    c0 = ctl.initial_ctrl_state(np, q0)
    y0 = np.concatenate([q0, np.asarray(dq0, np.float64), c0[0], c0[1], [c0[2]]])
    sol = solve_ivp(continuous_rhs, (0.0, duration_s), y0, method="RK45", rtol=rtol,
                    atol=atol, args=(np.asarray(target, np.float64), q0[2]))
    return sol.y[0:5, -1], sol.y[5:10, -1], sol.nfev
