"""Time settings of a closed-loop run, validated once: ``TimeSettings``.

Every time is in seconds.  The rules (the simulator's; ``simulate`` applies
them through this module, the command line, tuning and robustness configs
check them here up front so that an error names what the user typed):

- ``control_period = k·dt`` (sampled control; ignored when ``continuous``),
- ``record_every = k·period`` with period = control_period, or dt when
  continuous,
- ``duration = k·record_every``,

each k a whole number >= 1 (to 1e-9 relative).  When ``record_every`` is not
given it defaults to 0.01 s if that is a whole multiple of the period, else to
the period itself (``default_record_every``).

The recorded ``Trajectory`` holds, per scenario and sample, q (5), q̇ (5),
u (3), m̂_c (1) and the controller state (8 floats for ``AdaptiveController``,
the largest built-in law), so a run records

    bytes = batch · (duration/record_every + 1) · (14 + state floats) · bytes per float

``TimeSettings.check_memory`` refuses a run whose recorded trajectory would
exceed a budget (default ``MEMORY_BUDGET`` = 4 GiB; the peak while the result
is assembled is about twice that), naming the duration and recording-interval
flags or keys, so that ``--duration 1e9`` fails at once instead of allocating
until the process is killed.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from collections.abc import Mapping

import numpy as np

from ..common.config import ConfigError

#: Default recording interval when it is a whole multiple of the period, s.
DEFAULT_RECORD_EVERY = 0.01
#: Default budget for the recorded trajectory of one run, bytes (4 GiB).
MEMORY_BUDGET = 4 * 2**30
#: Floats recorded per sample besides the controller state: q 5, q̇ 5, u 3, m̂_c 1.
RECORDED_FLOATS = 14
#: Controller-state floats per sample of ``AdaptiveController`` (qv 3, ξ 3, I, l0).
STATE_FLOATS = 8

FIELDS = ("dt", "control_period", "continuous", "duration", "record_every")


def whole_multiple(value: float, unit: float) -> int | None:
    """k when ``value = k·unit`` for a whole k >= 1 (to 1e-9 relative), else None
    (also when value / unit overflows, e.g. a unit of 1e-320 s)."""
    ratio = value / unit
    if not math.isfinite(ratio):
        return None
    k = round(ratio)
    if k < 1 or abs(k * unit - value) > 1e-9 * max(1.0, abs(value)):
        return None
    return k


def default_record_every(dt: float, control_period: float, continuous: bool = False) -> float:
    """The default recording interval, s: 0.01 when that is a whole multiple of
    the period (control_period, or dt when continuous), else the period."""
    period = dt if continuous else control_period
    return DEFAULT_RECORD_EVERY if whole_multiple(DEFAULT_RECORD_EVERY, period) else period


def _fmt(v: float) -> str:
    return f"{v:.12g}"


def _bytes(n: float) -> str:
    for unit, size in (("TiB", 2**40), ("GiB", 2**30), ("MiB", 2**20), ("KiB", 2**10)):
        if n >= size:
            return f"{n / size:.3g} {unit}"
    return f"{int(n)} B"


@dataclasses.dataclass(frozen=True, kw_only=True)
class TimeSettings:
    """Time settings of a run (all s), validated on construction.

    dt: plant RK4 step.
    control_period: zero-order-hold sampling period Ts, a whole multiple of dt
      (ignored when ``continuous``).
    continuous: controller and plant integrated as one ODE (no sampling).
    duration: simulated time, a whole multiple of record_every.
    record_every: recording interval, a whole multiple of the period; None
      applies ``default_record_every`` (the stored value is the resolved one).
    names: optional mapping from field to the user's name for it (e.g.
      ``{"duration": "--duration"}`` or ``{"duration": "simulation.duration"}``);
      errors start with that name.  Fields not named use their own name.

    Raises ``ConfigError`` (a ``ValueError``), e.g.
    ``--record-every: 0.003 s must be a whole multiple of --control-period = 0.005 s``.
    ``replace(**changes)`` returns a validated copy (``record_every=None``
    re-applies the default rule).
    """

    dt: float = 1e-3
    control_period: float = 5e-3
    continuous: bool = False
    duration: float = 30.0
    record_every: float | None = None
    names: Mapping | None = dataclasses.field(default=None, compare=False, repr=False)

    def __post_init__(self):
        unknown = sorted(set(self.names or ()) - set(FIELDS))
        if unknown:
            raise TypeError(f"TimeSettings.names: unknown field(s) {unknown}; allowed: {list(FIELDS)}")
        if not isinstance(self.continuous, (bool, np.bool_)):
            raise ConfigError(f"{self.name('continuous')}: must be true or false, got {self.continuous!r}")
        object.__setattr__(self, "continuous", bool(self.continuous))
        for f in ("dt", "duration") + (() if self.continuous else ("control_period",)):
            self._positive(f)
        defaulted = self.record_every is None
        if defaulted:
            object.__setattr__(self, "record_every", default_record_every(self.dt, self.control_period, self.continuous))
        else:
            self._positive("record_every")
        if not self.continuous:
            self._multiple("control_period", "dt")
        self._multiple("record_every", "dt" if self.continuous else "control_period")
        self._multiple("duration", "record_every", " (the default recording interval)" if defaulted else "")

    # ----------------------------------------------------------- validation
    def name(self, field: str) -> str:
        """The user's name for ``field`` (the field's own name by default)."""
        return (self.names or {}).get(field, field)

    def _positive(self, field):
        v = getattr(self, field)
        if isinstance(v, bool) or not isinstance(v, numbers.Real) or not (math.isfinite(v) and v > 0):
            raise ConfigError(f"{self.name(field)}: must be a finite number > 0 s, got {v!r}")
        object.__setattr__(self, field, float(v))

    def _multiple(self, field, unit_field, how=""):
        value, unit = getattr(self, field), getattr(self, unit_field)
        if whole_multiple(value, unit) is None:
            if self.continuous and unit_field == "dt" and field == "record_every":
                how = " (continuous control)"
            raise ConfigError(f"{self.name(field)}: {_fmt(value)} s must be a whole multiple of "
                              f"{self.name(unit_field)} = {_fmt(unit)} s{how}")

    # -------------------------------------------------------------- derived
    @property
    def period(self) -> float:
        """The controller's update interval, s: control_period, or dt when continuous."""
        return self.dt if self.continuous else self.control_period

    def steps(self) -> tuple[int, int, int]:
        """(plant steps per period, periods per record, records after t = 0)."""
        n_sub = 1 if self.continuous else whole_multiple(self.control_period, self.dt)
        period = n_sub * self.dt
        n_per_record = whole_multiple(self.record_every, period)
        return n_sub, n_per_record, whole_multiple(self.duration, n_per_record * period)

    @property
    def n_samples(self) -> int:
        """Recorded samples per scenario (t = 0, record_every, …, duration)."""
        return self.steps()[2] + 1

    def recorded_bytes(self, batch: int = 1, dtype="float32", state_floats: int = STATE_FLOATS) -> int:
        """Bytes of the recorded ``Trajectory`` of ``batch`` scenarios (see the
        module docstring) in floats of ``dtype`` ("float32", "float64" or a NumPy dtype)."""
        return int(batch) * self.n_samples * (RECORDED_FLOATS + state_floats) * np.dtype(dtype).itemsize

    def check_memory(self, batch: int = 1, budget_bytes: float = MEMORY_BUDGET, dtype="float32",
                     state_floats: int = STATE_FLOATS) -> int:
        """Raise ``ConfigError`` naming duration and record_every when the
        recorded trajectory would exceed ``budget_bytes``; else return its bytes."""
        need = self.recorded_bytes(batch, dtype, state_floats)
        if need > budget_bytes:
            d, r = self.name("duration"), self.name("record_every")
            raise ConfigError(
                f"{d}/{r}: the recorded trajectory would take {_bytes(need)} ({self.n_samples} samples × {int(batch)} "
                f"scenario(s)), over the {_bytes(budget_bytes)} budget; shorten {d} or raise {r}")
        return need

    # ------------------------------------------------------------ plumbing
    @staticmethod
    def key_names(prefix: str, **given) -> dict:
        """A ``names`` mapping: each field under ``prefix`` ("simulation." → "simulation.dt";
        "--" → "--dt", "--control-period": a flag, underscores as dashes), ``given`` overriding some."""
        flag = prefix.startswith("-")
        return {f: given.get(f, prefix + (f.replace("_", "-") if flag else f)) for f in FIELDS}

    def replace(self, **changes) -> "TimeSettings":
        """A validated copy with some fields changed (names kept unless given)."""
        return dataclasses.replace(self, **changes)

    def as_kwargs(self) -> dict:
        """The keyword arguments ``cranejax.simulate`` takes for these settings."""
        return {f: getattr(self, f) for f in FIELDS}
