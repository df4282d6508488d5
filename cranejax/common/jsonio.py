"""Strict JSON for every file the project writes.

The standard library writes ``NaN``, ``Infinity`` and ``-Infinity``, which are
not JSON (and a text substitution of them once produced ``-null``).  Every
JSON file of cranejax, ``tuning`` and ``benchmarks`` goes through ``dumps``
here, with one documented encoding of the non-finite floats:

- NaN (a value that is not available, e.g. the settling time of a run that
  failed) is written as ``null``;
- +inf / −inf (e.g. "never settled") are written as the strings ``"inf"`` and
  ``"-inf"``.

``loads``/``load`` read such files back, turning the strings ``"inf"`` and
``"-inf"`` into floats again (``null`` stays ``None``).  NumPy scalars and
arrays are written as plain numbers and (nested) lists, tuples as lists.
The output is always valid JSON: ``json.dumps(..., allow_nan=False)``.
"""

from __future__ import annotations

import json
import math
import os

import numpy as np

from .io import atomic_write_bytes

INF, NEG_INF = "inf", "-inf"


def encode(obj, default=None):
    """``obj`` with non-finite floats replaced as documented above and NumPy
    values turned into Python ones (dicts, lists, str, int, float, bool, None).
    Any other object goes through ``default`` (as for ``json.dumps``) when
    given, and its result is encoded in turn."""
    if isinstance(obj, dict):
        return {k if isinstance(k, str) else str(k): encode(v, default) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [encode(v, default) for v in obj]
    if isinstance(obj, np.ndarray):
        return encode(obj.tolist(), default)
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        v = float(obj)
        if math.isnan(v):
            return None
        if math.isinf(v):
            return INF if v > 0 else NEG_INF
        return v
    if obj is None or isinstance(obj, str):
        return obj
    if hasattr(obj, "__fspath__"):
        return os.fspath(obj)
    if default is not None:
        return encode(default(obj), default)
    return obj


def decode(obj):
    """Inverse of ``encode`` for the infinities: "inf"/"-inf" strings → floats."""
    if isinstance(obj, dict):
        return {k: decode(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [decode(v) for v in obj]
    if obj == INF:
        return math.inf
    if obj == NEG_INF:
        return -math.inf
    return obj


def dumps(obj, indent=None, default=None) -> str:
    """Strict JSON text of ``obj`` (never NaN/Infinity; see the module doc).
    Raises TypeError for an object that is not JSON and ``default`` leaves so."""
    return json.dumps(encode(obj, default), indent=indent, allow_nan=False)


def _reject_constant(name):
    raise ValueError(f"invalid JSON constant {name}")


def loads(text: str):
    """Parse strict JSON (rejects NaN/Infinity) and decode "inf"/"-inf"."""
    return decode(json.loads(text, parse_constant=_reject_constant))


def load(path):
    """``loads`` of the file at ``path``."""
    with open(path) as fh:
        return loads(fh.read())


def write(path, obj, indent=2, default=None) -> None:
    """Write ``obj`` as strict JSON (and a final newline) to ``path``,
    creating its folder; atomic (``cranejax.common.io.atomic_write_bytes``)."""
    path = os.fspath(path)
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    atomic_write_bytes(path, (dumps(obj, indent=indent, default=default) + "\n").encode())
