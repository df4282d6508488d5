"""Scenario distributions for tuning and held-out evaluation.

A ``ScenarioDistribution`` describes a family of closed-loop runs of the
paper's task (start at rest, move to a target) and draws batches of
``cranejax.Scenario`` from it, reproducibly from a seed.  Every "range" field
takes either a number (fixed) or a pair ``(lo, hi)`` (uniform on [lo, hi]).
Angles are in degrees here (the user-facing edge) and converted to rad.

Default: the paper's Exp. 1 (θs 0 → 45°, x 0 → 0.5 m, l 0.3 → 0.5 m) with the
true cargo mass uniform on 0.5–3 kg and initial swings θ1(0), θ2(0) uniform on
±15°, frictionless plant, noise-free exact sensors.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import jax
import jax.numpy as jnp
import numpy as np

import cranejax
from cranejax.common.units import DEG_PER_RAD, RAD_PER_DEG


def _range(name, value):
    """(lo, hi) floats from a number or a pair; raises ValueError naming ``name``."""
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        lo = hi = float(value)
    else:
        try:
            vals = [float(v) for v in value]
        except (TypeError, ValueError):
            raise ValueError(f"{name} must be a number or a pair [lo, hi], got {value!r}") from None
        if len(vals) != 2:
            raise ValueError(f"{name} must be a number or a pair [lo, hi], got {value!r}")
        lo, hi = vals
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise ValueError(f"{name} must be finite, got {value!r}")
    if lo > hi:
        raise ValueError(f"{name}: lower end {lo} exceeds upper end {hi}")
    return lo, hi


@dataclass(frozen=True)
class ScenarioDistribution:
    """A distribution of Exp.-1-like scenarios (SI units, angles in degrees).

    mass: true cargo mass m_c, kg.          mass_sampling: "uniform" or "log".
    swing_deg: initial swings θ1(0), θ2(0), deg: a number s means each uniform
      on [−s, s]; a pair [lo, hi] means each uniform on [lo, hi].
    start_slew_deg, start_x, start_l: initial θs (deg), x (m), l (m), at rest.
    target_slew_deg, target_x, target_l: target θsd (deg), x_d (m), l_d (m).
    kick_probability: chance that a scenario gets a knock on the cargo.
    kick_time: s, when;  kick_rate: rad/s, |Δθ̇1| and |Δθ̇2| (random signs).
    friction: plant with the paper's identified friction (``PAPER_FRICTION``).
    m_t, J: trolley mass (kg) and jib inertia (kg·m²), ranges (parameter mismatch).
    u_max: actuator saturation (τs N·m, Fx N, Fl N); inf = none.
    sensor_resolution: encoder step per coordinate (θs, x, l, θ1, θ2), rad/m.
    sensor_noise_std: additive Gaussian noise per coordinate, or None.
    """

    mass: object = (0.5, 3.0)
    mass_sampling: str = "uniform"
    swing_deg: object = 15.0
    start_slew_deg: object = 0.0
    start_x: object = 0.0
    start_l: object = 0.3
    target_slew_deg: object = 45.0
    target_x: object = 0.5
    target_l: object = 0.5
    kick_probability: float = 0.0
    kick_time: object = 8.0
    kick_rate: object = 0.4
    friction: bool = False
    m_t: object = 8.0
    J: object = 6.8
    u_max: tuple = (math.inf, math.inf, math.inf)
    sensor_resolution: tuple = (0.0,) * 5
    sensor_noise_std: tuple | None = None

    def __post_init__(self):
        lo, hi = _range("mass", self.mass)
        if lo <= 0:
            raise ValueError(f"mass must be > 0 kg, got {self.mass!r}")
        if self.mass_sampling not in ("uniform", "log"):
            raise ValueError(f"mass_sampling must be 'uniform' or 'log', got {self.mass_sampling!r}")
        s_lo, s_hi = self._swing_range()
        if not (-90 < s_lo and s_hi < 90):
            raise ValueError(f"swing_deg must lie inside (-90, 90) deg, got {self.swing_deg!r}")
        for name in ("start_slew_deg", "start_x", "target_slew_deg", "target_x", "kick_time", "kick_rate"):
            _range(name, getattr(self, name))
        plant = cranejax.CraneParams()
        for name in ("start_l", "target_l"):
            lo, hi = _range(name, getattr(self, name))
            if not (float(plant.l_min) < lo and hi < float(plant.l_max)):
                raise ValueError(f"{name} must lie inside the cable bounds ({float(plant.l_min)}, {float(plant.l_max)}) m, got {getattr(self, name)!r}")
        for name in ("m_t", "J"):
            lo, _ = _range(name, getattr(self, name))
            if lo <= 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)!r}")
        if not (0.0 <= float(self.kick_probability) <= 1.0):
            raise ValueError(f"kick_probability must lie in [0, 1], got {self.kick_probability!r}")
        if len(tuple(self.u_max)) != 3 or any(not (float(u) > 0) for u in self.u_max):
            raise ValueError(f"u_max must be 3 numbers > 0 (inf allowed), got {self.u_max!r}")
        if len(tuple(self.sensor_resolution)) != 5 or any(not (math.isfinite(float(r)) and float(r) >= 0) for r in self.sensor_resolution):
            raise ValueError(f"sensor_resolution must be 5 finite numbers >= 0, got {self.sensor_resolution!r}")
        if self.sensor_noise_std is not None and (
            len(tuple(self.sensor_noise_std)) != 5 or any(not (math.isfinite(float(r)) and float(r) >= 0) for r in self.sensor_noise_std)
        ):
            raise ValueError(f"sensor_noise_std must be 5 finite numbers >= 0 or absent, got {self.sensor_noise_std!r}")

    def _swing_range(self):
        if isinstance(self.swing_deg, (int, float)) and not isinstance(self.swing_deg, bool):
            s = abs(float(self.swing_deg))
            return -s, s
        return _range("swing_deg", self.swing_deg)

    def to_dict(self) -> dict:
        return asdict(self)

    def nominal_target(self):
        """(θsd rad, x_d m, l_d m) at the middle of the target ranges."""
        th = sum(_range("target_slew_deg", self.target_slew_deg)) / 2 * RAD_PER_DEG
        return (th, sum(_range("target_x", self.target_x)) / 2, sum(_range("target_l", self.target_l)) / 2)

    def sample(self, n: int, seed: int) -> "cranejax.Scenario":
        """A batch of ``n`` scenarios drawn with ``numpy.random.default_rng(seed)``."""
        if int(n) < 1:
            raise ValueError(f"batch size must be >= 1, got {n}")
        n = int(n)
        rng = np.random.default_rng(seed)

        def draw(name, value, scale=1.0):
            lo, hi = _range(name, value)
            return rng.uniform(lo, hi, n) * scale

        m_lo, m_hi = _range("mass", self.mass)
        if self.mass_sampling == "log":
            m = np.exp(rng.uniform(math.log(m_lo), math.log(m_hi), n))
        else:
            m = rng.uniform(m_lo, m_hi, n)
        s_lo, s_hi = self._swing_range()
        th1 = rng.uniform(s_lo, s_hi, n) * RAD_PER_DEG
        th2 = rng.uniform(s_lo, s_hi, n) * RAD_PER_DEG
        q0 = np.stack([draw("start_slew_deg", self.start_slew_deg, RAD_PER_DEG), draw("start_x", self.start_x),
                       draw("start_l", self.start_l), th1, th2], axis=-1)
        target = np.stack([draw("target_slew_deg", self.target_slew_deg, RAD_PER_DEG), draw("target_x", self.target_x),
                           draw("target_l", self.target_l)], axis=-1)
        kicked = rng.uniform(0, 1, n) < float(self.kick_probability)
        k_time = np.where(kicked, draw("kick_time", self.kick_time), np.inf)
        rate = draw("kick_rate", self.kick_rate)
        signs = rng.choice([-1.0, 1.0], size=(n, 2))
        kick_dq = np.zeros((n, 5))
        kick_dq[:, 3:] = np.where(kicked[:, None], rate[:, None] * signs, 0.0)
        m_t = draw("m_t", self.m_t)
        J = draw("J", self.J)

        plant = cranejax.CraneParams(friction=cranejax.PAPER_FRICTION if self.friction else None)
        template = cranejax.scenario(
            plant=plant, u_max=tuple(float(u) for u in self.u_max),
            sensor_resolution=tuple(float(r) for r in self.sensor_resolution),
            sensor_noise_std=None if self.sensor_noise_std is None else tuple(float(r) for r in self.sensor_noise_std),
        )
        batch = jax.tree.map(lambda x: jnp.broadcast_to(jnp.asarray(x), (n,) + jnp.shape(x)), template)
        batch_plant = batch.plant.replace(m_c=jnp.asarray(m), m_t=jnp.asarray(m_t), J=jnp.asarray(J))
        return batch.replace(
            plant=batch_plant, q0=jnp.asarray(q0), dq0=jnp.zeros((n, 5)), target=jnp.asarray(target),
            kick_time=jnp.asarray(k_time), kick_dq=jnp.asarray(kick_dq),
            seed=jnp.asarray(rng.integers(0, 2**31 - 1, n), dtype=jnp.int32),
        )


def describe(batch) -> dict:
    """Ranges of a batch's masses and initial swings (for logs/reports)."""
    m = np.asarray(batch.plant.m_c)
    q0 = np.asarray(batch.q0)
    return {
        "n": int(m.shape[0]),
        "mass_kg": [float(m.min()), float(m.max())],
        "max_abs_initial_swing_deg": float(np.max(np.abs(q0[:, 3:])) * DEG_PER_RAD),
        "kicked": int(np.sum(np.isfinite(np.asarray(batch.kick_time)))),
    }
