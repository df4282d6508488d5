"""Scenarios: one closed-loop run's plant, start, target, disturbance and sensors.

A ``Scenario`` is a pytree; a batch of scenarios is the same pytree with a
leading axis on every leaf (``stack_scenarios`` of single scenarios, or
``scenarios_from_arrays`` straight from arrays, validated vectorised with the
same checks and messages as ``scenario``).  ``cranejax.simulate`` runs a
batch in one call with ``vmap``.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from ..common.pytree import pytree_dataclass
from ..common.validate import check, check_finite, check_nonnegative, check_open_interval, check_positive, check_shape
from ..plant.params import CraneParams, Friction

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
    delay: int32, measurement delay in whole control periods (the controller
      at instant k reads the sample taken at instant max(k − delay, 0)), or
      None for none (the default).  Sampled control only.
    actuator_lag: first-order lag τ per actuator (τs, Fx, Fl), shape (3,), s
      (0: none on that axis), or None for ideal actuators (the default).  The
      applied input follows u̇_a = clip((u_cmd − u_a)/τ, −r, r).
    rate_limit: |u̇_a| ≤ r per actuator, shape (3,) (N·m/s, N/s, N/s; inf:
      none), or None.  A finite r needs τ > 0 on its axis.  Sampled control only.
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
    delay: jnp.ndarray | None = None
    actuator_lag: jnp.ndarray | None = None
    rate_limit: jnp.ndarray | None = None

    @property
    def batch_shape(self) -> tuple:
        return tuple(np.shape(self.q0)[:-1])


#: per-scenario shape of each array argument of ``scenario`` / ``scenarios_from_arrays``
SHAPES = {"m_c": (), "start": (5,), "start_velocity": (5,), "target": (3,), "kick_time": (), "kick_dq": (5,),
          "u_max": (3,), "sensor_resolution": (5,), "sensor_noise_std": (5,), "seed": (),
          "delay": (), "actuator_lag": (3,), "rate_limit": (3,)}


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
    delay: int | None = None,
    actuator_lag=None,
    rate_limit=None,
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
    return _validated(plant, start, start_velocity, target, float(kick_time), kick_dq, u_max, sensor_resolution,
                      sensor_noise_std, seed, batched=False, delay=delay, actuator_lag=actuator_lag,
                      rate_limit=rate_limit)


def scenarios_from_arrays(
    *,
    plant: CraneParams | None = None,
    m_c=None,
    start=(0.0, 0.0, 0.3, 0.0, 0.0),
    start_velocity=(0.0,) * 5,
    target=(math.pi / 4, 0.5, 0.5),
    kick_time=math.inf,
    kick_dq=(0.0,) * 5,
    u_max=(math.inf,) * 3,
    sensor_resolution=(0.0,) * 5,
    sensor_noise_std=None,
    seed=0,
    delay=None,
    actuator_lag=None,
    rate_limit=None,
    batch: int | None = None,
) -> Scenario:
    """A batch of B scenarios built from arrays and validated in one
    vectorised pass: what ``stack_scenarios([scenario(...), ...])`` gives,
    at array speed (10⁶ scenarios in well under 2 s).

    Every argument is either one scenario's value (shape as in ``scenario``:
    ``m_c``, ``kick_time``, ``seed`` scalars; ``start`` (5,), ``target`` (3,)
    ...; shared by all scenarios) or an array with a leading axis B
    (``m_c`` (B,), ``start`` (B, 5), ``target`` (B, 3), ...).  ``plant``'s
    leaves may be scalars or (B,) (friction (B, 3)).  ``batch`` gives B when
    no argument has the leading axis (default 1).  Units as in ``scenario``.

    Raises ValueError with ``scenario``'s message for the first bad scenario,
    plus `` (scenario i)``, e.g. ``start cable length l(0) must lie in the
    open interval (0.01, 1.0) m, got 1.2 (scenario 7)``.  Leaves are
    float64 NumPy arrays (``seed`` int32) with the leading axis B.
    """
    if batch is not None and not (isinstance(batch, (int, np.integer)) and batch >= 1):
        raise ValueError(f"batch must be an integer >= 1, got {batch!r}")
    plant = CraneParams() if plant is None else plant
    given = dict(m_c=m_c, start=start, start_velocity=start_velocity, target=target, kick_time=kick_time,
                 kick_dq=kick_dq, u_max=u_max, sensor_resolution=sensor_resolution,
                 sensor_noise_std=sensor_noise_std, seed=seed, delay=delay, actuator_lag=actuator_lag,
                 rate_limit=rate_limit)
    arrays = {k: _as_array(k, v) for k, v in given.items() if v is not None}
    leaves = {f"plant.{n}": np.asarray(v, dtype=float) for n, v in _plant_leaves(plant).items()}
    sizes = {}
    for k, a in {**arrays, **leaves}.items():
        base = SHAPES.get(k, (3,) if k.startswith("plant.friction") else ())
        if a.ndim == len(base) + 1:
            sizes.setdefault(a.shape[0], k)
        elif a.shape != base:
            raise ValueError(f"{k} must have shape {base} or (B,) + {base}, got shape {a.shape}")
    if len(sizes) > 1:
        (b1, k1), (b2, k2) = list(sizes.items())[:2]
        raise ValueError(f"batch sizes differ: {k1} has {b1} scenarios, {k2} has {b2}")
    n = next(iter(sizes), batch or 1)
    if batch is not None and n != batch:
        raise ValueError(f"batch = {batch}, but {sizes[n]} has {n} scenarios")

    def full(a, base):
        return a if a.ndim == len(base) + 1 else np.ascontiguousarray(np.broadcast_to(a, (n,) + base))

    arrays = {k: full(a, SHAPES[k]) for k, a in arrays.items()}
    if "m_c" in arrays:  # the one plant leaf not checked yet (a CraneParams is valid by construction)
        check_positive("CraneParams.m_c", arrays["m_c"], "kg", batched=True)
        leaves["plant.m_c"] = arrays.pop("m_c")
    fr = {k.rsplit(".", 1)[1]: full(a, (3,)) for k, a in leaves.items() if k.startswith("plant.friction")}
    plant = CraneParams(**{k[6:]: full(a, ()) for k, a in leaves.items() if not k.startswith("plant.friction")},
                        friction=Friction(**fr) if fr else None)
    return _validated(plant, arrays["start"], arrays["start_velocity"], arrays["target"], arrays["kick_time"],
                      arrays["kick_dq"], arrays["u_max"], arrays["sensor_resolution"], arrays.get("sensor_noise_std"),
                      arrays["seed"], batched=True, delay=arrays.get("delay"), actuator_lag=arrays.get("actuator_lag"),
                      rate_limit=arrays.get("rate_limit"))


def _as_array(key, v):
    """``v`` as a float64 array (``seed``, ``delay``: int32; a non-integer
    delay is an error)."""
    if key == "delay":
        a = np.asarray(v, dtype=float)
        check((a == np.round(a)) & (a >= 0), lambda d: f"delay must be a whole number of control periods >= 0, "
              f"got {d.tolist()}", a)
        return a.astype(np.int32)
    return np.asarray(v, dtype=np.int32 if key == "seed" else float)


def _plant_leaves(plant: CraneParams) -> dict:
    out = {n: getattr(plant, n) for n in ("m_c", "m_t", "J", "g", "l_min", "l_max")}
    if plant.friction is not None:
        out.update({f"friction.{n}": getattr(plant.friction, n) for n in ("f1", "f2", "f3")})
    return out


def _validated(plant, start, start_velocity, target, kick_time, kick_dq, u_max, sensor_resolution, sensor_noise_std,
               seed, batched: bool, delay=None, actuator_lag=None, rate_limit=None) -> Scenario:
    """The one set of scenario checks (``scenario``: one scenario;
    ``scenarios_from_arrays``: a batch, ``batched``), then the Scenario."""
    b = batched
    q0 = np.asarray(start, dtype=float)
    dq0 = np.asarray(start_velocity, dtype=float)
    tgt = np.asarray(target, dtype=float)
    check_shape("start", q0, (5,))
    check_shape("start_velocity", dq0, (5,))
    check_shape("target", tgt, (3,))
    check_finite("start", q0, b)
    check_finite("start_velocity", dq0, b)
    check_finite("target", tgt, b)
    check_open_interval("start cable length l(0)", q0[..., 2], plant.l_min, plant.l_max, "m", b)
    check_open_interval("target cable length l_d", tgt[..., 2], plant.l_min, plant.l_max, "m", b)
    check_open_interval("start swing angles (θ1, θ2)", q0[..., 3:], -HALF_PI, HALF_PI, "rad", b)
    kick_dq = np.asarray(kick_dq, dtype=float)
    check_shape("kick_dq", kick_dq, (5,))
    check_finite("kick_dq", kick_dq, b)
    kick_time = np.asarray(kick_time, dtype=float)
    check(~np.isnan(kick_time), lambda t: f"kick_time must be a time in s or inf, got {t}", kick_time, batched=b)
    u_max = np.asarray(u_max, dtype=float)
    check_shape("u_max", u_max, (3,))
    check(u_max > 0, lambda u: f"u_max must be > 0 (allowed range (0, inf]), got {u.tolist()}", u_max, batched=b)
    res = np.asarray(sensor_resolution, dtype=float)
    check_shape("sensor_resolution", res, (5,))
    check_nonnegative("sensor_resolution", res, batched=b)
    if sensor_noise_std is not None:
        sensor_noise_std = np.asarray(sensor_noise_std, dtype=float)
        check_shape("sensor_noise_std", sensor_noise_std, (5,))
        check_nonnegative("sensor_noise_std", sensor_noise_std, batched=b)
    if delay is not None:
        delay = _as_array("delay", delay)
        check_shape("delay", delay, ())
    if actuator_lag is not None or rate_limit is not None:
        # the one not given takes the other's shape: (3,), or (B, 3) in a batch
        shape = np.shape(actuator_lag if actuator_lag is not None else rate_limit)
        actuator_lag = np.zeros(shape) if actuator_lag is None else np.asarray(actuator_lag, dtype=float)
        rate_limit = np.full(shape, np.inf) if rate_limit is None else np.asarray(rate_limit, dtype=float)
        check_shape("actuator_lag", actuator_lag, (3,))
        check_nonnegative("actuator_lag", actuator_lag, "s", batched=b)
        check_shape("rate_limit", rate_limit, (3,))
        check(rate_limit > 0, lambda r: f"rate_limit must be > 0 (allowed range (0, inf]), got {r.tolist()}",
              rate_limit, batched=b)
        check((actuator_lag > 0) | np.isinf(rate_limit),
              lambda t, r: f"rate_limit {r.tolist()} needs actuator_lag > 0 s on the same axis, got {t.tolist()}",
              actuator_lag, rate_limit, batched=b)
    # NumPy float64 leaves: exact under --x64, cast to the run's dtype by simulate
    return Scenario(
        plant=plant,
        q0=q0,
        dq0=dq0,
        target=tgt,
        kick_time=kick_time,
        kick_dq=kick_dq,
        u_max=u_max,
        sensor_resolution=res,
        sensor_noise_std=sensor_noise_std,
        seed=np.asarray(seed, dtype=np.int32),
        delay=delay,
        actuator_lag=actuator_lag,
        rate_limit=rate_limit,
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
