"""Analysis of the adaptive law: its biased rest point and the Lyapunov monitor.

Rest point (docs/model.md §8, #rest-point).  m̂_cp = m̂_cp(0) + g (l − l(0))/k_m1 depends on l
alone, so at l = l_d it is fixed whatever the true mass: Theorem 1's
e_l → 0 and m̂_c → m_c cannot both hold.  At rest (θ1 = θ2 = 0, θs = θsd,
x = x_d, filter at equilibrium l_v = (k_v1 l + k_v2 l_d)/(k_v1 + k_v2)), the
hoist force balances gravity, F_l = −m_c g, with

    F_l = −k_p3 e − y(l) − k_v1 k_v2/(k_v1 + k_v2) e − m̂_c g,
    m̂_c = m̂_cp(0) + g (l − l(0))/k_m1 + k_m2 e        (I = ∫e dt → ±∞ when e ≠ 0)

``rest_point`` solves that scalar equation for l by bisection on (l_m, l_M).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ..control.barrier import barrier_force, barrier_potential
from ..plant.dynamics import mass_matrix
from ..plant.lagrangian import potential_energy


def _hoist_residual(ctrl, m_c, g, l, l_d, l0):
    k = ctrl.gains
    e = l - l_d
    kv1, kv2 = float(k.kv1[2]), float(k.kv2[2])
    y = float(barrier_force(float(k.kl), l, l_d, float(ctrl.l_min), float(ctrl.l_max)))  # numpy: no dispatch
    if ctrl.estimator == "integral":
        raise ValueError("the integral estimator's rest point is e_l = 0, m̂_c = m_c; no prediction needed")
    m_hat = float(ctrl.mcp0) + float(ctrl.g) * (l - l0) / float(k.km1) + float(k.km2) * e
    f_l = -float(k.kp[2]) * e - y - kv1 * kv2 / (kv1 + kv2) * e - m_hat * float(ctrl.g)
    return f_l + m_c * g, m_hat


def rest_point(controller, params, l0: float, target) -> dict:
    """Predicted rest point of the paper's law on a frictionless plant.

    Args: controller (``AdaptiveController`` with the "paper" estimator),
    params (true ``CraneParams``), l0 = l(0) in m, target (θsd, x_d, l_d).
    Returns dict(l=l*, e_l=l* − l_d, m_hat=m̂_c*, q=(θsd, x_d, l*, 0, 0)).
    """
    target = np.asarray(target, dtype=float)
    l_d, m_c, g = float(target[2]), float(params.m_c), float(params.g)
    lo, hi = float(controller.l_min) + 1e-9, float(controller.l_max) - 1e-9
    r_lo = _hoist_residual(controller, m_c, g, lo, l_d, l0)[0]
    r_hi = _hoist_residual(controller, m_c, g, hi, l_d, l0)[0]
    if np.sign(r_lo) == np.sign(r_hi):
        raise ValueError("no rest point inside (l_min, l_max): the hoist force cannot balance gravity")
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if mid == lo or mid == hi:  # adjacent floats: every further step would leave (lo, hi) as they are
            break
        r_mid = _hoist_residual(controller, m_c, g, mid, l_d, l0)[0]
        if np.sign(r_mid) == np.sign(r_lo):
            lo, r_lo = mid, r_mid
        else:
            hi = mid
    l_star = 0.5 * (lo + hi)
    m_hat = _hoist_residual(controller, m_c, g, l_star, l_d, l0)[1]
    return {"l": l_star, "e_l": l_star - l_d, "m_hat": m_hat,
            "q": np.array([target[0], target[1], l_star, 0.0, 0.0])}


def lyapunov(controller, params, traj):
    """V(t) of eq. (17) along a recorded trajectory of the adaptive law, J,
    shape (..., T).  The term g∫₀^{e_l} m̂_cs is evaluated with I frozen at its
    current value (k_m2 I²/(1+I²) e_l²/2), which is what eq. (18) implicitly
    assumes; the printed claim V̇ ≤ 0 ignores that I changes.  One jitted
    program per argument structure and shapes (op by op, its ~60 operations
    took 2.5-3.5 s to dispatch and compile on a first call)."""
    return _lyapunov(controller, params, traj)


@jax.jit
def _lyapunov(controller, params, traj):
    k = controller.gains

    def one(params, q, dq, cs, target):
        M = mass_matrix(params, q)
        e = q[:3] - target
        kin = 0.5 * dq @ M @ dq
        pot = potential_energy(params, q) + params.m_c * params.g * q[2]  # m_c g l (1 − c1 c2)
        m_cp = controller.mcp0 + controller.g * (q[2] - cs.l0) / k.km1
        i2 = cs.I * cs.I
        vv = (cs.xi - k.phi * cs.qv) / k.mv
        qa = q[:3]
        virt = 0.5 * jnp.sum(k.mv * vv**2 + k.kv1 * (cs.qv - qa) ** 2 + k.kv2 * (target - cs.qv) ** 2)
        return (kin + pot + 0.5 * jnp.sum(k.kp * e * e) + 0.5 * k.km1 * (params.m_c - m_cp) ** 2
                + controller.g * k.km2 * i2 / (1 + i2) * e[2] ** 2 / 2
                + barrier_potential(k.kl, q[2], target[2], controller.l_min, controller.l_max) + virt)

    fn = jax.vmap(one, in_axes=(None, 0, 0, 0, None))  # over time
    if traj.q.ndim == 3:  # over the batch; the plant may be shared or per scenario
        fn = jax.vmap(fn, in_axes=(0 if np.ndim(params.m_c) else None, 0, 0, 0, 0))
    return fn(params, traj.q, traj.dq, traj.controller_state, traj.target)
