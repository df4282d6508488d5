"""The small interface every controller implements, and the measurement type.

A controller is an immutable pytree with three pure methods::

    init(q0, target)              -> state            # controller state pytree
    force(state, meas, target)    -> u, shape (3,)    # (τs N·m, Fx N, Fl N)
    rates(state, meas, target)    -> d state / dt     # same pytree as state
    mass_estimate(state, meas, target) -> m̂_c, kg   # for recording

plus a class attribute ``reads_velocity``.  The simulator builds
``Measurement(q, dq)`` with ``dq=None`` for controllers that do not read
velocities, so an output-feedback law never receives a velocity at all.
"""

from __future__ import annotations

from ..common.pytree import pytree_dataclass


@pytree_dataclass
class Measurement:
    """What a controller sees at a sampling instant.

    q: measured positions (θs rad, x m, l m, θ1 rad, θ2 rad), shape (5,).
    dq: measured velocities, shape (5,), or None for output-feedback laws.
    """

    q: object
    dq: object = None
