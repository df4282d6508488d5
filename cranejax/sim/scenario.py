"""Scenarios: one closed-loop run's plant, start, target, disturbance and sensors.

A ``Scenario`` is a pytree; a batch of scenarios is the same pytree with a
leading axis on every leaf (``stack_scenarios``).  ``cranejax.simulate`` runs a
batch in one call with ``vmap``.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from ..plant.params import CraneParams
from ..common.pytree import pytree_dataclass
from ..common.validate import check_finite, check_nonnegative, check_open_interval, check_shape

HALF_PI = math.pi / 2


@pytree_dataclass
class Scenario:
    """One closed-loop run (all SI, angles in rad).

    plant: the true ``CraneParams`` (true cargo mass m_c, m_t, J, friction...).
    q0: initial positions (θs, x, l, θ1, θ2), shape (5,); l(0) in (l_min, l_max).
    dq0: initial velocities, shape (5,).
    target: (θsd, x_d, l_d), shape (3,); l_d in (l_min, l_max).
    kick_time: time of the disturbance impulse, s (inf: none).
    kick_dq: velocity jump applied at ``kick_time``, shape (5,) (rad/s, m/s);
      a knock on the cargo changes (θ̇1, θ̇2) only.
    u_max: actuator saturation |u_i| ≤ u_max_i for (τs N·m, Fx N, Fl N),
      shape (3,) (inf: none).
    sensor_resolution: encoder quantisation step per coordinate, shape (5,)
      (0: exact).  The measured value is round(q/step)·step.
    sensor_noise_std: additive Gaussian measurement noise per coordinate,
      shape (5,), or None for noise-free sensors (no random numbers drawn).
    seed: integer seed of the measurement noise.
    """

    plant: CraneParams
    q0: jnp.ndarray
    dq0: jnp.ndarray
    target: jnp.ndarray
    kick_time: jnp.ndarray
    kick_dq: jnp.ndarray
    u_max: jnp.ndarray
    sensor_resolution: jnp.ndarray
    sensor_noise_std: jnp.ndarray | None
    seed: jnp.ndarray

    @property
    def batch_shape(self) -> tuple:
        return tuple(np.shape(self.q0)[:-1])


def scenario(
    *,
    plant: CraneParams | None = None,
    m_c: float | None = None,
    start=(0.0, 0.0, 0.3, 0.0, 0.0),
    start_velocity=(0.0,) * 5,
    target=(math.pi / 4, 0.5, 0.5),
    kick_time: float = math.inf,
    kick_dq=(0.0,) * 5,
    u_max=(math.inf,) * 3,
    sensor_resolution=(0.0,) * 5,
    sensor_noise_std=None,
    seed: int = 0,
) -> Scenario:
    """Build and validate one scenario (defaults: the paper's Exp. 1).

    ``m_c`` (kg), if given, overrides ``plant.m_c``.  ``start`` = (θs, x, l, θ1, θ2)
    in rad/m; ``target`` = (θsd, x_d, l_d).  Raises ValueError naming the field
    when a value is out of range (cable lengths outside (l_min, l_max), swings
    outside (−π/2, π/2), negative limits, NaN).
    """
    plant = CraneParams() if plant is None else plant
    if m_c is not None:
        plant = plant.replace(m_c=m_c)
    q0 = np.asarray(start, dtype=float)
    dq0 = np.asarray(start_velocity, dtype=float)
    tgt = np.asarray(target, dtype=float)
    check_shape("start", q0, (5,))
    check_shape("start_velocity", dq0, (5,))
    check_shape("target", tgt, (3,))
    check_finite("start", q0)
    check_finite("start_velocity", dq0)
    check_finite("target", tgt)
    check_open_interval("start cable length l(0)", q0[2], plant.l_min, plant.l_max, "m")
    check_open_interval("target cable length l_d", tgt[2], plant.l_min, plant.l_max, "m")
    check_open_interval("start swing angles (θ1, θ2)", q0[3:], -HALF_PI, HALF_PI, "rad")
    kick_dq = np.asarray(kick_dq, dtype=float)
    check_shape("kick_dq", kick_dq, (5,))
    check_finite("kick_dq", kick_dq)
    if math.isnan(kick_time):
        raise ValueError("kick_time must be a time in s or inf, got nan")
    u_max = np.asarray(u_max, dtype=float)
    check_shape("u_max", u_max, (3,))
    if np.any(np.isnan(u_max)) or np.any(u_max <= 0):
        raise ValueError(f"u_max must be > 0 (allowed range (0, inf]), got {u_max.tolist()}")
    res = np.asarray(sensor_resolution, dtype=float)
    check_shape("sensor_resolution", res, (5,))
    check_nonnegative("sensor_resolution", res)
    if sensor_noise_std is not None:
        sensor_noise_std = np.asarray(sensor_noise_std, dtype=float)
        check_shape("sensor_noise_std", sensor_noise_std, (5,))
        check_nonnegative("sensor_noise_std", sensor_noise_std)
    # NumPy float64 leaves: exact under --x64, cast to the run's dtype by simulate
    return Scenario(
        plant=plant,
        q0=q0,
        dq0=dq0,
        target=tgt,
        kick_time=np.asarray(float(kick_time)),
        kick_dq=kick_dq,
        u_max=u_max,
        sensor_resolution=res,
        sensor_noise_std=sensor_noise_std,
        seed=np.asarray(seed, dtype=np.int32),
    )


def stack_scenarios(scenarios) -> Scenario:
    """Stack single scenarios (same structure) into a batch with a leading axis."""
    scenarios = list(scenarios)
    if not scenarios:
        raise ValueError("stack_scenarios needs at least one scenario")
    def stack(*xs):
        if any(isinstance(x, jax.core.Tracer) for x in xs):
            return jnp.stack(xs)
        return np.stack([np.asarray(x) for x in xs])

    return jax.tree.map(stack, *scenarios)


def index_scenarios(batch: Scenario, i) -> Scenario:
    """Scenario(s) ``i`` of a batch (an int or an index array)."""
    return jax.tree.map(lambda x: x[i], batch)
