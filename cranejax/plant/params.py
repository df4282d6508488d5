"""Plant parameters: the crane's masses, inertia, gravity, cable bounds, friction.

All values SI.  Defaults are the paper's platform (Section IV):
m_t = 8 kg, J = 6.8 kg·m², g = 9.8 m/s², m_c = 1 kg, l_m = 0.01 m, l_M = 1 m.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ..common.pytree import pytree_dataclass
from ..common.validate import check_finite, check_nonnegative, check_positive, check_shape


@pytree_dataclass
class Friction:
    """Per-axis friction f(v) = f1·tanh(f2·v) + f3·|v|·v (paper, Section IV).

    Each field has shape (3,) in the axis order (slew, trolley, hoist):

    - ``f1``: Coulomb-like level, N·m for slew, N for trolley and hoist;
    - ``f2``: tanh slope, s/rad for slew, s/m for trolley and hoist;
    - ``f3``: quadratic viscous coefficient, N·m·s²/rad² (slew), N·s²/m² (others).

    The force opposes motion: the plant sees U = U_applied − f(q̇_actuated).
    """

    f1: jnp.ndarray
    f2: jnp.ndarray
    f3: jnp.ndarray

    def __post_init__(self):
        for name in ("f1", "f2", "f3"):
            value = getattr(self, name)
            check_shape(f"Friction.{name}", value, (3,))
            check_nonnegative(f"Friction.{name}", value)

    def force(self, v):
        """Friction force/torque for actuated velocities ``v`` of shape (3,)."""
        return self.f1 * jnp.tanh(self.f2 * v) + self.f3 * jnp.abs(v) * v

    def slope(self, v):
        """d f / d v elementwise, shape (3,): f1·f2·sech²(f2·v) + 2·f3·|v|."""
        t = jnp.tanh(self.f2 * v)
        return self.f1 * self.f2 * (1.0 - t * t) + 2.0 * self.f3 * jnp.abs(v)


#: The paper's identified friction coefficients (slew, trolley, hoist).
PAPER_FRICTION = Friction(
    f1=np.array([34.11, 35.77, 38.0]),
    f2=np.array([1.0, 8000.11, 2000.0]),
    f3=np.array([0.329, 90.0, 88.0]),
)


@pytree_dataclass
class CraneParams:
    """Physical parameters of the tower crane (a pytree; every field a leaf).

    Attributes:
      m_c: cargo mass, kg (> 0).
      m_t: trolley mass, kg (> 0).
      J: jib moment of inertia about the mast, kg·m² (> 0).
      g: gravitational acceleration, m/s² (> 0).
      l_min: lower cable bound l_m, m (> 0).
      l_max: upper cable bound l_M, m (> l_min).
      friction: ``Friction`` or None for the frictionless plant (the default).
        None versus a ``Friction`` changes the pytree structure, so the two
        compile separately; within a batch all scenarios share the choice.

    Raises ValueError naming the field when a value is non-positive or non-finite.
    Leaves may carry a leading batch axis (one plant per scenario).
    """

    m_c: jnp.ndarray = 1.0
    m_t: jnp.ndarray = 8.0
    J: jnp.ndarray = 6.8
    g: jnp.ndarray = 9.8
    l_min: jnp.ndarray = 0.01
    l_max: jnp.ndarray = 1.0
    friction: Friction | None = None

    def __post_init__(self):
        check_positive("CraneParams.m_c", self.m_c, "kg")
        check_positive("CraneParams.m_t", self.m_t, "kg")
        check_positive("CraneParams.J", self.J, "kg·m²")
        check_positive("CraneParams.g", self.g, "m/s²")
        check_positive("CraneParams.l_min", self.l_min, "m")
        check_finite("CraneParams.l_max", self.l_max)
        if not any(isinstance(v, jax.core.Tracer) for v in (self.l_max, self.l_min)):  # NumPy: JAX need not start
            check_positive("CraneParams.l_max - l_min", np.asarray(self.l_max, float) - np.asarray(self.l_min, float), "m")
        if self.friction is not None and not isinstance(self.friction, Friction):
            raise TypeError(f"CraneParams.friction must be a Friction or None, got {type(self.friction).__name__}")
