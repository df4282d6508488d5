"""The gain-scheduled swing-feedback law (law ``"scheduled"``).

``ScheduledController`` is ``SwingFeedbackController`` whose 17 per-axis and
swing gains are smooth functions of two measured quantities: the cable length
l (m, the hoist encoder) and the controller's own mass estimate m̂_c (kg).
With the normalised coordinates

    a = tanh((l − l_center)/l_scale),   b = tanh((m̂_c − m_center)/m_scale)

and the 8 non-constant tensor Legendre functions φ_j(a, b) = P_i(a)·P_k(b),
(i, k) ∈ {0, 1, 2}² without (0, 0), each scheduled gain is

    g(l, m̂_c) = g₀ · exp(Σ_j W[r, j] φ_j)     (the 15 positive per-axis gains)
    k(l, m̂_c) = k₀ + Σ_j W[r, j] φ_j          (the 2 signed swing gains, N·m/rad, N/rad)

where g₀, k₀ are the fixed gains of the underlying law (``gains``,
``k_swing``) and W = ``schedule`` is (17, 8), rows in ``SCHEDULED`` order.
W = 0 (the default) is the unscheduled law exactly.  Tuned parameters:
18 gains + 2 swing gains + 136 weights = 156.  The scalar gains k_m1, k_m2,
k_l are not scheduled (m̂_c itself depends on them).  At a sampling instant
the gains are evaluated from that sample and held over the period, so the
filter is still advanced exactly (``AdaptiveController.advance``).
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np

from ..common.pytree import pytree_dataclass
from ..common.validate import check_finite, check_positive, check_shape
from .gains import AXIS_FIELDS
from .swing import SwingFeedbackController

#: The rows of ``schedule``: the per-axis gains (θs, x, l each), then k_swing.
SCHEDULED = tuple(f"{f}[{i}]" for f in AXIS_FIELDS for i in range(3)) + ("k_swing[0]", "k_swing[1]")
#: (i, k) degrees of the basis functions P_i(a)·P_k(b), the columns of ``schedule``.
BASIS = tuple((i, k) for i in range(3) for k in range(3) if (i, k) != (0, 0))


def _legendre(x):
    return jnp.stack([jnp.ones_like(x), x, 1.5 * x * x - 0.5])


def basis(l, m_hat, l_center, l_scale, m_center, m_scale):
    """φ_j(a, b), shape (8,), at cable length ``l`` (m) and estimate ``m_hat`` (kg)."""
    pa = _legendre(jnp.tanh((l - l_center) / l_scale))
    pb = _legendre(jnp.tanh((m_hat - m_center) / m_scale))
    return jnp.stack([pa[i] * pb[k] for i, k in BASIS])


@pytree_dataclass
class ScheduledController(SwingFeedbackController):
    """Swing feedback with gains scheduled on (l, m̂_c); see the module docstring.

    schedule: (17, 8) weights W (default zeros), rows ``SCHEDULED``, columns ``BASIS``.
    l_center, l_scale: m, the cable-length normalisation (defaults 0.45, 0.15).
    m_center, m_scale: kg, the mass-estimate normalisation (defaults 1.75, 1.25).
    Every other field as in ``SwingFeedbackController``.
    """

    schedule: jnp.ndarray = None
    l_center: jnp.ndarray = 0.45
    l_scale: jnp.ndarray = 0.15
    m_center: jnp.ndarray = 1.75
    m_scale: jnp.ndarray = 1.25

    PARAMS = {"gains": "positive", "k_swing": "signed", "schedule": "signed"}

    def __post_init__(self):
        super().__post_init__()
        w = self.schedule
        if w is None:
            w = np.zeros((len(SCHEDULED), len(BASIS)))
        elif isinstance(w, (list, tuple)):
            w = np.asarray(w, dtype=float)
        check_shape("ScheduledController.schedule", w, (len(SCHEDULED), len(BASIS)))
        check_finite("ScheduledController.schedule", w)
        object.__setattr__(self, "schedule", w)
        for name in ("l_scale", "m_scale"):
            check_positive(f"ScheduledController.{name}", getattr(self, name))

    def effective(self, state, meas, target) -> SwingFeedbackController:
        """The swing-feedback law with the gains scheduled at this sample."""
        dtype = meas.q.dtype
        m_hat = self.mass_estimate(state, meas, target)
        phi = basis(meas.q[2], m_hat, self.l_center, self.l_scale, self.m_center, self.m_scale)
        delta = jnp.asarray(self.schedule, dtype) @ phi  # (17,)
        n = 3 * len(AXIS_FIELDS)
        scale = jnp.exp(delta[:n])
        g = self.gains
        fields = {f: jnp.asarray(getattr(g, f), dtype) * scale[3 * i : 3 * i + 3] for i, f in enumerate(AXIS_FIELDS)}
        kept = {f.name: getattr(self, f.name) for f in dataclasses.fields(SwingFeedbackController)}
        return SwingFeedbackController(**dict(kept, gains=g.replace(**fields),
                                              k_swing=jnp.asarray(self.k_swing, dtype) + delta[n:]))
