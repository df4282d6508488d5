"""The interface every controller implements, and the measurement type.

A controller is an immutable pytree (its gains and options are the leaves
that ``jax.grad`` differentiates) with four pure methods and one class
attribute, the ``Controller`` protocol::

    init(q0, target)                   -> state        # controller state pytree
    force(state, meas, target)         -> u, (3,)      # (τs N·m, Fx N, Fl N)
    rates(state, meas, target)         -> d state/dt   # same pytree as state
    advance(state, meas, target, h)    -> state(t + h) # meas held over a period h
    mass_estimate(state, meas, target) -> m̂_c, kg      # for recording
    reads_velocity: bool                               # class attribute

``q0``: (5,) initial positions (θs rad, x m, l m, θ1 rad, θ2 rad); ``target``:
(3,) (θsd rad, x_d m, l_d m); ``meas``: a ``Measurement``.  The simulator
builds ``Measurement(q, dq)`` with ``dq=None`` for controllers that do not
read velocities, so an output-feedback law never receives a velocity at all.
Under sampled control ``force`` is held over each period Ts while the state
advances by ``advance`` (``cranejax.sim.rollout.control``); in continuous mode
``rates`` is integrated with the plant.  A law whose state equations are linear
with the sample held gives its exact discretisation (``AdaptiveController``
and the swing-aware laws do, ``AdaptiveController.advance``); any other may use
``rk4_advance`` (one RK4 step of ``rates``); the static ``LQRController``
returns its state unchanged.  ``AdaptiveController`` (eqs. 5–15),
the swing-aware laws of ``cranejax.control.swing`` and ``LQRController``
implement it.
"""

from __future__ import annotations

from typing import Any, ClassVar, Protocol, runtime_checkable

from ..common.pytree import pytree_dataclass
from ..common.rk4 import rk4


@pytree_dataclass
class Measurement:
    """What a controller sees at a sampling instant.

    q: measured positions (θs rad, x m, l m, θ1 rad, θ2 rad), shape (5,).
    dq: measured velocities, shape (5,), or None for output-feedback laws.
    """

    q: object
    dq: object = None


@runtime_checkable
class Controller(Protocol):
    """A control law as ``simulate`` drives it (see the module docstring).

    All methods are pure functions of their arguments and of the
    controller's own pytree leaves (no side effects, traceable by ``jit``,
    ``vmap`` and ``grad``).  ``isinstance(obj, Controller)`` checks that the
    four methods and ``reads_velocity`` exist (not their signatures)."""

    reads_velocity: ClassVar[bool]

    def init(self, q0: Any, target: Any) -> Any:
        """The controller state at t = 0 for initial positions ``q0`` (5,)."""
        ...

    def force(self, state: Any, meas: Measurement, target: Any) -> Any:
        """The actuator input u = (τs N·m, Fx N, Fl N), shape (3,)."""
        ...

    def rates(self, state: Any, meas: Measurement, target: Any) -> Any:
        """d state / dt, a pytree shaped like ``state``."""
        ...

    def advance(self, state: Any, meas: Measurement, target: Any, period: Any) -> Any:
        """The state ``period`` s later with ``meas`` held (sampled control)."""
        ...

    def mass_estimate(self, state: Any, meas: Measurement, target: Any) -> Any:
        """The controller's cargo-mass estimate m̂_c, kg (scalar)."""
        ...


def rk4_advance(controller, state, meas: Measurement, target, period):
    """``advance`` by one RK4 step of ``controller.rates`` over ``period`` s
    with ``meas`` held: exact to 4th order, for laws without a closed form."""
    return rk4(lambda c: controller.rates(c, meas, target), state, period)
