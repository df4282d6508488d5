"""The one scenario vocabulary of cranejax: factors, distributions, sampling.

Robustness studies (``[factors]``) and tuning's training and held-out
distributions (``[scenarios]`` of ``cranejax tune``, ``tuning.ScenarioDistribution``)
use these names, this parser and this sampler, so the same spec and seed draw
the same scenarios in both.

Every scenario of a study is one row of a table of *factors* (one column per
factor, see ``FACTORS``).  Units are part of the names: angles in degrees
(``*_deg``), angular rates in deg/s (``*_deg_s``), lengths in m, masses in kg,
times in s, forces in N, torques in N·m.  ``cranejax.robustness.ScenarioSet``
turns rows into ``cranejax.Scenario`` batches (radians inside).

A factor's distribution is declared in TOML (see ``parse_distribution``):

    m_c = 1.2                                  # fixed
    m_c = { grid = [0.5, 1.0, 1.5] }           # swept: part of the full grid
    m_c = { linspace = [0.5, 2.0, 7] }         # swept: 7 evenly spaced values
    m_c = { uniform = [0.5, 2.0] }             # random
    m_c = { loguniform = [0.5, 2.0] }          # random, uniform in log
    m_c = { normal = [1.0, 0.2], clip = [0.3, 3.0] }   # random (clip optional)
    friction = { choice = [false, true], weights = [0.7, 0.3] }   # random

Grid factors form a full Cartesian product (declaration order, the last
varying fastest); each grid cell gets ``samples_per_cell`` rows in which the
random factors are drawn.  Every random factor has its own generator seeded
from (study seed, CRC-32 of the factor name), so adding or removing one
factor leaves the draws of the others unchanged.  A grid larger than
``MAX_SCENARIOS`` rows is refused before anything is allocated.
"""

from __future__ import annotations

import dataclasses
import math
import zlib
from dataclasses import dataclass

import numpy as np

from ..common.config import ConfigError, boolean, check_keys, number, pair, vector
from ..common.units import RAD_PER_DEG

#: The most scenarios one factor table may hold (grid cells × samples per cell):
#: 10⁶ rows are ~170 MB of factor columns and far more simulation than a study can run.
MAX_SCENARIOS = 1_000_000


@dataclass(frozen=True)
class Factor:
    name: str
    unit: str
    default: object
    doc: str
    kind: str = "float"  # "float" or "bool"
    discrete: bool = False  # only fixed / grid / linspace / choice allowed
    low: float = -math.inf  # allowed range: low < v (or <= with low_closed) ...
    high: float = math.inf  # ... and v < high (or <= with high_closed)
    low_closed: bool = False
    high_closed: bool = False
    allow_inf: bool = False  # +inf allowed (no kick, no saturation)
    where: str = "in"  # how errors name the range: "must lie <where> (low, high) unit"
    integer: bool = False  # whole numbers only (a delay in control periods)

    def range_text(self) -> str:
        lo = "[" if self.low_closed else "("
        hi = "]" if self.high_closed or self.allow_inf else ")"
        whole = " (a whole number)" if self.integer else ""
        return f"{lo}{self.low:g}, {self.high:g}{hi} {self.unit}".rstrip() + whole

    def contains(self, v) -> np.ndarray:
        v = np.asarray(v, dtype=float)
        above = v >= self.low if self.low_closed else v > self.low
        below = v <= self.high if self.high_closed else v < self.high
        ok = above & below & ~np.isnan(v)
        if self.integer:
            ok &= v == np.round(v)
        if self.allow_inf:
            ok |= v == math.inf
        return ok


#: The longest measurement delay a scenario may have, control periods (the delay buffer's length is the batch's largest).
MAX_DELAY_PERIODS = 100

#: Paper, Table II: encoder resolutions (θs 0.036°, x 0.013 mm, l 0.006 mm, θ1 = θ2 0.045°).
TABLE_II_RESOLUTION = {"theta_s_deg": 0.036, "x_mm": 0.013, "l_mm": 0.006, "swing_deg": 0.045}

_F = [
    Factor("m_c", "kg", 1.0, "true cargo mass (the LQR still compensates its nominal mass)", low=0.0),
    Factor("m_t", "kg", 8.0, "true trolley mass (controllers keep the nominal 8 kg: parameter mismatch)", low=0.0),
    Factor("J", "kg·m²", 6.8, "true jib inertia (controllers keep the nominal 6.8 kg·m²: parameter mismatch)", low=0.0),
    Factor("start_theta_s_deg", "deg", 0.0, "initial slew angle θs(0)"),
    Factor("start_x", "m", 0.0, "initial trolley position x(0)"),
    Factor(
        "start_l",
        "m",
        0.3,
        "initial cable length l(0), in (l_min, l_max) = (0.01, 1)",
        low=0.01,
        high=1.0,
        where="inside the cable bounds",
    ),
    Factor("start_theta1_deg", "deg", 0.0, "initial radial swing θ1(0), in (-90, 90)", low=-90.0, high=90.0),
    Factor("start_theta2_deg", "deg", 0.0, "initial tangential swing θ2(0), in (-90, 90)", low=-90.0, high=90.0),
    Factor("target_theta_s_deg", "deg", 45.0, "target slew angle θsd"),
    Factor("target_x", "m", 0.5, "target trolley position x_d"),
    Factor(
        "target_l", "m", 0.5, "target cable length l_d, in (l_min, l_max)", low=0.01, high=1.0, where="inside the cable bounds"
    ),
    Factor("kick_time", "s", math.inf, "time of a knock on the cargo (inf: none)", allow_inf=True),
    Factor(
        "kick_speed_deg_s", "deg/s", 0.0, "size of the knock: jump of the swing-rate vector (θ̇1, θ̇2)", low=0.0, low_closed=True
    ),
    Factor(
        "kick_direction_deg",
        "deg",
        45.0,
        "direction of the knock in the (θ̇1, θ̇2) plane: 0 = radial (θ1 only), 90 = tangential (θ2 only)",
    ),
    Factor(
        "quantization",
        "× Table II",
        0.0,
        "encoder quantisation step as a multiple of the paper's Table II resolutions (0: exact sensors)",
        low=0.0,
        low_closed=True,
    ),
    Factor(
        "noise",
        "× Table II",
        0.0,
        "standard deviation of additive Gaussian sensor noise, as a multiple of the Table II resolutions",
        low=0.0,
        low_closed=True,
    ),
    Factor("u_max_tau_s", "N·m", math.inf, "slew torque saturation |τs| ≤ u_max_tau_s (inf: none)", low=0.0, allow_inf=True),
    Factor("u_max_F_x", "N", math.inf, "trolley force saturation |Fx| ≤ u_max_F_x (inf: none)", low=0.0, allow_inf=True),
    Factor(
        "u_max_F_l",
        "N",
        math.inf,
        "hoist force saturation |Fl| ≤ u_max_F_l (inf: none; holding needs m_c·g)",
        low=0.0,
        allow_inf=True,
    ),
    Factor(
        "control_period",
        "s",
        0.005,
        "zero-order-hold control period Ts, a whole multiple of dt; 0 = continuous control",
        discrete=True,
        low=0.0,
        low_closed=True,
    ),
    Factor("friction", "bool", False, "the paper's identified friction in the plant", kind="bool", discrete=True),
    Factor(
        "friction_scale",
        "× paper",
        1.0,
        "scale of the plant's friction levels f1 and f3 (all three axes) where friction is on; f2 kept",
        low=0.0,
        low_closed=True,
    ),
    Factor(
        "delay_periods",
        "periods",
        0.0,
        "measurement delay in whole control periods: the controller at instant k reads the sample of instant k − d "
        "(sampled control only)",
        discrete=True,
        low=0.0,
        low_closed=True,
        high=MAX_DELAY_PERIODS,
        high_closed=True,
        integer=True,
    ),
    Factor(
        "actuator_lag_s",
        "s",
        0.0,
        "first-order lag τ of all three actuators, u̇_a = (u_cmd − u_a)/τ (0: ideal; else ≥ simulation.dt; sampled "
        "control only)",
        low=0.0,
        low_closed=True,
    ),
]

#: Factors added after scenario sets were first saved, with the value an older set stands for.
ADDED_LATER = {"friction_scale": 1.0, "delay_periods": 0.0, "actuator_lag_s": 0.0}

#: All factors by name, in the order of the per-scenario CSV columns.
FACTORS = {f.name: f for f in _F}

DISTRIBUTIONS = ("value", "grid", "linspace", "uniform", "loguniform", "normal", "choice")
_EXTRA_KEYS = {"normal": ("clip",), "choice": ("weights",)}


@dataclass(frozen=True)
class Distribution:
    """A parsed distribution: ``kind`` in DISTRIBUTIONS, ``args`` its numbers."""

    kind: str
    args: tuple
    clip: tuple | None = None
    weights: tuple | None = None

    @property
    def swept(self) -> bool:
        return self.kind in ("grid", "linspace")

    def grid_values(self) -> np.ndarray:
        if self.kind == "grid":
            return np.asarray(self.args)
        start, stop, num = self.args
        return np.linspace(start, stop, int(num))

    def to_dict(self) -> dict:
        d = {self.kind: list(self.args) if self.kind != "value" else self.args[0]}
        if self.clip is not None:
            d["clip"] = list(self.clip)
        if self.weights is not None:
            d["weights"] = list(self.weights)
        return d

    @property
    def middle(self) -> float:
        """The middle of the values drawn: the value itself; an unclipped
        normal's mean, a clipped one's middle of the clip; else the middle of
        the range (the grid's values, the bounds, the choices)."""
        if self.kind == "value" or (self.kind == "normal" and self.clip is None):
            return float(self.args[0])
        vals = self.grid_values() if self.swept else self.clip if self.kind == "normal" else self.args
        return (float(min(vals)) + float(max(vals))) / 2

    @property
    def n_values(self) -> int:
        """How many values a swept distribution takes (without building them)."""
        return len(self.args) if self.kind == "grid" else int(self.args[2])


#: Keys of the old tuning vocabulary and what replaced them (tuning ``[scenarios]``).
OLD_NAMES = {
    "mass": "m_c (kg), e.g. m_c = { uniform = [0.5, 3.0] }",
    "mass_sampling": "m_c = { loguniform = [lo, hi] } for log-uniform masses",
    "swing_deg": "start_theta1_deg and start_theta2_deg (deg); swing_deg = s was each = { uniform = [-s, s] }",
    "start_slew_deg": "start_theta_s_deg (deg)",
    "target_slew_deg": "target_theta_s_deg (deg)",
    "kick_rate": "kick_speed_deg_s and kick_direction_deg; kick_rate = r rad/s (±r on θ̇1 and θ̇2) was "
                 "kick_speed_deg_s = r·√2·180/π and kick_direction_deg = { choice = [45, 135, 225, 315] }",
    "kick_probability": "kick_time = { choice = [t, inf], weights = [p, 1 - p] } (inf: no knock)",
    "u_max": "u_max_tau_s, u_max_F_x and u_max_F_l (N·m, N, N)",
    "sensor_resolution": "quantization (a multiple of the paper's Table II resolutions)",
    "sensor_noise_std": "noise (a multiple of the paper's Table II resolutions)",
}


def _value(factor: Factor):
    return boolean if factor.kind == "bool" else number(allow_inf=True)


def parse_distribution(key: str, spec, factor: Factor, kinds=DISTRIBUTIONS) -> Distribution:
    """Parse one factor's TOML value (see the module docstring); ``key`` is
    the dotted config key used in error messages (e.g. ``factors.m_c``);
    ``kinds``: the distributions the caller accepts."""
    if not isinstance(spec, dict):
        if isinstance(spec, list):
            raise ConfigError(f"{key}: must be a value or a table such as {{ uniform = [lo, hi] }} or "
                              f"{{ grid = [...] }}, got {spec!r}")
        return Distribution("value", (_value(factor)(key, spec),))
    kind = [k for k in spec if k in DISTRIBUTIONS]
    if len(kind) != 1:
        raise ConfigError(f"{key}: give exactly one of {list(DISTRIBUTIONS)}, got keys {sorted(spec)}")
    kind = kind[0]
    check_keys(f"{key}.", spec, (kind, *_EXTRA_KEYS.get(kind, ())), f"key with '{kind}'")
    allowed = [k for k in kinds if not (factor.discrete and k in ("uniform", "loguniform", "normal"))
               and not (factor.kind == "bool" and k in ("linspace", "uniform", "loguniform", "normal"))]
    k = f"{key}.{kind}"
    if kind not in allowed:
        raise ConfigError(f"{k}: {factor.name} takes {', '.join(allowed)} here")
    v = spec[kind]
    if kind == "value":
        return Distribution("value", (_value(factor)(k, v),))
    if kind in ("grid", "choice"):
        args = tuple(vector(None, _value(factor))(k, v))
        weights = None
        if kind == "choice" and "weights" in spec:
            weights = tuple(vector(len(args), number(0.0))(f"{key}.weights", spec["weights"]))
            if sum(weights) <= 0:
                raise ConfigError(f"{key}.weights: must have a positive sum, got {list(weights)}")
        return Distribution(kind, args, weights=weights)
    if kind == "linspace":
        start, stop, num = vector(3, number())(k, v)
        number(1, integer=True)(f"{k}[2]", int(num) if num == int(num) else num)
        return Distribution(kind, (start, stop, int(num)))
    if kind == "normal":
        mean, std = vector(2, number())(k, v)
        number(0.0)(f"{k}[1]", std)
        clip = tuple(pair()(f"{key}.clip", spec["clip"])) if "clip" in spec else None
        return Distribution(kind, (mean, std), clip=clip)
    lo, hi = pair(number(0.0, lo_open=True) if kind == "loguniform" else None)(k, v)
    return Distribution(kind, (lo, hi))


def check_support(key: str, dist: Distribution, factor: Factor) -> None:
    """Raise ConfigError (naming ``key``) when a distribution can produce a
    value outside the factor's allowed range."""
    if factor.kind == "bool":
        return
    where = f"{key}.{dist.kind}" if dist.kind != "value" else key
    bounded = math.isfinite(factor.low) or math.isfinite(factor.high)
    if dist.kind == "normal":
        if dist.clip is None:
            if bounded and dist.args[1] > 0:
                raise ConfigError(f"{where}: {factor.name} must lie {factor.where} {factor.range_text()}; a normal draw can "
                                  f"leave it: add clip = [low, high]")
            vals = [dist.args[0]]
        else:
            vals = list(dist.clip)
            where = f"{key}.clip"
    elif dist.kind == "linspace":
        vals = [dist.args[0], dist.args[1]]
    else:
        vals = list(dist.args)
    vals = np.asarray(vals, dtype=float)
    ok = factor.contains(vals)
    if not factor.allow_inf:
        ok &= np.isfinite(vals)
    if not np.all(ok):
        bad = vals[~ok][0]
        raise ConfigError(f"{where}: {factor.name} must lie {factor.where} {factor.range_text()}, got {bad:g}")


def parse_factors(key: str, specs: dict, names=tuple(FACTORS), kinds=DISTRIBUTIONS, renamed=None, table=None) -> dict:
    """{name: Distribution} of a table of factor specs at dotted ``key``
    (e.g. ``factors``): unknown names (``renamed``: old names → hint) and
    values a distribution can push out of a factor's range are errors.
    ``table``: the factors to check against (default ``FACTORS``; see
    ``factors_within``)."""
    table = FACTORS if table is None else table
    check_keys(f"{key}.", specs, names, renamed=renamed)
    out = {n: parse_distribution(f"{key}.{n}", v, table[n], kinds) for n, v in specs.items()}
    for n, d in out.items():
        check_support(f"{key}.{n}", d, table[n])
    return out


def factors_within(l_min: float, l_max: float) -> dict:
    """``FACTORS`` with the cable lengths (``start_l``, ``target_l``) bounded
    by a plant's (l_min, l_max), m, instead of the paper rig's."""
    import dataclasses

    return {**FACTORS, **{n: dataclasses.replace(FACTORS[n], low=float(l_min), high=float(l_max))
                          for n in ("start_l", "target_l")}}


def table_size(dists: dict, samples_per_cell: int, key: str = "factors") -> int:
    """Rows of the factor table (grid cells × ``samples_per_cell``), computed
    without building it; more than ``MAX_SCENARIOS`` raises ConfigError
    naming the swept factors."""
    swept = {n: d.n_values for n, d in dists.items() if d.swept}
    n = math.prod(swept.values()) * int(samples_per_cell)
    if n > MAX_SCENARIOS:
        grid = " × ".join(f"{k} ({v})" for k, v in swept.items()) or "1 cell"
        raise ConfigError(f"{key}: {grid} × samples_per_cell ({samples_per_cell}) = {n:.3g} scenarios exceeds "
                          f"the limit of {MAX_SCENARIOS:,} (cranejax.robustness.MAX_SCENARIOS)")
    return n


def _rng(seed, name: str) -> np.random.Generator:
    """The generator of one factor: seeded from (seed..., CRC-32 of its name);
    ``seed`` is an int or a sequence of ints (tuning: [run seed, iteration])."""
    return np.random.default_rng([*(int(s) for s in np.atleast_1d(seed)), zlib.crc32(name.encode())])


def _draw(dist: Distribution, rng: np.random.Generator, n: int, kind: str) -> np.ndarray:
    if dist.kind == "uniform":
        return rng.uniform(dist.args[0], dist.args[1], n)
    if dist.kind == "loguniform":
        return np.exp(rng.uniform(math.log(dist.args[0]), math.log(dist.args[1]), n))
    if dist.kind == "normal":
        x = rng.normal(dist.args[0], dist.args[1], n)
        return x if dist.clip is None else np.clip(x, *dist.clip)
    if dist.kind == "choice":
        p = None if dist.weights is None else np.asarray(dist.weights) / sum(dist.weights)
        idx = rng.choice(len(dist.args), size=n, p=p)
        return np.asarray(dist.args, dtype=bool if kind == "bool" else float)[idx]
    raise AssertionError(dist.kind)


def generate_columns(dists: dict, seed: int, samples_per_cell: int):
    """Sample the factor table.

    Args: dists, factor name → ``Distribution`` (factors not named take their
    default); seed, the study seed; samples_per_cell, rows per grid cell.
    Returns (columns, cell, noise_seed): columns maps every factor of
    ``FACTORS`` to an array of shape (N,), cell (N,) the grid-cell index of
    each row, noise_seed (N,) int32 per-scenario seeds of the sensor noise.
    Raises ConfigError when N would exceed ``MAX_SCENARIOS``.
    """
    columns = {}
    n = table_size(dists, samples_per_cell)
    swept = [(name, d.grid_values()) for name, d in dists.items() if d.swept]
    shape = [len(v) for _, v in swept]
    cell = np.repeat(np.arange(math.prod(shape)), samples_per_cell)
    # cell index → one index per swept factor (declaration order, the last varying fastest)
    for (name, values), idx in zip(swept, np.unravel_index(cell, shape) if swept else ()):
        columns[name] = values[idx]
    for name, f in FACTORS.items():
        d = dists.get(name)
        dtype = bool if f.kind == "bool" else float
        if name in columns:
            columns[name] = columns[name].astype(dtype)
        elif d is None:
            columns[name] = np.full(n, f.default, dtype=dtype)
        elif d.kind == "value":
            columns[name] = np.full(n, d.args[0], dtype=dtype)
        else:
            columns[name] = _draw(d, _rng(seed, name), n, f.kind).astype(dtype)
    noise_seed = _rng(seed, "__noise_seed__").integers(0, 2**31 - 1, n).astype(np.int32)
    return {name: columns[name] for name in FACTORS}, cell, noise_seed


def plant_defaults(plant, named=()) -> tuple:
    """(plant, factor specs, sensor base) that a plant file sets where ``[scenarios]``
    (or a study's ``[factors]``) names nothing: its nominal cargo, m_t and J, whether it has friction
    (``friction_scale`` then scales its own), its saturation, its delay
    and its sensors (``quantization = 1``: the file's resolutions, θ1's
    standing for both swing angles; ``noise = 1``: the file's noise σ when
    it has one, else ``noise`` multiplies the resolutions as without a
    plant).  Its per-axis actuator lags apply unless ``named`` (the factors
    the config names) holds ``actuator_lag_s``, one τ for all three axes:
    the plant returned then has no lags of its own.
    The starts and targets keep the vocabulary's defaults, which a crane of
    another size must name."""
    if "actuator_lag_s" in named:
        plant = dataclasses.replace(plant, actuator_lag=(0.0, 0.0, 0.0))
    p = plant.params
    res = plant.sensor_resolution
    specs = {"m_c": float(p.m_c), "m_t": float(p.m_t), "J": float(p.J), "friction": p.friction is not None,
             "u_max_tau_s": float(plant.u_max[0]), "u_max_F_x": float(plant.u_max[1]), "u_max_F_l": float(plant.u_max[2]),
             "delay_periods": int(plant.delay),
             "quantization": 1.0 if any(r > 0 for r in res) else 0.0}
    if plant.sensor_noise_std is not None:  # noise = 1: the file's σ (``ScenarioSet`` multiplies it)
        specs["noise"] = 1.0
    base = {"theta_s_deg": res[0] / RAD_PER_DEG, "x_mm": res[1] * 1e3, "l_mm": res[2] * 1e3, "swing_deg": res[3] / RAD_PER_DEG}
    return plant, specs, base
