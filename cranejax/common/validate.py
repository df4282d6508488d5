"""Input validation with errors that name the field and the allowed range.

Validation runs on concrete (non-traced) values only: inside ``jit``/``vmap``
the leaves are tracers and the checks are skipped, so validated constructors
stay usable in transformed code.

``batched=True`` checks a batch (a leading scenario axis) in one vectorised
pass and reports the first bad scenario alone, with the message a single
scenario would give plus `` (scenario i)``.
"""

from __future__ import annotations

import jax
import numpy as np


def _concrete(value):
    """Return ``value`` as a NumPy array, or None when it is a tracer."""
    if isinstance(value, jax.core.Tracer):
        return None
    try:
        return np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"expected a number or array of numbers, got {value!r}") from exc


def _row(x, i):
    """Scenario ``i`` of ``x`` (a value shared by all scenarios stays whole)."""
    return x[i] if np.ndim(x) else x


def check(ok, message, *values, batched: bool = False) -> None:
    """Raise ValueError(``message(*values)``) unless ``ok`` (a bool array) is
    all true.  ``batched``: ``ok`` and ``values`` have a leading scenario axis
    (a value without one is shared by all scenarios); the message is that of
    the first scenario with a False, plus `` (scenario i)``."""
    ok = np.asarray(ok)
    if ok.all():
        return
    if not batched:
        raise ValueError(message(*values))
    i = int(np.argmin(ok.reshape(len(ok), -1).all(axis=1)))
    raise ValueError(message(*(_row(v, i) for v in values)) + f" (scenario {i})")


def check_finite(name: str, value, batched: bool = False) -> None:
    arr = _concrete(value)
    if arr is not None:
        check(np.isfinite(arr), lambda a: f"{name} must be finite, got {a.tolist()}", arr, batched=batched)


def check_positive(name: str, value, unit: str = "", batched: bool = False) -> None:
    """Raise ValueError unless every element of ``value`` is finite and > 0."""
    check_finite(name, value, batched)
    arr = _concrete(value)
    if arr is not None:
        check(arr > 0, lambda a: f"{name} must be > 0{(' ' + unit) if unit else ''} (allowed range (0, inf)), "
              f"got {a.tolist()}", arr, batched=batched)


def check_nonnegative(name: str, value, unit: str = "", batched: bool = False) -> None:
    check_finite(name, value, batched)
    arr = _concrete(value)
    if arr is not None:
        check(arr >= 0, lambda a: f"{name} must be >= 0{(' ' + unit) if unit else ''} (allowed range [0, inf)), "
              f"got {a.tolist()}", arr, batched=batched)


def check_open_interval(name: str, value, low: float, high: float, unit: str = "", batched: bool = False) -> None:
    """Raise ValueError unless ``low < value < high`` elementwise (``low``,
    ``high``: shared, or one per scenario when ``batched``)."""
    check_finite(name, value, batched)
    arr = _concrete(value)
    lo, hi = _concrete(low), _concrete(high)
    if arr is None or lo is None or hi is None:
        return
    u = f" {unit}" if unit else ""
    # per-scenario bounds (B,) against values (B, ...): align on the leading axis
    lo_b, hi_b = (x.reshape(x.shape + (1,) * (arr.ndim - x.ndim)) if batched and x.ndim else x for x in (lo, hi))
    check((arr > lo_b) & (arr < hi_b),
          lambda a, l, h: f"{name} must lie in the open interval ({l.tolist()}, {h.tolist()}){u}, got {a.tolist()}",
          arr, lo, hi, batched=batched)


def check_shape(name: str, value, shape: tuple) -> None:
    got = np.shape(value)
    if got[len(got) - len(shape):] != shape:
        raise ValueError(f"{name} must have trailing shape {shape}, got shape {got}")
