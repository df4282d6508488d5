"""Controller gains of the paper's adaptive output-feedback law (eqs. 5–15)."""

from __future__ import annotations

import json

import jax.numpy as jnp
import numpy as np

from ..common import jsonio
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
    def from_dict(cls, data: dict, base: "Gains | None" = None) -> "Gains":
        """Build gains from a dict of field names; missing fields come from
        ``base`` (default: the paper's gains).  Unknown keys raise ValueError."""
        base = PAPER_GAINS if base is None else base
        unknown = sorted(set(data) - set(AXIS_FIELDS + SCALAR_FIELDS))
        if unknown:
            raise ValueError(f"unknown gain field(s) {unknown}; allowed: {list(AXIS_FIELDS + SCALAR_FIELDS)}")
        kwargs = {}
        for name in AXIS_FIELDS + SCALAR_FIELDS:
            value = data.get(name, getattr(base, name))
            try:
                arr = np.asarray(value, dtype=float)
            except (TypeError, ValueError):
                raise ValueError(f"gain field {name!r} must be numeric, got {value!r}") from None
            if name in AXIS_FIELDS and arr.shape != (3,):
                raise ValueError(f"gain field {name!r} must be a list of 3 numbers (θs, x, l), got {value!r}")
            if name in SCALAR_FIELDS and arr.shape != ():
                raise ValueError(f"gain field {name!r} must be a single number, got {value!r}")
            kwargs[name] = arr
        return cls(**kwargs)

    def save(self, path) -> None:
        """Write the gains as JSON (the format ``cranejax simulate --gains`` reads)."""
        jsonio.write(path, self.to_dict())

    @classmethod
    def load(cls, path) -> "Gains":
        """Read a gains JSON file; missing fields default to the paper's gains."""
        with open(path) as fh:
            try:
                data = json.load(fh)
            except json.JSONDecodeError as exc:
                raise ValueError(f"gains file {path}: not valid JSON ({exc})") from None
        if not isinstance(data, dict):
            raise ValueError(f"gains file {path}: expected a JSON object of gain fields")
        return cls.from_dict(data)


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
