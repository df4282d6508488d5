"""A factor's distribution: parsed from TOML, checked against the factor's
range, and drawn into the columns of a factor table (``cranejax.sim.factors``).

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

import math
import zlib
from dataclasses import dataclass

import numpy as np

from ..common.config import ConfigError, boolean, check_keys, number, pair, vector
from .factors import FACTORS, Factor

#: The most scenarios one factor table may hold (grid cells × samples per cell):
#: 10⁶ rows are ~170 MB of factor columns and far more simulation than a study can run.
MAX_SCENARIOS = 1_000_000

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


def generate_columns(dists: dict, seed: int, samples_per_cell: int, joint=None):
    """Sample the factor table.

    Args: dists, factor name → ``Distribution`` (factors not named take their
    default); seed, the study seed; samples_per_cell, rows per grid cell;
    joint, None or a ``cranejax.sim.fit_draws.FitDraws`` whose joint draw
    fills the columns of its factors (plants drawn from a fit).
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
    if joint is not None:
        columns.update(joint.draw(n, seed))
    noise_seed = _rng(seed, "__noise_seed__").integers(0, 2**31 - 1, n).astype(np.int32)
    return {name: columns[name] for name in FACTORS}, cell, noise_seed
