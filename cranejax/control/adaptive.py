"""The paper's adaptive output-feedback controller (eqs. 5–15).

Virtual spring-mass filter per actuated axis i ∈ (θs, x, l), eq. (6):

    d q_v/dt = (ξ − φ q_v) / m_v
    d ξ/dt   = −(k_v1 + k_v2) q_v + k_v1 q_i + k_v2 q_di

Control law, eqs. (10)–(12), with e = q_i − q_di (13):

    τs = −k_p1 e_θs + k_vθs1 (θsv − θs)
    Fx = −k_p2 e_x  + k_vx1 (x_v − x)
    Fl = −k_p3 e_l − y(l) + k_vl1 (l_v − l) − m̂_c g

Mass estimate, eq. (14) ("paper" estimator):

    m̂_c = m̂_cp(0) + g (l − l(0)) / k_m1  +  k_m2 · I²/(1 + I²) · e_l,   I = ∫₀ᵗ e_l dt

The alternative "integral" estimator (not the paper's; offered because the
faithful one has a biased rest point, see ``cranejax.rest_point``) is

    m̂_c = m̂_cp(0) + k_m2 · I        (k_m2 then in kg/(m·s))

which puts integral action on the hoist: at rest e_l = 0 and m̂_c = m_c.

Only positions enter; the simulator hands this controller no velocity.
"""

from __future__ import annotations

import jax.numpy as jnp

from ..common.pytree import pytree_dataclass, static_field
from ..plant.params import Friction
from .barrier import barrier_force
from .gains import PAPER_GAINS, Gains
from .options import ESTIMATORS, FILTER_INITS


@pytree_dataclass
class AdaptiveState:
    """Controller state.  qv, xi: shape (3,) virtual positions and auxiliary
    filter variables (θs, x, l); I: ∫e_l dt (m·s); l0: l(0) (m)."""

    qv: jnp.ndarray
    xi: jnp.ndarray
    I: jnp.ndarray
    l0: jnp.ndarray


@pytree_dataclass
class AdaptiveController:
    """The proposed law as a pytree.

    Attributes:
      gains: ``Gains`` (default ``PAPER_GAINS``).
      g: gravity the controller assumes, m/s².
      l_min, l_max: barrier bounds l_m, l_M used in y(l), m.
      mcp0: m̂_cp(0), kg (the paper implies 0).
      friction_feedforward: ``Friction`` model fed with the virtual velocities
        d q_v/dt and added to the command (as in the paper's experiments), or None.
      filter_init: "paper" (θsv(0) = 0, x_v(0) = 0, l_v(0) = l(0), as printed)
        with ξ(0) = 0, or "plant" (q_v(0) = q_i(0), the natural generalisation,
        with ξ(0) = φ q_v(0) so that the virtual masses start at rest).
      estimator: "paper" (eq. 14) or "integral" (see module docstring).
    """

    gains: Gains = PAPER_GAINS
    g: jnp.ndarray = 9.8
    l_min: jnp.ndarray = 0.01
    l_max: jnp.ndarray = 1.0
    mcp0: jnp.ndarray = 0.0
    friction_feedforward: Friction | None = None
    filter_init: str = static_field(default="paper")
    estimator: str = static_field(default="paper")

    reads_velocity = False
    #: The tunable leaves and their sign rule ("positive" or "signed"); the
    #: tuner (``tuning.constraints``) reads this.  g, l_min, l_max, mcp0 and
    #: the friction feed-forward are physical settings, not tuned.
    PARAMS = {"gains": "positive"}

    def __post_init__(self):
        if self.filter_init not in FILTER_INITS:
            raise ValueError(f"AdaptiveController.filter_init must be one of {FILTER_INITS}, got {self.filter_init!r}")
        if self.estimator not in ESTIMATORS:
            raise ValueError(f"AdaptiveController.estimator must be one of {ESTIMATORS}, got {self.estimator!r}")

    # -- hooks the swing-aware laws (``cranejax.control.swing``) override --------
    def effective(self, state: AdaptiveState, meas, target) -> "AdaptiveController":
        """The controller whose gains act at this sampling instant: ``self``
        for fixed-gain laws; the gain-scheduled law returns a copy with the
        gains evaluated at the measured cable length and the mass estimate."""
        return self

    def signals(self, meas):
        """The axis signals (θs, x, l) that eqs. (10)–(12) and the filter
        input of eq. (6) read, shape (3,): here the measured positions."""
        return meas.q[:3]

    def swing_force(self, meas):
        """Extra input from the swing angles (τs N·m, Fx N, Fl N), shape (3,): none here."""
        return jnp.zeros_like(meas.q[:3])

    def init(self, q0, target) -> AdaptiveState:
        qa = q0[:3]
        zero = jnp.zeros_like(qa)
        if self.filter_init == "paper":
            qv = zero.at[2].set(qa[2])
            xi = zero
        else:
            qv = qa
            xi = self.gains.phi * qa
        return AdaptiveState(qv=qv, xi=xi, I=jnp.zeros_like(qa[0]), l0=qa[2])

    def virtual_velocity(self, state: AdaptiveState):
        """d q_v/dt = (ξ − φ q_v)/m_v, shape (3,)."""
        return (state.xi - self.gains.phi * state.qv) / self.gains.mv

    def rates(self, state: AdaptiveState, meas, target) -> AdaptiveState:
        c = self.effective(state, meas, target)
        k = c.gains
        qa = c.signals(meas)
        dxi = -(k.kv1 + k.kv2) * state.qv + k.kv1 * qa + k.kv2 * target
        return AdaptiveState(
            qv=c.virtual_velocity(state), xi=dxi, I=meas.q[2] - target[2], l0=jnp.zeros_like(state.l0)
        )

    def advance(self, state: AdaptiveState, meas, target, period) -> AdaptiveState:
        """The state one sampling period ``period`` (s) later with ``meas``
        held: the exact zero-order-hold discretisation of ``rates``.

        Per axis the filter y = (q_v, ξ) obeys ẏ = A y + b w with
        A = [[−φ/m_v, 1/m_v], [−K, 0]], K = k_v1 + k_v2 and the held input
        w = k_v1 s + k_v2 q_d (s: the axis signal), so

            y(h) = y* + e^{A h} (y(0) − y*),   y* = (w/K, φ w/K),

        with e^{A h} = e^{τh}[C I + h σ (A − τ I)], τ = −φ/(2 m_v),
        d = (τ² − K/m_v) h², C = cosh √d, σ = sinh √d / √d (cos, sin for
        d < 0; a series near d = 0), evaluated without overflow for fast
        overdamped filters.  ∫e_l dt grows by h (l − l_d) exactly.  Valid at any
        h·|λ| (no step-size limit)."""
        c = self.effective(state, meas, target)
        k = c.gains
        h = jnp.asarray(period, dtype=state.qv.dtype)
        K = k.kv1 + k.kv2
        w = k.kv1 * c.signals(meas) + k.kv2 * target
        qs = w / K
        d_qv, d_xi = state.qv - qs, state.xi - k.phi * qs
        tau = -0.5 * k.phi / k.mv
        d2 = (tau * tau - K / k.mv) * h * h
        e_c, e_s = _expm_terms(tau * h, d2)  # e^{τh}·C and e^{τh}·σ
        qv = qs + (e_c + h * e_s * tau) * d_qv + h * e_s / k.mv * d_xi
        xi = k.phi * qs - h * e_s * K * d_qv + (e_c - h * e_s * tau) * d_xi
        return AdaptiveState(qv=qv, xi=xi, I=state.I + h * (meas.q[2] - target[2]), l0=state.l0)

    def mass_estimate(self, state: AdaptiveState, meas, target):
        """m̂_c, kg (eq. 14, or the integral alternative)."""
        k = self.gains
        if self.estimator == "integral":
            return self.mcp0 + k.km2 * state.I
        e_l = meas.q[2] - target[2]
        i2 = state.I * state.I
        return self.mcp0 + self.g * (meas.q[2] - state.l0) / k.km1 + k.km2 * i2 / (1.0 + i2) * e_l

    def force(self, state: AdaptiveState, meas, target):
        """(τs, Fx, Fl) of eqs. (10)–(12), shape (3,), plus ``swing_force``."""
        c = self.effective(state, meas, target)
        k = c.gains
        qa = c.signals(meas)
        u = -k.kp * (qa - target) + k.kv1 * (state.qv - qa) + c.swing_force(meas)
        y = barrier_force(k.kl, meas.q[2], target[2], self.l_min, self.l_max)
        fl_extra = -y - self.mass_estimate(state, meas, target) * self.g
        u = u.at[2].add(fl_extra)
        if self.friction_feedforward is not None:
            u = u + self.friction_feedforward.force(c.virtual_velocity(state))
        return u


def _expm_terms(th, d2):
    """(e^{th}·C(d2), e^{th}·σ(d2)) with C = cosh √d2, σ = sinh √d2 / √d2
    (cos √−d2 and sin √−d2 / √−d2 for d2 < 0), elementwise; finite values
    and gradients everywhere (a series for |d2| < 1e-4, where both branches
    meet; exponents combined so that a fast overdamped filter cannot overflow)."""
    small = jnp.abs(d2) < 1e-4
    pos = d2 > 0
    safe_pos = jnp.where(pos & ~small, d2, 1.0)
    safe_neg = jnp.where(~pos & ~small, -d2, 1.0)
    r = jnp.sqrt(safe_pos)
    ep, em = jnp.exp(th + r), jnp.exp(th - r)
    c_pos, s_pos = 0.5 * (ep + em), 0.5 * (ep - em) / r
    rn = jnp.sqrt(safe_neg)
    e = jnp.exp(th)
    c_neg, s_neg = e * jnp.cos(rn), e * jnp.sin(rn) / rn
    c_ser = e * (1.0 + d2 / 2.0 + d2 * d2 / 24.0)
    s_ser = e * (1.0 + d2 / 6.0 + d2 * d2 / 120.0)
    c = jnp.where(small, c_ser, jnp.where(pos, c_pos, c_neg))
    s = jnp.where(small, s_ser, jnp.where(pos, s_pos, s_neg))
    return c, s
