"""Controller gains of the paper's adaptive output-feedback law (eqs. 5–15)."""

from __future__ import annotations

import json
import math
import numbers
import os

import jax
import jax.numpy as jnp
import numpy as np

from ..common import jsonio
from ..common.config import ConfigError, read_json
from ..common.pytree import pytree_dataclass
from ..common.validate import check_positive, check_shape

#: Per-axis gain fields (shape (3,), order θs, x, l) and scalar gain fields.
AXIS_FIELDS = ("kp", "kv1", "kv2", "phi", "mv")
SCALAR_FIELDS = ("km1", "km2", "kl")


@pytree_dataclass
class Gains:
    """Gains of eqs. (5)–(15); every one strictly positive.

    Per-axis, shape (3,), order (θs, x, l):
      kp:  k_p1..3, proportional gains (N·m/rad for θs, N/m for x and l).
      kv1: k_v·1, virtual spring between plant and virtual mass (same units as kp).
      kv2: k_v·2, virtual spring between virtual mass and target (same units).
      phi: φ, virtual damping (N·s/m-like; the filter is unit-agnostic).
      mv:  m_v, virtual masses (kg-like).
    Scalars:
      km1: k_m1 of eq. (14), m̂_cp rate gain: d m̂_cp/dt = g l̇ / k_m1 (m²/(s²·kg)).
      km2: k_m2 of eq. (14), supplementary estimate gain (kg/m).
      kl:  k_l of eq. (15), cable-barrier gain (N·m·rad²/m²-like).

    Raises ValueError naming the field for a non-positive or non-finite gain.
    """

    kp: jnp.ndarray
    kv1: jnp.ndarray
    kv2: jnp.ndarray
    phi: jnp.ndarray
    mv: jnp.ndarray
    km1: jnp.ndarray
    km2: jnp.ndarray
    kl: jnp.ndarray

    def __post_init__(self):
        for name in AXIS_FIELDS + SCALAR_FIELDS:
            value = getattr(self, name)
            if isinstance(value, (list, tuple)):  # any numeric sequence: converted to a float64 array
                value = _numeric_array(f"Gains.{name}", value)
                object.__setattr__(self, name, value)
            elif isinstance(value, (bool, np.bool_, str)):
                raise ValueError(f"Gains.{name} must be a positive number or array, got {value!r}")
        for name in AXIS_FIELDS:
            check_shape(f"Gains.{name}", getattr(self, name), (3,))
        for name in AXIS_FIELDS + SCALAR_FIELDS:
            check_positive(f"Gains.{name}", getattr(self, name))

    def to_dict(self) -> dict:
        """Plain-Python form (lists of 3 for per-axis gains), JSON-ready."""
        out = {}
        for name in AXIS_FIELDS:
            out[name] = [float(v) for v in np.asarray(getattr(self, name))]
        for name in SCALAR_FIELDS:
            out[name] = float(np.asarray(getattr(self, name)))
        return out

    @classmethod
    def from_dict(cls, data: dict, base: "Gains | None" = None, source: str | None = None) -> "Gains":
        """Build gains from a dict of field names; missing fields come from
        ``base`` (default: the paper's gains).

        Strict: a per-axis field must be a list of 3 positive numbers, a scalar
        field one positive number (JSON numbers; strings, booleans, NaN, ±inf,
        unknown fields, wrong lengths and values <= 0 are refused).  Raises
        ``ConfigError`` (a ``ValueError``) naming the field, after ``source``
        (e.g. the file name) when given: ``g.json: kp[0] must be a positive
        number, got "1"``."""
        base = PAPER_GAINS if base is None else base
        at = f"{source}: " if source else ""
        if not isinstance(data, dict):
            raise ConfigError(f"{at}expected a JSON object of gain fields, got {_show(data)}")
        unknown = [k for k in data if k not in AXIS_FIELDS + SCALAR_FIELDS]
        if unknown:
            raise ConfigError(f"{at}unknown gain field {_show(unknown[0])}; allowed: "
                              f"{', '.join(AXIS_FIELDS + SCALAR_FIELDS)}")
        kwargs = {}
        for name in AXIS_FIELDS + SCALAR_FIELDS:
            if name not in data:
                kwargs[name] = getattr(base, name)
                continue
            value = data[name]
            if isinstance(value, (np.ndarray, np.generic, jax.Array)):  # arrays: as the lists they hold
                value = np.asarray(value).tolist()
            if name in AXIS_FIELDS:
                if not isinstance(value, (list, tuple)) or len(value) != 3:
                    raise ConfigError(f"{at}{name} must be a list of 3 positive numbers (θs, x, l), "
                                      f"got {_show(value)}")
                for i, v in enumerate(value):
                    _check_gain(f"{at}{name}[{i}]", v)
            else:
                _check_gain(f"{at}{name}", value)
            kwargs[name] = np.asarray(value, dtype=float)
        return cls(**kwargs)

    def save(self, path) -> None:
        """Write the gains as JSON (the format ``cranejax simulate --gains`` reads)."""
        jsonio.write(path, self.to_dict())

    @classmethod
    def load(cls, path) -> "Gains":
        """Read a gains JSON file (``from_dict`` rules; missing fields default
        to the paper's gains).  Errors start with the file name as given."""
        name = os.fspath(path)
        data = read_json(path, "gains file")
        return cls.from_dict(data, source=name)


def _show(value) -> str:
    """A value as the user wrote it in JSON (strings quoted, NaN as NaN)."""
    try:
        return json.dumps(value)
    except (TypeError, ValueError):
        return repr(value)


def _check_gain(key: str, v) -> None:
    if isinstance(v, (bool, np.bool_)) or not isinstance(v, numbers.Real) or not (math.isfinite(v) and v > 0):
        raise ConfigError(f"{key} must be a positive number, got {_show(v)}")


def _numeric_array(key: str, seq):
    """A float64 array of a numeric sequence (strings and booleans refused);
    a sequence holding tracers becomes a jnp array."""
    for i, v in enumerate(seq):
        if isinstance(v, (bool, np.bool_, str)):
            raise ValueError(f"{key}[{i}] must be a number, got {v!r}")
    try:
        return np.asarray(seq, dtype=float)
    except (TypeError, ValueError, jax.errors.TracerArrayConversionError):
        return jnp.asarray(seq)


#: The paper's gains for Experiments 1–3 (Section IV).
#: Stored as float64 NumPy arrays so that ``--x64`` runs see the exact values.
PAPER_GAINS = Gains(
    kp=np.array([35.0, 86.0, 220.0]),
    kv1=np.array([12.0, 1.6, 2.0]),
    kv2=np.array([5.0, 0.5, 0.5]),
    phi=np.array([0.1, 0.1, 0.1]),
    mv=np.array([1.0, 1.0, 1.0]),
    km1=np.array(0.4),
    km2=np.array(0.15),
    kl=np.array(0.01),
)

#: The hand-damped gains: the paper's with a larger virtual damping φ = (30, 40, 30) and filter
#: spring k_v1 = (300, 400, 300), which make the proposed law stable on the frictionless plant
#: (docs/paper-findings.md).  ``docs/damped_gains.json`` holds the same numbers as a file for the
#: configs (tests/test_gains_files.py checks that they agree).
DAMPED_GAINS = PAPER_GAINS.replace(kv1=np.array([300.0, 400.0, 300.0]), phi=np.array([30.0, 40.0, 30.0]))
