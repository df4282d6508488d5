"""The paper's adaptive output-feedback law (eqs. 5-15), written once for NumPy and JAX.

Every function takes the array namespace ``xp`` (``numpy`` or ``jax.numpy``) and works on
arrays with any leading batch shape ``...``.  The controller reads positions only: its
inputs are the sampled actuated positions q_act = (theta_s, x, l) (..., 3), the targets
q_d (..., 3), the initial cable length l0 (...,) [m] and its own state

    ctrl = (q_v (..., 3), xi (..., 3), I (...,))

(virtual positions, virtual momenta, integral of e_l [m s]).  Initial state: xi = 0,
theta_sv = x_v = 0, l_v = l(0), I = 0.
"""

from __future__ import annotations

from .scenario import GAINS, PARAMS, Gains, Params


def _vec(xp, values, like):
    """A (3,) array of ``values`` with the dtype of ``like`` (avoids float64 promotion)."""
    return xp.asarray(values, dtype=like.dtype)


def initial_ctrl_state(xp, q0):
    """Controller state at t = 0 for initial configurations q0 (..., 5)."""
    zeros = xp.zeros_like(q0[..., :3])
    q_v = xp.stack([zeros[..., 0], zeros[..., 1], q0[..., 2]], axis=-1)
    return (q_v, zeros, zeros[..., 0])


def barrier_y(xp, l, e_l, g: Gains = GAINS):
    """y(l) = d/dl [k_l e_l^2 / (atan(l - l_m) atan(l_M - l))] (eq. 15); shapes (...,)."""
    a = xp.arctan(l - g.l_min)
    b = xp.arctan(g.l_max - l)
    da = 1.0 / (1.0 + (l - g.l_min) ** 2)
    db = 1.0 / (1.0 + (g.l_max - l) ** 2)
    return (-g.kl * (b * da - a * db) / (a * a * b * b) * e_l * e_l
            + 2.0 * g.kl * e_l / (a * b))


def control_law(xp, q_act, q_d, l0, ctrl, g: Gains = GAINS, p: Params = PARAMS):
    """Control output U (..., 5) = (tau_s [N m], F_x [N], F_l [N], 0, 0) (eqs. 11-15)."""
    q_v, _, integ = ctrl
    e = q_act - q_d
    kp = _vec(xp, g.kp, q_act)
    kv1 = _vec(xp, g.kv1, q_act)
    l, e_l = q_act[..., 2], e[..., 2]
    m_hat = p.g * (l - l0) / g.km1 + g.km2 * integ ** 2 / (1.0 + integ ** 2) * e_l
    pd = -kp * e + kv1 * (q_v - q_act)
    f_l = pd[..., 2] - barrier_y(xp, l, e_l, g) - m_hat * p.g
    zero = xp.zeros_like(l)
    return xp.stack([pd[..., 0], pd[..., 1], f_l, zero, zero], axis=-1)


def ctrl_derivative(xp, ctrl, q_act, q_d, g: Gains = GAINS):
    """Time derivative of the controller state with q_act (..., 3) held (eqs. 5-6)."""
    q_v, xi, _ = ctrl
    mv, phi = _vec(xp, g.mv, q_act), _vec(xp, g.phi, q_act)
    kv1, kv2 = _vec(xp, g.kv1, q_act), _vec(xp, g.kv2, q_act)
    d_qv = (xi - phi * q_v) / mv
    d_xi = -(kv1 + kv2) * q_v + kv1 * q_act + kv2 * q_d
    d_i = q_act[..., 2] - q_d[..., 2]
    return (d_qv, d_xi, d_i)


def _expm_terms(xp, th, d2):
    """(e^th·C(d2), e^th·σ(d2)), C = cosh √d2, σ = sinh √d2 / √d2 (cos and sin for d2 < 0, a
    series for |d2| < 1e-4): the core's ``cranejax.control.adaptive._expm_terms`` in ``xp``."""
    small = xp.abs(d2) < 1e-4
    pos = d2 > 0
    r = xp.sqrt(xp.where(pos & ~small, d2, 1.0))
    ep, em = xp.exp(th + r), xp.exp(th - r)
    rn = xp.sqrt(xp.where(~pos & ~small, -d2, 1.0))
    e = xp.exp(th)
    c = xp.where(small, e * (1.0 + d2 / 2.0 + d2 * d2 / 24.0), xp.where(pos, 0.5 * (ep + em), e * xp.cos(rn)))
    s = xp.where(small, e * (1.0 + d2 / 6.0 + d2 * d2 / 120.0), xp.where(pos, 0.5 * (ep - em) / r, e * xp.sin(rn) / rn))
    return c, s


def ctrl_zoh(xp, ctrl, q_act, q_d, h, g: Gains = GAINS):
    """Advance the controller state by one sampling period h [s] with q_act held: the exact
    zero-order-hold solution of ``ctrl_derivative``, as the core's ``AdaptiveController.advance``
    (per axis y = (q_v, xi) obeys y' = A y + b w; y(h) = y* + e^{Ah} (y(0) − y*), see there)."""
    q_v, xi, integ = ctrl
    mv, phi = _vec(xp, g.mv, q_act), _vec(xp, g.phi, q_act)
    kv1, kv2 = _vec(xp, g.kv1, q_act), _vec(xp, g.kv2, q_act)
    k = kv1 + kv2
    qs = (kv1 * q_act + kv2 * q_d) / k
    d_qv, d_xi = q_v - qs, xi - phi * qs
    tau = -0.5 * phi / mv
    e_c, e_s = _expm_terms(xp, tau * h, (tau * tau - k / mv) * h * h)
    q_v = qs + (e_c + h * e_s * tau) * d_qv + h * e_s / mv * d_xi
    xi = phi * qs - h * e_s * k * d_qv + (e_c - h * e_s * tau) * d_xi
    return (q_v, xi, integ + h * (q_act[..., 2] - q_d[..., 2]))
