"""``fit.toml``: what ``cranejax fit`` reads.  Schema, defaults, checks (the config kit of ``cranejax.common.config``).

::

    plant = "../plants/paper_lab.toml"   # the base plant (relative to this file); every value not freed
    [logs]
    fit = ["logs/run_0.csv", "logs/run_1.csv"]   # CSV logs with trajectory.csv's columns
    validate = ["logs/run_2.csv"]                # held out: prediction error only
    [windows]
    length = 0.5               # s, multiple-shooting window
    residual_every = 1         # use every k-th sample of a window in the residual
    free_start = true          # each window's start position estimated (pinned by its logged row), not fixed
    [params]                   # the free parameters; each a table (or a number: its start)
    m_t = {start = 8.0, lo = 1.0, hi = 100.0}
    J = {start = 6.8}
    m_c = {start = "hoist", per_log = true, lo = 0.05, hi = 20.0}
    trolley_f1 = {start = 1.0, lo = 0.0, hi = 100.0}
    [sensors]                  # residual scale σ = sqrt(resolution²/12 + noise_std²); default the plant file's
    resolution = [0.036, 1.3e-5, 6e-6, 0.045, 0.045]   # θs deg, x m, l m, θ1 deg, θ2 deg
    noise_std = [0.0, 0.0, 0.0, 0.0, 0.0]
    [solver]
    max_steps = 300
    rtol = 1e-8
    atol = 1e-8

Parameter names: ``m_t``, ``J``, ``m_c`` and ``AXIS_fK`` for AXIS in slew,
trolley, hoist and K in 1, 2, 3 (f(v) = f1·tanh(f2·v) + f3·|v|·v).  A start
defaults to the plant file's value; ``m_c``'s may be ``"hoist"`` (per log,
the static hoist balance −median(F_l)/g) and a list (one per log with
``per_log``).  Bounds default to (1e-9, inf); lo < hi and lo < start < hi
are checked.  The delay is not fitted (see docs/fit.md).
"""

from __future__ import annotations

import dataclasses
import math
import os

from ..common.config import REQUIRED, ConfigError, boolean, check_keys, either, load_toml, number, section, string, vector
from ..common.units import RAD_PER_DEG
from .model import NAMES

FLOOR = 1e-9
_POS = number(0.0, lo_open=True)
_PARAM_KEYS = ("start", "lo", "hi", "per_log")
def _paths(key, v):
    """A list of paths (empty allowed)."""
    return [] if v == [] else vector(None, string)(key, v)


SCHEMAS = {
    "logs": {"fit": (vector(None, string), REQUIRED), "validate": (_paths, [])},
    "windows": {"length": (_POS, 0.5), "residual_every": (number(1, 10_000, integer=True), 1),
                "free_start": (boolean, True)},
    "sensors": {"resolution": (vector(5, number(0.0)), None), "noise_std": (vector(5, number(0.0)), None)},
    "solver": {"max_steps": (number(1, 100_000, integer=True), 300), "rtol": (_POS, 1e-8), "atol": (_POS, 1e-8)},
}


@dataclasses.dataclass
class ParamConfig:
    """One free parameter as the config gives it (start None: the plant's)."""

    name: str
    start: object = None  # None, a number, "hoist", or a list (per log)
    lo: float = FLOOR
    hi: float = math.inf
    per_log: bool = False


@dataclasses.dataclass
class FitConfig:
    path: str
    plant: str
    fit_logs: list
    validate_logs: list
    window: float
    residual_every: int
    params: list
    resolution: list | None
    noise_std: list | None
    max_steps: int
    rtol: float
    atol: float
    free_start: bool = True


def _param(name, raw) -> ParamConfig:
    key = f"params.{name}"
    if isinstance(raw, (int, float)) and not isinstance(raw, bool):
        raw = {"start": raw}
    if not isinstance(raw, dict):
        raise ConfigError(f"{key}: must be a table {{start, lo, hi}} or a number (the start), got {raw!r}")
    check_keys(key + ".", raw, _PARAM_KEYS)
    lo = number(0.0)(f"{key}.lo", raw["lo"]) if "lo" in raw else FLOOR
    hi = number(allow_inf=True)(f"{key}.hi", raw["hi"]) if "hi" in raw else math.inf
    lo = max(lo, FLOOR)
    if not lo < hi:
        raise ConfigError(f"{key}: bounds lo = {raw.get('lo', FLOOR)!r} >= hi = {hi!r}; need lo < hi")
    per_log = raw.get("per_log", False)
    if not isinstance(per_log, bool):
        raise ConfigError(f"{key}.per_log: must be true or false, got {per_log!r}")
    if per_log and name != "m_c":
        raise ConfigError(f"{key}.per_log: only m_c can be one per log")
    start = raw.get("start")
    if start is not None:
        if start == "hoist":
            if name != "m_c":
                raise ConfigError(f"{key}.start: \"hoist\" (the static hoist balance) is for m_c only")
        else:
            items = start if isinstance(start, list) else [start]
            if isinstance(start, list) and not per_log:
                raise ConfigError(f"{key}.start: a list needs per_log = true")
            for i, s in enumerate(items):
                k = f"{key}.start" + (f"[{i}]" if isinstance(start, list) else "")
                v = either(number(), what="a number" + (" or \"hoist\"" if name == "m_c" else ""))(k, s)
                if not lo < v < hi:
                    raise ConfigError(f"{k}: {v!r} lies outside the bounds ({lo:g}, {hi:g})")
    return ParamConfig(name, start, lo, hi, per_log)


def load_fit_config(path) -> FitConfig:
    """Read and check ``fit.toml``; paths in it are made relative to its folder."""
    raw, _ = load_toml(path, "--config")
    where = f"--config {os.fspath(path)}"
    try:
        if not isinstance(raw, dict):
            raise ConfigError("must be a TOML table")
        check_keys("", raw, ("plant", "params", *SCHEMAS), "key")
        if "plant" not in raw:
            raise ConfigError("plant: missing (required): the path of the base plant file")
        plant = string("plant", raw["plant"])
        sec = {n: section(n, raw.get(n, {}), s) for n, s in SCHEMAS.items()}
        params_raw = raw.get("params", {})
        if not isinstance(params_raw, dict) or not params_raw:
            raise ConfigError("params: missing or empty; free at least one parameter (e.g. [params] m_c = 1.0)")
        check_keys("params.", params_raw, NAMES, "parameter")
        params = [_param(n, v) for n, v in params_raw.items()]
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from None
    base = os.path.dirname(os.path.abspath(os.fspath(path)))
    rel = lambda p: p if os.path.isabs(p) else os.path.normpath(os.path.join(base, p))
    for p in params:
        if isinstance(p.start, list) and len(p.start) != len(sec["logs"]["fit"]):
            raise ConfigError(f"{where}: params.{p.name}.start: {len(p.start)} values for "
                              f"{len(sec['logs']['fit'])} fit logs")
    return FitConfig(path=os.fspath(path), plant=rel(plant), fit_logs=[rel(p) for p in sec["logs"]["fit"]],
                     validate_logs=[rel(p) for p in sec["logs"]["validate"]], window=sec["windows"]["length"],
                     residual_every=sec["windows"]["residual_every"], params=params,
                     resolution=sec["sensors"]["resolution"], noise_std=sec["sensors"]["noise_std"],
                     max_steps=sec["solver"]["max_steps"], rtol=sec["solver"]["rtol"], atol=sec["solver"]["atol"],
                     free_start=sec["windows"]["free_start"])


def si_sensors(values):
    """Plant-file sensor units (deg for θs, θ1, θ2) to SI (rad)."""
    return [float(v) * (RAD_PER_DEG if i in (0, 3, 4) else 1.0) for i, v in enumerate(values)]
