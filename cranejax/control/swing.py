"""Swing-aware laws: the paper's law plus the measured swing angles.

The paper's law (``AdaptiveController``, eqs. 10–12) never reads θ1 or θ2; it
damps the swing only through the cargo's reaction on the jib and the trolley,
which bounds the robust swing decay rate (``studies.linear_bound``).  The
hardware measures both angles (encoders), so these laws add them, still
velocity-free (positions only, quantised and noisy like every measurement).
Pairing as in the linearisation: the slew couples to the tangential swing θ2,
the trolley to the radial swing θ1; the hoist is unchanged.

- ``SwingFeedbackController`` (law ``"swing_feedback"``): eqs. (10)–(12) plus

      τs += k_swing[0]·θ2,   Fx += k_swing[1]·θ1     (N·m/rad, N/rad; signed)

- ``EnhancedCouplingController`` (law ``"enhanced_coupling"``): the composite
  signals χ_s = θs + lam[0]·θ2 and χ_x = x + lam[1]·θ1 (rad/rad, m/rad; signed)
  replace θs and x in eqs. (10)–(11) and in the filter input of eq. (6).

Both keep every other part of the paper's law (filter, estimator, barrier,
friction feed-forward) and take its options (estimator, filter_init, ...).
With the swing terms zero they are the paper's law exactly.  The gain-scheduled
law built on ``SwingFeedbackController`` is ``cranejax.control.scheduled``.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from ..common.pytree import pytree_dataclass
from ..common.validate import check_finite, check_shape
from .adaptive import AdaptiveController


def _vector2(name, value):
    if isinstance(value, (list, tuple)):
        value = np.asarray(value, dtype=float)
    check_shape(name, value, (2,))
    check_finite(name, value)
    return value


@pytree_dataclass
class SwingFeedbackController(AdaptiveController):
    """The paper's law plus swing-angle feedback on the slew and the trolley.

    k_swing: (2,) (k_θ2→τs N·m/rad, k_θ1→Fx N/rad), any sign (default 0: the
    paper's law).  Every other field as in ``AdaptiveController``.
    """

    k_swing: jnp.ndarray = (0.0, 0.0)

    #: Tunable leaves and their sign rule ("positive" or "signed").
    PARAMS = {"gains": "positive", "k_swing": "signed"}

    def __post_init__(self):
        super().__post_init__()
        object.__setattr__(self, "k_swing", _vector2("SwingFeedbackController.k_swing", self.k_swing))

    def swing_force(self, meas):
        """(k_swing[0]·θ2, k_swing[1]·θ1, 0), shape (3,)."""
        k = jnp.asarray(self.k_swing, meas.q.dtype)
        return jnp.stack([k[0] * meas.q[4], k[1] * meas.q[3], jnp.zeros_like(meas.q[2])])


@pytree_dataclass
class EnhancedCouplingController(AdaptiveController):
    """The paper's law on composite signals χ = (θs + lam[0]·θ2, x + lam[1]·θ1, l).

    lam: (2,) (rad/rad, m/rad), any sign (default 0: the paper's law).
    Every other field as in ``AdaptiveController``.
    """

    lam: jnp.ndarray = (0.0, 0.0)

    PARAMS = {"gains": "positive", "lam": "signed"}

    def __post_init__(self):
        super().__post_init__()
        object.__setattr__(self, "lam", _vector2("EnhancedCouplingController.lam", self.lam))

    def signals(self, meas):
        """(θs + lam[0]·θ2, x + lam[1]·θ1, l), shape (3,)."""
        q = meas.q
        lam = jnp.asarray(self.lam, q.dtype)
        return jnp.stack([q[0] + lam[0] * q[4], q[1] + lam[1] * q[3], q[2]])
