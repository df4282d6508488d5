"""Gain-constraint layer: unconstrained parameters z ↔ valid ``cranejax.Gains``.

The optimisers (Adam, CMA-ES) work on a flat unconstrained vector ``z`` (one
entry per *free* gain entry); ``GainSpace.to_gains(z)`` maps it to a
``cranejax.Gains`` whose every entry is strictly positive, and
``GainSpace.from_gains(gains)`` maps back.  A gain *entry* is one number: the
per-axis gains have three (``kp[0]`` = k_p1 on θs, ``kp[1]`` on x, ``kp[2]`` on
l), the scalars one (``km1``, ``km2``, ``kl``): 18 entries in all.

Transforms, per free entry with lower bound ``lo`` (≥ ``floor`` > 0) and optional
upper bound ``hi``:

=============  ==========================================  ==============================
transform      no upper bound                              with upper bound ``hi``
=============  ==========================================  ==============================
``"exp"``      g = lo + exp(z)                              log g = log lo + (log hi − log lo)·σ(z)
``"softplus"`` g = lo + s·softplus(z),  s = |g_base − lo|   g = lo + (hi − lo)·σ(z)
=============  ==========================================  ==============================

σ is the logistic function.  ``"exp"`` (the default) makes a step of δ in z a
relative change of about δ in the gain, whatever its magnitude: gains that
span four decades (k_l = 0.01 … k_p3 = 220) then share one learning rate.

Guarantees (tested):

- every gain ``to_gains`` returns lies in [lo, hi] and is > 0 (z is clipped to
  ±``Z_MAX`` first, so even a wild z gives a valid, finite gain);
- round trip ``to_gains(from_gains(g)) == g`` to floating-point rounding for
  every g strictly inside (lo, hi) (float64: relative error ≲ 1e-13);
  a gain exactly at a bound maps to z = ±``Z_MAX`` (within ~1e-13 of the bound);
- d gain / d z is finite everywhere, including at and beyond the bounds
  (it tends to 0 there, it never becomes inf or NaN);
- frozen entries are copied from the base gains and get no parameter.
"""

from __future__ import annotations

import math
import re

import jax
import jax.numpy as jnp
import numpy as np

import cranejax

#: The gain fields in ``cranejax.Gains`` order: per-axis (3 entries each) then scalars.
AXIS_FIELDS = ("kp", "kv1", "kv2", "phi", "mv")
SCALAR_FIELDS = ("km1", "km2", "kl")
FIELDS = AXIS_FIELDS + SCALAR_FIELDS
AXIS_NAMES = ("theta_s", "x", "l")
TRANSFORMS = ("exp", "softplus")
#: |z| is clipped to this in ``to_gains`` (exp(±40) spans ~35 decades; σ(40) = 1 − 4e-18).
Z_MAX = 40.0
#: Default absolute floor of every gain.
DEFAULT_FLOOR = 1e-6


def entry_names() -> list[str]:
    """All 18 gain entry names: ``kp[0]``…``mv[2]``, ``km1``, ``km2``, ``kl``."""
    out = [f"{f}[{i}]" for f in AXIS_FIELDS for i in range(3)]
    return out + list(SCALAR_FIELDS)


_ENTRY_RE = re.compile(r"^([a-z0-9]+)(?:\[(\d)\]|\.([a-z_]+))?$")


def expand(name: str) -> list[str]:
    """Entry names selected by ``name``: ``"kp"`` (all three axes),
    ``"kp[2]"`` or ``"kp.l"`` (one axis; axes ``theta_s``, ``x``, ``l``),
    ``"km1"``.  Raises ValueError for anything else."""
    m = _ENTRY_RE.match(str(name).strip())
    if not m or m.group(1) not in FIELDS:
        raise ValueError(f"unknown gain {name!r}; use a field {list(FIELDS)}, optionally with an axis "
                         f"like 'kp[2]' or 'kp.l' (axes {list(AXIS_NAMES)})")
    field, idx, axis = m.groups()
    if field in SCALAR_FIELDS:
        if idx is not None or axis is not None:
            raise ValueError(f"gain {name!r}: {field} is a scalar gain and takes no axis")
        return [field]
    if idx is None and axis is None:
        return [f"{field}[{i}]" for i in range(3)]
    if axis is not None:
        if axis not in AXIS_NAMES:
            raise ValueError(f"gain {name!r}: unknown axis {axis!r}; use one of {list(AXIS_NAMES)}")
        idx = AXIS_NAMES.index(axis)
    idx = int(idx)
    if idx > 2:
        raise ValueError(f"gain {name!r}: axis index must be 0, 1 or 2 (θs, x, l)")
    return [f"{field}[{idx}]"]


def _split(entry: str):
    if "[" in entry:
        return entry[: entry.index("[")], int(entry[entry.index("[") + 1])
    return entry, None


def _flat(gains) -> np.ndarray:
    """The 18 entries of a ``Gains`` as float64, in ``entry_names()`` order."""
    d = gains.to_dict()
    return np.concatenate([np.asarray(d[f], dtype=float).ravel() for f in FIELDS])


def _per_entry(spec, default, what) -> dict:
    """Resolve a {name: value} mapping (names as in ``expand``) to {entry: value}."""
    out = {e: default for e in entry_names()}
    for name, value in (spec or {}).items():
        entries = expand(name)
        vals = np.broadcast_to(np.asarray(value, dtype=float), (len(entries),)) if np.ndim(value) == 0 else np.asarray(value, dtype=float)
        if vals.shape != (len(entries),):
            raise ValueError(f"{what} for {name!r} must be a number or a list of {len(entries)} numbers, got {value!r}")
        for e, v in zip(entries, vals):
            out[e] = float(v)
    return out


def free_entries(free=None, frozen=None) -> list[str]:
    """Entry names (``entry_names`` order) in ``free`` (default: all) and not in ``frozen``."""
    free_set = set(entry_names()) if free is None else {e for n in free for e in expand(n)}
    for n in frozen or ():
        free_set -= set(expand(n))
    return [e for e in entry_names() if e in free_set]


class GainSpace:
    """Map between an unconstrained vector z (shape (n_free,)) and ``Gains``.

    Args:
      base: gains supplying the frozen entries and the reference point
        (``from_gains(base)`` is the usual start).  Default: the paper's gains.
      free: gain names to optimise (see ``expand``); default all 18 entries.
      frozen: gain names to hold at ``base`` (removed from ``free``).
      transform: ``"exp"`` (default) or ``"softplus"`` (see module docstring).
      floor: absolute lower bound for every entry (default 1e-6), > 0.
      lower: {name: value} lower bounds (each ≥ floor; default the floor).
      upper: {name: value} upper bounds (> lower; default none).

    Raises ValueError naming the entry when a bound is invalid or the base
    gain of a free entry lies outside its bounds.
    """

    def __init__(self, base=None, free=None, frozen=None, transform="exp", floor=DEFAULT_FLOOR, lower=None, upper=None):
        base = cranejax.PAPER_GAINS if base is None else base
        if not isinstance(base, cranejax.Gains):
            raise TypeError(f"base must be a cranejax.Gains, got {type(base).__name__}")
        if transform not in TRANSFORMS:
            raise ValueError(f"transform must be one of {list(TRANSFORMS)}, got {transform!r}")
        floor = float(floor)
        if not (math.isfinite(floor) and floor > 0):
            raise ValueError(f"floor must be a finite number > 0, got {floor!r}")
        names = entry_names()
        self.base = base
        self.transform = transform
        self.floor = floor
        self.names = free_entries(free, frozen)
        if not self.names:
            raise ValueError(f"no gain entry is left to tune (free = {free or 'all'}, frozen = {frozen})")
        lo = _per_entry(lower, floor, "lower bound")
        hi = _per_entry(upper, math.inf, "upper bound")
        base_flat = _flat(base)
        self._base_flat = base_flat
        los, his, scales = [], [], []
        for e in self.names:
            i = names.index(e)
            l, h, b = lo[e], hi[e], base_flat[i]
            if not (math.isfinite(l) and l >= floor):
                raise ValueError(f"lower bound of {e} must be finite and >= floor {floor}, got {l}")
            if not (h > l):
                raise ValueError(f"upper bound of {e} must exceed its lower bound {l}, got {h}")
            if not (l <= b <= h):
                raise ValueError(f"base gain {e} = {b} lies outside its bounds [{l}, {h}]")
            los.append(l)
            his.append(h)
            scales.append(max(abs(b - l), floor))
        self.lower = np.asarray(los, dtype=float)
        self.upper = np.asarray(his, dtype=float)
        self._scale = np.asarray(scales, dtype=float)
        self._bounded = np.isfinite(self.upper)
        self._index = np.asarray([names.index(e) for e in self.names], dtype=int)

    # ------------------------------------------------------------------ info
    @property
    def size(self) -> int:
        """Number of free entries (length of z)."""
        return len(self.names)

    def describe(self) -> list[dict]:
        """One dict per free entry: name, lower, upper (None = unbounded), base."""
        return [
            {"name": e, "lower": float(l), "upper": None if not math.isfinite(h) else float(h), "base": float(self._base_flat[i])}
            for e, l, h, i in zip(self.names, self.lower, self.upper, self._index)
        ]

    # ------------------------------------------------------------- forward
    def _entries(self, z):
        z = jnp.clip(z, -Z_MAX, Z_MAX)
        dtype = z.dtype
        lo = jnp.asarray(self.lower, dtype)
        bounded = jnp.asarray(self._bounded)
        hi = jnp.asarray(np.where(self._bounded, self.upper, 2.0 * self.lower + 1.0), dtype)  # dummy where unbounded
        sig = jax.nn.sigmoid(z)
        if self.transform == "exp":
            free_g = lo + jnp.exp(z)
            bound_g = jnp.exp(jnp.log(lo) + (jnp.log(hi) - jnp.log(lo)) * sig)
        else:
            free_g = lo + jnp.asarray(self._scale, dtype) * jax.nn.softplus(z)
            bound_g = lo + (hi - lo) * sig
        g = jnp.where(bounded, bound_g, free_g)
        return jnp.clip(g, lo, jnp.where(bounded, hi, jnp.inf))

    def to_gains(self, z) -> "cranejax.Gains":
        """Gains for the unconstrained vector ``z`` (shape (n_free,)); traceable
        (jit/grad/vmap), the result's leaves have z's dtype."""
        z = jnp.asarray(z)
        if z.shape != (self.size,):
            raise ValueError(f"z must have shape ({self.size},), got {z.shape}")
        flat = jnp.asarray(self._base_flat, z.dtype).at[self._index].set(self._entries(z))
        fields, k = {}, 0
        for f in FIELDS:
            if f in AXIS_FIELDS:
                fields[f] = flat[k : k + 3]
                k += 3
            else:
                fields[f] = flat[k]
                k += 1
        if isinstance(z, jax.core.Tracer):
            return self.base.replace(**fields)
        return cranejax.Gains(**fields)

    # ------------------------------------------------------------- inverse
    def from_gains(self, gains) -> np.ndarray:
        """z (float64 NumPy, shape (n_free,)) for ``gains``; entries at a bound
        map to ±Z_MAX.  Raises ValueError naming an entry outside its bounds."""
        g = _flat(gains)[self._index]
        z = np.empty_like(g)
        for k, e in enumerate(self.names):
            lo, hi, v = self.lower[k], self.upper[k], g[k]
            if not (lo <= v <= hi):
                raise ValueError(f"gain {e} = {v} lies outside its bounds [{lo}, {hi}]")
            if self._bounded[k]:
                if self.transform == "exp":
                    p = (math.log(v) - math.log(lo)) / (math.log(hi) - math.log(lo))
                else:
                    p = (v - lo) / (hi - lo)
                z[k] = _logit(p)
            elif self.transform == "exp":
                z[k] = math.log(v - lo) if v > lo else -Z_MAX
            else:
                y = (v - lo) / self._scale[k]
                z[k] = _softplus_inv(y) if y > 0 else -Z_MAX
        return np.clip(z, -Z_MAX, Z_MAX)

    def to_dict(self, z) -> dict:
        """``to_gains(z).to_dict()`` (JSON-ready)."""
        return self.to_gains(jnp.asarray(np.asarray(z, dtype=float))).to_dict()


def _logit(p: float) -> float:
    if p <= 0.0:
        return -Z_MAX
    if p >= 1.0:
        return Z_MAX
    return math.log(p) - math.log1p(-p)


def _softplus_inv(y: float) -> float:
    # log(expm1(y)), stable for large y: y + log(1 − e^{−y})
    return y + math.log(-math.expm1(-y))
