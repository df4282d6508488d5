"""Parameter-constraint layer: unconstrained z ↔ a valid controller of the adaptive family.

The optimisers (Adam, CMA-ES) work on a flat unconstrained vector ``z`` (one
entry per *free* parameter entry); ``ParamSpace.to_controller(z)`` maps it to
a copy of the base controller whose tunable leaves (the class attribute
``PARAMS`` = {leaf: "positive" | "signed"}, e.g. ``AdaptiveController``
{gains}, ``SwingFeedbackController`` {gains, k_swing}, ``ScheduledController``
{gains, k_swing, schedule}) are replaced, and ``from_controller`` maps back.
Every other field (estimator, filter options, g, l_min, l_max, mcp0, friction
feed-forward) is the base controller's.

Entries (one number each), in leaf order:

- ``gains`` (positive): ``kp[0]`` … ``mv[2]`` (per axis, θs, x, l), ``km1``,
  ``km2``, ``kl`` — 18 entries, named without the leaf;
- a 1-D leaf such as ``k_swing`` or ``lam`` (signed, (2,)): ``k_swing[0]``,
  ``k_swing[1]``;
- a 2-D leaf such as ``schedule`` (signed, (17, 8)): ``schedule[r][j]``.

A *name* (config keys ``free``, ``frozen``, ``lower``, ``upper``) selects entries:
``kp`` (3 axes), ``kp[2]`` or ``kp.l`` (axes ``theta_s``, ``x``, ``l``), ``km1``;
``k_swing`` (all), ``k_swing[0]`` or ``k_swing.theta_s`` (axes ``theta_s``,
``x``: entry 0 acts on the slew, 1 on the trolley); ``schedule`` (all),
``schedule[r]`` or ``schedule.<row>`` (one row; row names
``cranejax.control.scheduled.SCHEDULED``: ``kp[0]`` … ``mv[2]``, ``k_swing[0]``,
``k_swing[1]``), ``schedule[r][j]`` or ``schedule.<row>[j]`` (one weight).

Transforms, per free entry.  Positive entries, lower bound ``lo`` (≥ ``floor``
> 0), optional upper bound ``hi``:

=============  ==========================================  ==============================
transform      no upper bound                              with upper bound ``hi``
=============  ==========================================  ==============================
``"exp"``      g = lo + exp(z)                              log g = log lo + (log hi − log lo)·σ(z)
``"softplus"`` g = lo + s·softplus(z),  s = |g_base − lo|   g = lo + (hi − lo)·σ(z)
=============  ==========================================  ==============================

Signed entries (``transform`` does not apply):

- no bounds: the scaled identity g = g_base + s·z with s = max(|g_base|,
  ``scale_floor``) (default 1), so a unit step in z is a change of one
  |g_base| (a relative change) or, for a parameter that starts at or near 0
  (the schedule), of ``scale_floor`` — for the schedule one unit of log-gain,
  the scale of the gains' own "exp" transform;
- both bounds: g = lo + (hi − lo)·σ(z) onto [lo, hi] (one bound alone is refused).

σ is the logistic function.  ``"exp"`` (the default) makes a step of δ in z a
relative change of about δ in the gain, whatever its magnitude: gains that
span four decades (k_l = 0.01 … k_p3 = 220) then share one learning rate.

Guarantees (tested):

- every entry ``to_controller`` returns lies in [lo, hi]; positive ones are > 0
  (z is clipped to ±``Z_MAX`` first, so even a wild z gives a valid, finite
  controller);
- round trip ``to_controller(from_controller(c)) == c`` to floating-point
  rounding for every entry strictly inside (lo, hi) (float64: relative error
  ≲ 1e-13); an entry exactly at a bound maps to z = ±``Z_MAX`` (within ~1e-13
  of the bound);
- d entry / d z is finite everywhere, including at and beyond the bounds
  (it tends to 0 there, it never becomes inf or NaN);
- frozen entries are copied from the base controller and get no parameter;
- ``to_controller`` is traceable (jit, grad, vmap).
"""

from __future__ import annotations

import math
import re

import jax
import jax.numpy as jnp
import numpy as np

import cranejax
from cranejax.control.scheduled import SCHEDULED

#: The gain fields in ``cranejax.Gains`` order: per-axis (3 entries each) then scalars.
AXIS_FIELDS = ("kp", "kv1", "kv2", "phi", "mv")
SCALAR_FIELDS = ("km1", "km2", "kl")
FIELDS = AXIS_FIELDS + SCALAR_FIELDS
#: Axis names of per-axis entries (a (2,) swing leaf uses the first two).
AXIS_NAMES = ("theta_s", "x", "l")
#: Row names of the 2-D leaves.
ROW_NAMES = {"schedule": SCHEDULED}
TRANSFORMS = ("exp", "softplus")
KINDS = ("positive", "signed")
#: |z| is clipped to this in ``to_controller`` (exp(±40) spans ~35 decades; σ(40) = 1 − 4e-18).
Z_MAX = 40.0
#: Default absolute floor of every positive entry.
DEFAULT_FLOOR = 1e-6
#: Default least scale s of a signed entry's identity transform.
DEFAULT_SCALE_FLOOR = 1.0


def _default_base():
    return cranejax.build_controller("proposed")


def leaves(controller) -> list[tuple[str, str, tuple]]:
    """(leaf name, kind, shape) of each tunable leaf of ``controller``, in
    ``PARAMS`` order; the shape of ``gains`` is () (it is a ``Gains``)."""
    params = getattr(type(controller), "PARAMS", None)
    if not isinstance(params, dict):
        raise TypeError(f"{type(controller).__name__} has no PARAMS (tunable leaves); the tuner takes a law of the "
                        "adaptive family (cranejax.build_controller('proposed' | 'swing_feedback' | ...))")
    out = []
    for name, kind in params.items():
        if kind not in KINDS:
            raise ValueError(f"{type(controller).__name__}.PARAMS[{name!r}] must be one of {KINDS}, got {kind!r}")
        value = getattr(controller, name)
        out.append((name, kind, () if isinstance(value, cranejax.Gains) else tuple(np.shape(value))))
    return out


def _leaf_entries(name, shape) -> list[str]:
    if shape == ():
        return [f"{f}[{i}]" for f in AXIS_FIELDS for i in range(3)] + list(SCALAR_FIELDS)
    return [name + "".join(f"[{i}]" for i in idx) for idx in np.ndindex(*shape)]


def entry_names(controller=None) -> list[str]:
    """All entry names of ``controller``'s tunable leaves (default: the
    paper's law, 18 gain entries ``kp[0]``…``mv[2]``, ``km1``, ``km2``, ``kl``)."""
    controller = _default_base() if controller is None else controller
    return [e for name, _, shape in leaves(controller) for e in _leaf_entries(name, shape)]


def _kinds(controller) -> dict:
    return {e: kind for name, kind, shape in leaves(controller) for e in _leaf_entries(name, shape)}


_HEAD_RE = re.compile(r"^([a-z_][a-z0-9_]*)(.*)$")
_INDEX_RE = re.compile(r"^((?:\[\d+\])*)$")


def _unknown(name, controller):
    others = [n for n, _, shape in leaves(controller) if shape != ()]
    extra = f", or a parameter {others} (e.g. '{others[0]}[0]')" if others else ""
    return ValueError(f"unknown gain {name!r} of {type(controller).__name__}; use a gain field {list(FIELDS)}, "
                      f"optionally with an axis like 'kp[2]' or 'kp.l' (axes {list(AXIS_NAMES)}){extra}")


def _indices(text) -> list[int] | None:
    m = _INDEX_RE.match(text)
    return [int(i) for i in re.findall(r"\[(\d+)\]", text)] if m else None


def expand(name: str, controller=None) -> list[str]:
    """Entry names of ``controller`` (default: the paper's law) selected by
    ``name`` (see the module docstring: ``kp``, ``kp[2]``, ``kp.l``, ``km1``,
    ``k_swing``, ``k_swing.theta_s``, ``schedule[3]``, ``schedule.kp[0]``,
    ``schedule[3][7]``, ...).  Raises ValueError for anything else."""
    controller = _default_base() if controller is None else controller
    text = str(name).strip()
    m = _HEAD_RE.match(text)
    if not m:
        raise _unknown(name, controller)
    head, rest = m.groups()
    shapes = {n: shape for n, _, shape in leaves(controller)}
    if head in FIELDS and "gains" in shapes:
        return _expand_gain(name, head, rest)
    if head not in shapes or shapes[head] == ():
        raise _unknown(name, controller)
    shape = shapes[head]
    if rest.startswith("."):
        idx = _named_index(name, head, rest[1:], shape)
    else:
        idx = _indices(rest)
        if idx is None:
            raise ValueError(f"parameter {name!r}: expected {head}, {head}[i]{'[j]' if len(shape) == 2 else ''} "
                             f"or {head}.<{'axis' if len(shape) == 1 else 'row'}>")
    if len(idx) > len(shape) or any(i >= n for i, n in zip(idx, shape)):
        raise ValueError(f"parameter {name!r}: index out of range for {head} of shape {shape}")
    sub = tuple(idx)
    return [head + "".join(f"[{i}]" for i in sub + rest_idx) for rest_idx in np.ndindex(*shape[len(sub):])]


def _named_index(name, head, label, shape) -> list[int]:
    """Indices of ``head.<label>``: an axis of a 1-D leaf, a row (and
    optionally ``[j]``) of a 2-D leaf."""
    if len(shape) == 1:
        axes = AXIS_NAMES[: shape[0]]
        if label not in axes:
            raise ValueError(f"parameter {name!r}: unknown axis {label!r}; use one of {list(axes)}")
        return [axes.index(label)]
    rows = ROW_NAMES.get(head, ())
    for r, row in sorted(enumerate(rows), key=lambda t: -len(t[1])):  # longest row name first
        if label.startswith(row):
            tail = _indices(label[len(row):])
            if tail is not None and len(tail) <= 1:
                return [r] + tail
    raise ValueError(f"parameter {name!r}: unknown row {label!r} of {head}; use one of {list(rows)} "
                     f"(optionally followed by [j]) or {head}[r]")


def _expand_gain(name, field, rest) -> list[str]:
    if field in SCALAR_FIELDS:
        if rest:
            raise ValueError(f"gain {name!r}: {field} is a scalar gain and takes no axis")
        return [field]
    if not rest:
        return [f"{field}[{i}]" for i in range(3)]
    if rest.startswith("."):
        axis = rest[1:]
        if axis not in AXIS_NAMES:
            raise ValueError(f"gain {name!r}: unknown axis {axis!r}; use one of {list(AXIS_NAMES)}")
        return [f"{field}[{AXIS_NAMES.index(axis)}]"]
    idx = _indices(rest)
    if idx is None or len(idx) != 1:
        raise ValueError(f"unknown gain {name!r}; use a field {list(FIELDS)}, optionally with an axis "
                         f"like 'kp[2]' or 'kp.l' (axes {list(AXIS_NAMES)})")
    if idx[0] > 2:
        raise ValueError(f"gain {name!r}: axis index must be 0, 1 or 2 (θs, x, l)")
    return [f"{field}[{idx[0]}]"]


def flat(controller) -> np.ndarray:
    """The entries of ``controller``'s tunable leaves as float64, in ``entry_names`` order."""
    parts = []
    for name, _, shape in leaves(controller):
        value = getattr(controller, name)
        if shape == ():
            d = value.to_dict()
            parts += [np.asarray(d[f], dtype=float).ravel() for f in FIELDS]
        else:
            parts.append(np.asarray(value, dtype=float).ravel())
    return np.concatenate(parts)


def unflat(vec, controller) -> dict:
    """{leaf: value} of the flat entries ``vec`` (a NumPy or jnp array) shaped like ``controller``'s leaves."""
    out, k = {}, 0
    for name, _, shape in leaves(controller):
        if shape == ():
            fields = {}
            for f in FIELDS:
                n = 3 if f in AXIS_FIELDS else 1
                fields[f] = vec[k : k + 3] if n == 3 else vec[k]
                k += n
            out[name] = getattr(controller, name).replace(**fields)
        else:
            n = int(np.prod(shape))
            out[name] = vec[k : k + n].reshape(shape)
            k += n
    return out


def _per_entry(spec, controller, what) -> dict:
    """Resolve a {name: value} mapping (names as in ``expand``) to {entry: value}."""
    out = {}
    for name, value in (spec or {}).items():
        entries = expand(name, controller)
        arr = np.asarray(value, dtype=float)
        vals = np.broadcast_to(arr, (len(entries),)) if arr.ndim == 0 else arr.ravel()
        if vals.shape != (len(entries),):
            raise ValueError(f"{what} for {name!r} must be a number or a list of {len(entries)} numbers, got {value!r}")
        for e, v in zip(entries, vals):
            out[e] = float(v)
    return out


def free_entries(free=None, frozen=None, controller=None) -> list[str]:
    """Entry names (``entry_names`` order) in ``free`` (default: all) and not in ``frozen``."""
    controller = _default_base() if controller is None else controller
    names = entry_names(controller)
    free_set = set(names) if free is None else {e for n in free for e in expand(n, controller)}
    for n in frozen or ():
        free_set -= set(expand(n, controller))
    return [e for e in names if e in free_set]


class ParamSpace:
    """Map between an unconstrained vector z (shape (n_free,)) and a controller.

    Args:
      base: the controller (an adaptive-family law, e.g. from
        ``cranejax.build_controller``) supplying the options, the frozen
        entries and the reference point (``from_controller(base)`` is the
        usual start).  Default: the paper's law with the paper's gains.
      free: names to optimise (see ``expand``); default every entry.
      frozen: names to hold at ``base`` (removed from ``free``).
      transform: ``"exp"`` (default) or ``"softplus"`` for positive entries.
      floor: absolute lower bound of every positive entry (default 1e-6), > 0.
      lower, upper: {name: value} bounds.  Positive entries: lower ≥ floor
        (default the floor), upper > lower (default none).  Signed entries:
        both or neither (default none: the scaled identity).
      scale_floor: least scale s of a signed entry's identity (default 1), > 0.

    Raises ValueError naming the entry when a bound is invalid or the base
    value of a free entry lies outside its bounds.
    """

    def __init__(self, base=None, free=None, frozen=None, transform="exp", floor=DEFAULT_FLOOR, lower=None,
                 upper=None, scale_floor=DEFAULT_SCALE_FLOOR):
        base = _default_base() if base is None else base
        leaves(base)  # TypeError for a controller without PARAMS
        if transform not in TRANSFORMS:
            raise ValueError(f"transform must be one of {list(TRANSFORMS)}, got {transform!r}")
        floor, scale_floor = float(floor), float(scale_floor)
        if not (math.isfinite(floor) and floor > 0):
            raise ValueError(f"floor must be a finite number > 0, got {floor!r}")
        if not (math.isfinite(scale_floor) and scale_floor > 0):
            raise ValueError(f"scale_floor must be a finite number > 0, got {scale_floor!r}")
        names = entry_names(base)
        kinds = _kinds(base)
        self.base = base
        self.transform = transform
        self.floor = floor
        self.scale_floor = scale_floor
        self.names = free_entries(free, frozen, base)
        if not self.names:
            raise ValueError(f"no entry is left to tune (free = {free or 'all'}, frozen = {frozen})")
        lo_given = _per_entry(lower, base, "lower bound")
        hi_given = _per_entry(upper, base, "upper bound")
        base_flat = flat(base)
        self._base_flat = base_flat
        rows = []
        for e in self.names:
            b, kind = base_flat[names.index(e)], kinds[e]
            if kind == "positive":
                l, h = lo_given.get(e, floor), hi_given.get(e, math.inf)
                if not (math.isfinite(l) and l >= floor):
                    raise ValueError(f"lower bound of {e} must be finite and >= floor {floor}, got {l}")
                scale = max(abs(b - l), floor)
            else:
                l, h = lo_given.get(e, -math.inf), hi_given.get(e, math.inf)
                if math.isfinite(l) != math.isfinite(h):
                    raise ValueError(f"signed parameter {e}: give both a lower and an upper bound (a sigmoid onto "
                                     f"[lower, upper]) or neither (the scaled identity), got [{l}, {h}]")
                scale = max(abs(b), scale_floor)
            if not (h > l):
                raise ValueError(f"upper bound of {e} must exceed its lower bound {l}, got {h}")
            if not (l <= b <= h):
                raise ValueError(f"base {'gain' if kind == 'positive' else 'value'} {e} = {b} lies outside its bounds "
                                 f"[{l}, {h}]")
            rows.append((kind == "positive", l, h, scale, b))
        pos, lo, hi, scale, b = (np.asarray(c) for c in zip(*rows))
        self._positive = pos.astype(bool)
        self.lower = lo.astype(float)
        self.upper = hi.astype(float)
        self._scale = scale.astype(float)
        self._base_free = b.astype(float)
        self._bounded = np.isfinite(self.upper)
        self._index = np.asarray([names.index(e) for e in self.names], dtype=int)
        # per-branch constants, with harmless stand-ins where a branch does not apply
        self._lo_pos = np.where(self._positive, self.lower, 1.0)
        self._hi_pos = np.where(self._positive & self._bounded, self.upper, 2.0 * self._lo_pos + 1.0)
        self._lo_sig = np.where(~self._positive & self._bounded, self.lower, 0.0)
        self._hi_sig = np.where(~self._positive & self._bounded, self.upper, 1.0)

    # ------------------------------------------------------------------ info
    @property
    def size(self) -> int:
        """Number of free entries (length of z)."""
        return len(self.names)

    def describe(self) -> list[dict]:
        """One dict per free entry: name, kind, lower, upper (None = unbounded), base."""
        fin = lambda v: float(v) if math.isfinite(v) else None
        return [{"name": e, "kind": "positive" if p else "signed", "lower": fin(l), "upper": fin(h), "base": float(b)}
                for e, p, l, h, b in zip(self.names, self._positive, self.lower, self.upper, self._base_free)]

    # ------------------------------------------------------------- forward
    def _entries(self, z):
        z = jnp.clip(z, -Z_MAX, Z_MAX)
        c = lambda a: jnp.asarray(a, z.dtype)
        lo_p, hi_p, sig = c(self._lo_pos), c(self._hi_pos), jax.nn.sigmoid(z)
        if self.transform == "exp":
            pos_free = lo_p + jnp.exp(z)
            pos_bound = jnp.exp(jnp.log(lo_p) + (jnp.log(hi_p) - jnp.log(lo_p)) * sig)
        else:
            pos_free = lo_p + c(self._scale) * jax.nn.softplus(z)
            pos_bound = lo_p + (hi_p - lo_p) * sig
        signed_free = c(self._base_free) + c(self._scale) * z
        signed_bound = c(self._lo_sig) + (c(self._hi_sig) - c(self._lo_sig)) * sig
        bounded = jnp.asarray(self._bounded)
        g = jnp.where(jnp.asarray(self._positive), jnp.where(bounded, pos_bound, pos_free),
                      jnp.where(bounded, signed_bound, signed_free))
        return jnp.clip(g, c(self.lower), c(self.upper))

    def to_controller(self, z):
        """The base controller with the tunable entries of the unconstrained
        vector ``z`` (shape (n_free,)); traceable (jit/grad/vmap), the
        tuned leaves have z's dtype."""
        z = jnp.asarray(z)
        if z.shape != (self.size,):
            raise ValueError(f"z must have shape ({self.size},), got {z.shape}")
        vec = jnp.asarray(self._base_flat, z.dtype).at[self._index].set(self._entries(z))
        return self.base.replace(**unflat(vec, self.base))

    # ------------------------------------------------------------- inverse
    def from_controller(self, controller) -> np.ndarray:
        """z (float64 NumPy, shape (n_free,)) for ``controller`` (same law as
        the base); entries at a bound map to ±Z_MAX.  Raises ValueError
        naming an entry outside its bounds."""
        if type(controller) is not type(self.base):
            raise TypeError(f"expected a {type(self.base).__name__} (the space's law), got {type(controller).__name__}")
        g = flat(controller)[self._index]
        z = np.empty_like(g)
        for k, e in enumerate(self.names):
            lo, hi, v = self.lower[k], self.upper[k], g[k]
            if not (lo <= v <= hi):
                raise ValueError(f"{e} = {v} lies outside its bounds [{lo}, {hi}]")
            if not self._positive[k]:
                z[k] = _logit((v - lo) / (hi - lo)) if self._bounded[k] else (v - self._base_free[k]) / self._scale[k]
            elif self._bounded[k]:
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

    def start(self) -> np.ndarray:
        """``from_controller(base)``: the z of the base controller (float64)."""
        return self.from_controller(self.base)

    def params(self, z) -> dict:
        """{leaf: JSON-ready value} of ``to_controller(z)``'s tunable leaves:
        ``gains`` as ``Gains.to_dict()``, arrays as (nested) lists."""
        c = self.to_controller(jnp.asarray(np.asarray(z, dtype=float)))
        return {name: getattr(c, name).to_dict() if shape == () else np.asarray(getattr(c, name), dtype=float).tolist()
                for name, _, shape in leaves(c)}


def _logit(p: float) -> float:
    if p <= 0.0:
        return -Z_MAX
    if p >= 1.0:
        return Z_MAX
    return math.log(p) - math.log1p(-p)


def _softplus_inv(y: float) -> float:
    # log(expm1(y)), stable for large y: y + log(1 − e^{−y})
    return y + math.log(-math.expm1(-y))
