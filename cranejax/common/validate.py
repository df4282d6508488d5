"""Input validation with errors that name the field and the allowed range.

Validation runs on concrete (non-traced) values only: inside ``jit``/``vmap``
the leaves are tracers and the checks are skipped, so validated constructors
stay usable in transformed code.
"""

from __future__ import annotations

import numpy as np
import jax


def _concrete(value):
    """Return ``value`` as a NumPy array, or None when it is a tracer."""
    if isinstance(value, jax.core.Tracer):
        return None
    try:
        return np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"expected a number or array of numbers, got {value!r}") from exc


def check_finite(name: str, value) -> None:
    arr = _concrete(value)
    if arr is not None and not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr.tolist()}")


def check_positive(name: str, value, unit: str = "") -> None:
    """Raise ValueError unless every element of ``value`` is finite and > 0."""
    check_finite(name, value)
    arr = _concrete(value)
    if arr is not None and not np.all(arr > 0):
        raise ValueError(f"{name} must be > 0{(' ' + unit) if unit else ''} (allowed range (0, inf)), got {arr.tolist()}")


def check_nonnegative(name: str, value, unit: str = "") -> None:
    check_finite(name, value)
    arr = _concrete(value)
    if arr is not None and not np.all(arr >= 0):
        raise ValueError(f"{name} must be >= 0{(' ' + unit) if unit else ''} (allowed range [0, inf)), got {arr.tolist()}")


def check_open_interval(name: str, value, low: float, high: float, unit: str = "") -> None:
    """Raise ValueError unless ``low < value < high`` elementwise."""
    check_finite(name, value)
    arr = _concrete(value)
    lo, hi = _concrete(low), _concrete(high)
    if arr is None or lo is None or hi is None:
        return
    if not np.all((arr > lo) & (arr < hi)):
        u = f" {unit}" if unit else ""
        raise ValueError(f"{name} must lie in the open interval ({lo.tolist()}, {hi.tolist()}){u}, got {arr.tolist()}")


def check_shape(name: str, value, shape: tuple) -> None:
    got = np.shape(value)
    if got[len(got) - len(shape):] != shape:
        raise ValueError(f"{name} must have trailing shape {shape}, got shape {got}")
