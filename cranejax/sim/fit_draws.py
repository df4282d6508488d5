"""Plants drawn from a fit's result: the crane parameters that ``cranejax
fit`` estimated, drawn jointly from the fit's mean and Gauss–Newton
covariance.

    [scenarios]                      # tuning; a robustness study's [factors] takes the same key
    plant_from_fit = "out/fit/fit.json"
    plant_from_fit = { file = "out/fit/fit.json", se_scale = 2.0 }   # standard errors widened ×2

What a fit's ``fit.json`` gives (``cranejax.fit``): each freed parameter's
value and bounds (``parameters``) and the covariance σ²(JᵀJ)⁻¹ of all of
them in their own units (``covariance``).  Drawn here, per scenario:

- ``m_t`` (kg) and ``J`` (kg·m²): the factor columns of those names;
- a friction coefficient ``AXIS_fK`` (e.g. ``trolley_f1``, N): the factor
  ``AXIS_fK_scale`` = drawn value / the nominal crane's coefficient (the
  ``[plant]`` file's friction, or the paper's without one), so that the
  scenario's coefficient is the drawn value where ``friction_scale`` is 1.

The cargo masses a fit estimates per log (``m_c[k]``) are not properties of
the crane: they are left out, and the cargo stays the ``m_c`` factor.  A draw
is x = μ + s·L·z with z ~ N(0, I), L·Lᵀ = Σ restricted to the drawn
parameters (from its eigen-decomposition, so a singular Σ is fine), s =
``se_scale``, then clipped to the fit's bounds [lo, hi] (which keep masses
and friction positive).  Its generator is seeded from (seed, CRC-32 of
"plant_from_fit"), like a factor's (``cranejax.sim.distributions``), so the
other factors' draws do not change when it is added.

Why the covariance and not independent ±SE ranges: a fit's friction levels
and masses are correlated (the worked example's trolley f1 and m_t), and
independent draws would include cranes the logs rule out.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np

from ..common.config import ConfigError, check_keys, number, read_json
from .distributions import _rng
from .factors import FRICTION_COEFFICIENTS

#: The fit's parameter names that are drawn (``cranejax.fit``'s: m_t, J, ``AXIS_fK``), and the factor each fills.
DRAWN = {"m_t": "m_t", "J": "J", **{name.removesuffix("_scale"): name for name in FRICTION_COEFFICIENTS}}
#: σ multiple taken as the range a draw spans (tuning's ``tuned_for`` records).
RANGE_SIGMAS = 4.0


@dataclass(frozen=True)
class FitDraws:
    """The drawn part of a fit: ``names`` (fit names, ``DRAWN`` keys), their
    ``mean``, ``lo`` and ``hi`` (n,), covariance ``cov`` (n, n) in their
    units, the standard-error multiple ``se_scale``, the ``file`` it was read
    from and the nominal coefficients ``nominal`` (n,) that a friction draw
    is divided by (1 for m_t and J)."""

    file: str
    names: tuple
    mean: np.ndarray
    cov: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    nominal: np.ndarray
    se_scale: float = 1.0

    @property
    def factors(self) -> tuple:
        """The factor columns a draw fills."""
        return tuple(DRAWN[n] for n in self.names)

    @property
    def has_friction(self) -> bool:
        return any(f in FRICTION_COEFFICIENTS for f in self.factors)

    def draw(self, n: int, seed) -> dict:
        """Factor name → (n,) column of ``n`` plants drawn from ``seed`` (an
        int or a sequence of ints)."""
        rng = _rng(seed, "plant_from_fit")
        w, v = np.linalg.eigh(self.cov)
        L = v * np.sqrt(np.clip(w, 0.0, None))
        x = self.mean + self.se_scale * rng.standard_normal((n, len(self.names))) @ L.T
        x = np.clip(x, self.lo, self.hi) / self.nominal
        return {f: x[:, i] for i, f in enumerate(self.factors)}

    def ranges(self) -> dict:
        """Factor name → [low, high] that the draws span (mean ± ``RANGE_SIGMAS`` SE, within the bounds)."""
        se = self.se_scale * np.sqrt(np.clip(np.diag(self.cov), 0.0, None))
        lo = np.maximum(self.mean - RANGE_SIGMAS * se, self.lo) / self.nominal
        hi = np.minimum(self.mean + RANGE_SIGMAS * se, self.hi) / self.nominal
        return {f: [float(a), float(b)] for f, a, b in zip(self.factors, lo, hi)}

    def to_dict(self) -> dict:
        """The resolved draws, JSON-ready (a stored config needs no fit file)."""
        return {"file": self.file, "se_scale": self.se_scale, "names": list(self.names),
                "mean": self.mean.tolist(), "lo": self.lo.tolist(), "hi": self.hi.tolist(),
                "covariance": self.cov.tolist()}


def resolve(key: str, spec, base_dir: str = ".") -> dict:
    """``plant_from_fit``'s TOML value (a path, or {file, se_scale}; a path is
    relative to ``base_dir``) → the resolved dict of ``FitDraws.to_dict``
    (without the nominal, which the plant gives).  A dict that is already
    resolved (a stored config) is returned as it is.  Raises ConfigError
    naming ``key``."""
    if isinstance(spec, dict) and "covariance" in spec:
        return spec
    if isinstance(spec, str):
        spec = {"file": spec}
    if not isinstance(spec, dict):
        raise ConfigError(f"{key}: must be the path of a cranejax fit's fit.json, or {{ file = \"...\", se_scale = 1.0 }}, "
                          f"got {spec!r}")
    check_keys(f"{key}.", spec, ("file", "se_scale"))
    if not isinstance(spec.get("file"), str):
        raise ConfigError(f"{key}.file: the path of a cranejax fit's fit.json is required")
    se_scale = number(0.0, lo_open=True)(f"{key}.se_scale", spec.get("se_scale", 1.0))
    path = spec["file"] if os.path.isabs(spec["file"]) else os.path.normpath(os.path.join(base_dir, spec["file"]))
    if not os.path.isfile(path):
        raise ConfigError(f"{key}: no such file {path!r} (the fit.json that cranejax fit --out DIR writes)")
    try:
        body = read_json(path, key)
    except (ConfigError, OSError) as exc:
        raise ConfigError(f"{key}: {exc}") from None
    try:
        table = {r["name"]: r for r in body["parameters"]}
        names, matrix = body["covariance"]["names"], np.asarray(body["covariance"]["matrix"], float)
    except (ValueError, KeyError, TypeError) as exc:
        raise ConfigError(f"{key}: {path!r} is not a cranejax fit.json with parameters and covariance ({exc})") from None
    keep = [i for i, n in enumerate(names) if n in DRAWN]
    if not keep:
        raise ConfigError(f"{key}: {path!r} fitted none of {sorted(DRAWN)} (only cargo masses): nothing to draw")
    if matrix.shape != (len(names), len(names)) or not np.all(np.isfinite(matrix)):
        raise ConfigError(f"{key}: {path!r} has a covariance that is not a finite {len(names)}×{len(names)} matrix")
    sel = [names[i] for i in keep]
    cov = matrix[np.ix_(keep, keep)]
    cov = (cov + cov.T) / 2
    return {"file": path, "se_scale": se_scale, "names": sel,
            "mean": [float(table[n]["value"]) for n in sel], "lo": [float(table[n]["lo"]) for n in sel],
            "hi": [float(table[n]["hi"]) for n in sel], "covariance": cov.tolist()}


def fit_draws(key: str, resolved: dict, friction) -> FitDraws:
    """The ``FitDraws`` of a resolved spec (``resolve``) for a nominal crane
    whose friction is ``friction`` (a ``cranejax.Friction``; None: the
    paper's).  A friction coefficient that is 0 on the nominal crane cannot
    be scaled: ConfigError naming ``key``."""
    from ..plant.params import PAPER_FRICTION

    f = PAPER_FRICTION if friction is None else friction
    names = tuple(resolved["names"])
    unknown = [n for n in names if n not in DRAWN]
    if unknown:
        raise ConfigError(f"{key}.names: {unknown} are not crane parameters a fit estimates ({sorted(DRAWN)})")
    nominal = []
    for n in names:
        if DRAWN[n] not in FRICTION_COEFFICIENTS:  # m_t, J: drawn as they are
            nominal.append(1.0)
            continue
        axis, k = FRICTION_COEFFICIENTS[DRAWN[n]]
        v = float(np.asarray(getattr(f, k))[axis])
        if not v > 0:
            raise ConfigError(f"{key}: the fit draws {n}, but the nominal crane's {n.replace('_', ' ')} is {v:g}: give a "
                              f"[plant] whose [friction] has it (the fit's plant.toml)")
        nominal.append(v)
    mean, lo, hi = (np.asarray(resolved[k], float) for k in ("mean", "lo", "hi"))
    cov = np.asarray(resolved["covariance"], float)
    if cov.shape != (len(names),) * 2 or not all(a.shape == (len(names),) for a in (mean, lo, hi)):
        raise ConfigError(f"{key}: names, mean, lo, hi and covariance do not agree in size")
    for n, m in zip(names, mean):
        if not math.isfinite(m):
            raise ConfigError(f"{key}: the fit's {n} is {m}")
    return FitDraws(file=str(resolved["file"]), names=names, mean=mean, cov=cov, lo=lo, hi=hi,
                    nominal=np.asarray(nominal), se_scale=float(resolved.get("se_scale", 1.0)))


def from_config(key: str, spec, friction, named=(), base_dir: str = ".") -> FitDraws:
    """``plant_from_fit`` at dotted ``key`` (e.g. ``scenarios.plant_from_fit``) as tuning and studies
    read it: ``resolve``, then ``fit_draws`` for the nominal crane's ``friction``; a factor in ``named``
    (the factors the config names) that the fit also draws is a ConfigError naming that factor."""
    fit = fit_draws(key, resolve(key, spec, base_dir), friction)
    both = [f for f in fit.factors if f in named]
    if both:
        parent = key.rpartition(".")[0]
        raise ConfigError(f"{parent}.{both[0]}: also drawn by {key} ({fit.file}); name one of the two")
    return fit
