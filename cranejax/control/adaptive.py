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

from .barrier import barrier_force
from .gains import PAPER_GAINS, Gains
from ..plant.params import Friction
from ..common.pytree import pytree_dataclass, static_field

FILTER_INITS = ("paper", "plant")
ESTIMATORS = ("paper", "integral")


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

    def __post_init__(self):
        if self.filter_init not in FILTER_INITS:
            raise ValueError(f"AdaptiveController.filter_init must be one of {FILTER_INITS}, got {self.filter_init!r}")
        if self.estimator not in ESTIMATORS:
            raise ValueError(f"AdaptiveController.estimator must be one of {ESTIMATORS}, got {self.estimator!r}")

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
        k = self.gains
        qa = meas.q[:3]
        dxi = -(k.kv1 + k.kv2) * state.qv + k.kv1 * qa + k.kv2 * target
        return AdaptiveState(
            qv=self.virtual_velocity(state), xi=dxi, I=qa[2] - target[2], l0=jnp.zeros_like(state.l0)
        )

    def mass_estimate(self, state: AdaptiveState, meas, target):
        """m̂_c, kg (eq. 14, or the integral alternative)."""
        k = self.gains
        if self.estimator == "integral":
            return self.mcp0 + k.km2 * state.I
        e_l = meas.q[2] - target[2]
        i2 = state.I * state.I
        return self.mcp0 + self.g * (meas.q[2] - state.l0) / k.km1 + k.km2 * i2 / (1.0 + i2) * e_l

    def force(self, state: AdaptiveState, meas, target):
        """(τs, Fx, Fl) of eqs. (10)–(12), shape (3,)."""
        k = self.gains
        qa = meas.q[:3]
        u = -k.kp * (qa - target) + k.kv1 * (state.qv - qa)
        y = barrier_force(k.kl, qa[2], target[2], self.l_min, self.l_max)
        fl_extra = -y - self.mass_estimate(state, meas, target) * self.g
        u = u.at[2].add(fl_extra)
        if self.friction_feedforward is not None:
            u = u + self.friction_feedforward.force(self.virtual_velocity(state))
        return u
