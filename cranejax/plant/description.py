"""One plant description: a crane's mechanics, sensors, actuators and control period, read from a file.

A plant file (TOML, or JSON with the same tables) describes one crane for
``cranejax simulate --plant FILE`` and for the ``[plant]`` table of tune and
robustness configs (``[plant] file = "..."`` or the tables inline).  Every
key is optional; a missing key takes the paper's lab value, so an empty file
is the paper's rig (``configs/plants/paper_lab.toml`` spells them out)::

    name = "paper_lab"                 # free text
    control_period = 0.005             # s, the zero-order-hold period Ts
    dt = 0.001                         # s, the RK4 step (Ts a whole multiple of it)

    [mechanics]
    m_t = 8.0                          # trolley mass, kg
    J = 6.8                            # jib inertia about the mast, kg·m²
    m_c = 1.0                          # cargo mass, kg (nominal: what the LQR designs on)
    g = 9.8                            # m/s²

    [cable]
    l_min = 0.01                       # m, lower cable bound l_m (a run below it fails)
    l_max = 1.0                        # m, upper bound l_M

    [friction]                         # omitted: frictionless; each axis [f1, f2, f3] or omitted (none)
    slew = [34.11, 1.0, 0.329]         # f(v) = f1·tanh(f2·v) + f3·|v|·v
    trolley = [35.77, 8000.11, 90.0]
    hoist = [38.0, 2000.0, 88.0]

    [sensors]
    resolution = [0, 0, 0, 0, 0]       # quantisation steps θs deg, x m, l m, θ1 deg, θ2 deg (0: exact)
    noise_std = [0, 0, 0, 0, 0]        # Gaussian noise σ, same units (omitted or all 0: none)
    delay = 0                          # whole control periods

    [actuators]
    u_max = [inf, inf, inf]            # saturation |τs| N·m, |Fx| N, |Fl| N (inf: none)
    lag = [0, 0, 0]                    # first-order lag τ per axis, s (0: none)
    rate_limit = [inf, inf, inf]       # |du_applied/dt| N·m/s, N/s, N/s (inf: none; needs lag > 0)

``PlantDescription`` holds the checked values in SI units (radians);
``scenario_kwargs`` gives the keywords of ``cranejax.scenario``; ``to_dict``
and ``dumps`` write a file that reads back to the same description (what a
fit writes).  Errors are one-line ``ConfigError`` messages that start with
the file (or config key) and the dotted key, e.g.
``--plant crane.toml: mechanics.m_t: must be > 0.0, got -1``.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os

import numpy as np

from ..common.config import ConfigError, check_keys, load_toml, number, read_text, section, string, vector
from ..common.units import DEG_PER_RAD, RAD_PER_DEG
from .params import CraneParams, Friction

_POS = number(0.0, lo_open=True)
_NONNEG = number(0.0)
_POS_INF = number(0.0, lo_open=True, allow_inf=True)
_ANGLE_COORDS = (0, 3, 4)  # θs, θ1, θ2: degrees in the file

#: The tables of a plant file: {table: {key: (spec, default)}} (None: the paper's value / off).
SCHEMA = {
    "mechanics": {"m_t": (_POS, 8.0), "J": (_POS, 6.8), "m_c": (_POS, 1.0), "g": (_POS, 9.8)},
    "cable": {"l_min": (_POS, 0.01), "l_max": (_POS, 1.0)},
    "friction": {"slew": (vector(3, _NONNEG), None), "trolley": (vector(3, _NONNEG), None),
                 "hoist": (vector(3, _NONNEG), None)},
    "sensors": {"resolution": (vector(5, _NONNEG), [0.0] * 5), "noise_std": (vector(5, _NONNEG), None),
                "delay": (number(0, 10_000, integer=True), 0)},
    "actuators": {"u_max": (vector(3, _POS_INF), [math.inf] * 3), "lag": (vector(3, _NONNEG), [0.0] * 3),
                  "rate_limit": (vector(3, _POS_INF), [math.inf] * 3)},
}
#: Top-level keys besides the tables.
TOP = {"name": (string, "plant"), "description": (string, ""), "control_period": (_POS, 0.005), "dt": (_POS, 1e-3)}
AXES = ("slew", "trolley", "hoist")


@dataclasses.dataclass(frozen=True)
class PlantDescription:
    """A crane as a plant file describes it (SI units, radians).

    params: ``CraneParams`` (m_c the nominal cargo mass, kg; cable bounds, m;
      friction or None).
    u_max: (3,) saturation (τs N·m, Fx N, Fl N), inf: none.
    sensor_resolution: (5,) quantisation steps (rad, m, m, rad, rad), 0: exact.
    sensor_noise_std: (5,) Gaussian σ in the same units, or None.
    delay: measurement delay in whole control periods.
    actuator_lag: (3,) τ per axis, s (0: none).
    rate_limit: (3,) |u̇_applied| per axis (inf: none).
    control_period, dt: s.
    name, description: free text.
    """

    params: CraneParams = dataclasses.field(default_factory=CraneParams)
    u_max: tuple = (math.inf,) * 3
    sensor_resolution: tuple = (0.0,) * 5
    sensor_noise_std: tuple | None = None
    delay: int = 0
    actuator_lag: tuple = (0.0,) * 3
    rate_limit: tuple = (math.inf,) * 3
    control_period: float = 0.005
    dt: float = 1e-3
    name: str = "plant"
    description: str = ""

    @property
    def has_actuator_dynamics(self) -> bool:
        return any(t > 0 for t in self.actuator_lag) or any(math.isfinite(r) for r in self.rate_limit)

    def scenario_kwargs(self) -> dict:
        """Keywords of ``cranejax.scenario`` for this crane (plant, u_max,
        sensors, delay, actuator dynamics); the features that are off are
        left out, so a run is exactly the one without them."""
        kw = {"plant": self.params, "u_max": self.u_max, "sensor_resolution": self.sensor_resolution}
        if self.sensor_noise_std is not None:
            kw["sensor_noise_std"] = self.sensor_noise_std
        if self.delay:
            kw["delay"] = self.delay
        if self.has_actuator_dynamics:
            kw.update(actuator_lag=self.actuator_lag, rate_limit=self.rate_limit)
        return kw

    def to_dict(self) -> dict:
        """The plant-file tables of this description (degrees for the angle
        sensors); ``parse_plant(d.to_dict())`` equals ``d``."""
        p = self.params

        def deg(v):
            return [float(x) * (DEG_PER_RAD if i in _ANGLE_COORDS else 1.0) for i, x in enumerate(v)]

        out = {"name": self.name, "description": self.description, "control_period": float(self.control_period),
               "dt": float(self.dt),
               "mechanics": {"m_t": float(p.m_t), "J": float(p.J), "m_c": float(p.m_c), "g": float(p.g)},
               "cable": {"l_min": float(p.l_min), "l_max": float(p.l_max)},
               "sensors": {"resolution": deg(self.sensor_resolution), "delay": int(self.delay)},
               "actuators": {"u_max": [float(x) for x in self.u_max], "lag": [float(x) for x in self.actuator_lag],
                             "rate_limit": [float(x) for x in self.rate_limit]}}
        if self.sensor_noise_std is not None:
            out["sensors"]["noise_std"] = deg(self.sensor_noise_std)
        if p.friction is not None:
            f = p.friction
            out["friction"] = {a: [float(f.f1[i]), float(f.f2[i]), float(f.f3[i])] for i, a in enumerate(AXES)}
        return out

    def dumps(self) -> str:
        """This description as plant-file TOML text."""
        return dumps_toml(self.to_dict())


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {v!r} as TOML")


def dumps_toml(d: dict) -> str:
    """TOML text of a two-level dict of numbers, strings and lists (a plant file)."""
    lines = [f"{k} = {_toml_value(v)}" for k, v in d.items() if not isinstance(v, dict)]
    for k, v in d.items():
        if isinstance(v, dict):
            lines += ["", f"[{k}]"] + [f"{kk} = {_toml_value(vv)}" for kk, vv in v.items()]
    return "\n".join(lines) + "\n"


def parse_plant(raw, key: str = "") -> PlantDescription:
    """Check a plant file's parsed tables (``raw``: a dict) and return the
    ``PlantDescription``; ``key`` prefixes the dotted keys of error messages
    (e.g. "plant" for the inline ``[plant]`` of a config)."""
    if not isinstance(raw, dict):
        raise ConfigError(f"{key or 'plant'}: must be a table, got {raw!r}")
    prefix = f"{key}." if key else ""
    check_keys(prefix, raw, (*TOP, *SCHEMA), "key")
    top = {k: spec(prefix + k, raw[k]) if k in raw else default for k, (spec, default) in TOP.items()}
    sec = {name: section(prefix + name, raw.get(name, {}), schema) for name, schema in SCHEMA.items()}
    mech, cable, fr, sens, act = (sec[n] for n in ("mechanics", "cable", "friction", "sensors", "actuators"))
    if not cable["l_max"] > cable["l_min"]:
        raise ConfigError(f"{prefix}cable.l_max: must be > cable.l_min = {cable['l_min']} m, got {cable['l_max']}")
    friction = None
    if any(fr[a] is not None for a in AXES):
        rows = [fr[a] if fr[a] is not None else [0.0, 0.0, 0.0] for a in AXES]
        friction = Friction(*[np.array([float(r[j]) for r in rows]) for j in range(3)])
    lag, rate = act["lag"], act["rate_limit"]
    for i, a in enumerate(AXES):
        if math.isfinite(rate[i]) and lag[i] == 0:
            raise ConfigError(f"{prefix}actuators.rate_limit[{i}]: a rate limit on the {a} axis needs "
                              f"actuators.lag[{i}] > 0 s (got 0); use inf for no limit")
        if 0 < lag[i] < top["dt"]:
            raise ConfigError(f"{prefix}actuators.lag[{i}]: must be 0 (none) or >= dt = {top['dt']} s, got {lag[i]}")
    ratio = top["control_period"] / top["dt"]
    if abs(ratio - round(ratio)) > 1e-9 * ratio:
        raise ConfigError(f"{prefix}control_period: must be a whole multiple of dt = {top['dt']} s, "
                          f"got {top['control_period']}")

    def si(v):
        return tuple(float(x) * (RAD_PER_DEG if i in _ANGLE_COORDS else 1.0) for i, x in enumerate(v))

    noise = sens["noise_std"]
    params = CraneParams(m_c=mech["m_c"], m_t=mech["m_t"], J=mech["J"], g=mech["g"], l_min=cable["l_min"],
                         l_max=cable["l_max"], friction=friction)
    return PlantDescription(params=params, u_max=tuple(act["u_max"]), sensor_resolution=si(sens["resolution"]),
                            sensor_noise_std=si(noise) if noise is not None and any(noise) else None,
                            delay=sens["delay"], actuator_lag=tuple(lag), rate_limit=tuple(rate),
                            control_period=top["control_period"], dt=top["dt"], name=top["name"],
                            description=top["description"])


def load_plant(path, flag: str = "--plant") -> PlantDescription:
    """Read and check the plant file ``path`` (TOML; JSON when it ends in
    .json).  Every failure is one ``ConfigError`` line starting with
    ``FLAG PATH:`` (missing file, bad syntax, a bad key with its range)."""
    where = f"{flag} {os.fspath(path)}"
    if os.fspath(path).endswith(".json"):
        try:
            raw = json.loads(read_text(path, flag))
        except json.JSONDecodeError as exc:
            raise ConfigError(f"{where}: not valid JSON ({exc})") from None
    else:
        raw, _ = load_toml(path, flag)
    try:
        return parse_plant(raw)
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from None
    except ValueError as exc:  # a CraneParams / Friction check
        raise ConfigError(f"{where}: {exc}") from None


def resolve_plant(raw, base_dir: str = ".", key: str = "plant") -> PlantDescription:
    """The ``[plant]`` table of a tune or robustness config: ``file = "..."``
    (relative to ``base_dir``, the config's folder) or the plant tables
    inline (not both)."""
    if not isinstance(raw, dict):
        raise ConfigError(f"{key}: must be a table [plant] (file = \"...\" or the plant tables), got {raw!r}")
    if "file" in raw:
        if len(raw) > 1:
            other = next(k for k in raw if k != "file")
            raise ConfigError(f"{key}.{other}: give either {key}.file or the plant tables inline, not both")
        path = string(f"{key}.file", raw["file"])
        full = path if os.path.isabs(path) else os.path.normpath(os.path.join(base_dir, path))
        return load_plant(full, flag=f"{key}.file")
    return parse_plant(raw, key)
