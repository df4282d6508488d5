"""Is a run inside what a controller file was tuned for?

A controller file's ``tuned_for`` record (``cranejax.control.files``) holds
the plant and the scenario envelope of its tuning, in the factor vocabulary
of ``cranejax robustness`` (``m_c`` kg, ``start_l`` m, ``target_theta_s_deg``
deg, ``friction`` bool, ``quantization`` and ``noise`` × Table II,
``control_period`` s, ...): a [low, high] range, a fixed number, a boolean,
or null (none / no limit).  ``run_factors`` describes one simulated scenario in
the same words and ``outside`` lists, in words, where it leaves the
envelope; ``warning`` is the one line ``cranejax simulate`` prints.

Compared: every numeric factor the record holds and the run has (a fixed
value counts as the range [v, v], with a relative slack of 1e-6 for unit
round trips), the friction flag both ways, each axis's Coulomb level f₁
against the tuned plant's (``plant.friction_f1``, per axis) × the
``friction_scale`` range × that axis's ``AXIS_f1_scale`` range (a law that compensates friction can run away on a
crane with much less of it), and the sensors one way (quantisation or noise
on where the tuning had none; ideal sensors are never outside).
"""

from __future__ import annotations

import math

import numpy as np

from ..common.units import DEG_PER_RAD
from ..plant.description import AXES

#: Relative slack of a range check (degrees ↔ radians round trips).
SLACK = 1e-6
#: Factors whose value is "how much of the Table II sensor": compared as on/off.
SENSOR_FACTORS = {"quantization": "sensor quantisation", "noise": "sensor noise"}


def run_factors(scenario, control_period: float | None = None) -> dict:
    """One (unbatched) ``Scenario`` as factor values: masses, inertia, start
    and target (angles in deg), friction (bool), quantization and noise (on:
    1.0, off: 0.0), control_period (s; None for continuous control)."""
    p = scenario.plant
    q0, tg = np.asarray(scenario.q0, float), np.asarray(scenario.target, float)
    out = {"m_c": float(np.asarray(p.m_c)), "m_t": float(np.asarray(p.m_t)), "J": float(np.asarray(p.J)),
           "start_theta_s_deg": q0[0] * DEG_PER_RAD, "start_x": q0[1], "start_l": q0[2],
           "start_theta1_deg": q0[3] * DEG_PER_RAD, "start_theta2_deg": q0[4] * DEG_PER_RAD,
           "target_theta_s_deg": tg[0] * DEG_PER_RAD, "target_x": tg[1], "target_l": tg[2],
           "friction": p.friction is not None,
           "friction_f1": None if p.friction is None else dict(zip(AXES, map(float, np.asarray(p.friction.f1)))),
           "quantization": float(np.any(np.asarray(scenario.sensor_resolution) > 0)),
           "noise": float(scenario.sensor_noise_std is not None and np.any(np.asarray(scenario.sensor_noise_std) > 0))}
    if control_period is not None:
        out["control_period"] = float(control_period)
    return {k: v if isinstance(v, (bool, dict)) or v is None else float(v) for k, v in out.items()}


def _range(v):
    if isinstance(v, list) and len(v) == 2:
        return float(v[0]), float(v[1])
    return float(v), float(v)


def _fmt(x) -> str:
    return f"{x:.4g}"


def outside(record: dict | None, run: dict) -> list:
    """Where ``run`` (``run_factors``) leaves ``record``'s envelope, one short
    phrase each (empty: inside, or no record)."""
    if not record:
        return []
    env = dict(record.get("envelope") or {})
    env.setdefault("friction", (record.get("plant") or {}).get("friction"))
    out = []
    tuned_f, run_f = env.get("friction"), run.get("friction")
    if isinstance(tuned_f, bool) and isinstance(run_f, bool) and tuned_f != run_f:
        out.append("friction on (tuned without it)" if run_f else "friction off (tuned with it)")
    out += _friction_levels(record, env, run)
    for name, value in run.items():
        tuned = env.get(name)
        if name == "friction" or tuned is None or isinstance(tuned, (bool, str)) or not isinstance(value, float):
            continue
        if name in SENSOR_FACTORS:
            if value > 0 and _range(tuned)[1] == 0:
                out.append(f"{SENSOR_FACTORS[name]} on (tuned without it)")
            continue
        lo, hi = _range(tuned)
        tol = SLACK * max(1.0, abs(lo), abs(hi))
        if not (lo - tol <= value <= hi + tol) and math.isfinite(value):
            where = f"[{_fmt(lo)}, {_fmt(hi)}]" if lo != hi else _fmt(lo)
            out.append(f"{name} {_fmt(value)} outside {where}")
    return out


def _friction_levels(record: dict, env: dict, run: dict) -> list:
    """Each axis whose Coulomb level f₁ is outside the tuned plant's f₁ ×
    ``friction_scale`` (the record's ``plant.friction_f1``; records without
    it are not judged on the level)."""
    nominal, levels = (record.get("plant") or {}).get("friction_f1"), run.get("friction_f1")
    if not isinstance(nominal, dict) or not isinstance(levels, dict) or env.get("friction") is False:
        return []
    scale = _range(env.get("friction_scale") if env.get("friction_scale") is not None else 1.0)
    out = []
    for axis in AXES:
        n, v = nominal.get(axis), levels.get(axis)
        if not isinstance(n, (int, float)) or n <= 0 or v is None:
            continue
        own = env.get(f"{axis}_f1_scale")  # the axis's own factor (records before it: 1)
        own = _range(own) if own is not None else (1.0, 1.0)
        lo, hi = scale[0] * own[0], scale[1] * own[1]
        ratio = v / n
        if not (lo * (1 - SLACK) <= ratio <= hi * (1 + SLACK)):
            where = f"{_fmt(lo)}–{_fmt(hi)}×" if lo != hi else f"{_fmt(lo)}×"
            out.append(f"{axis} friction {_fmt(ratio)}× the tuned plant's (tuned for {where})")
    return out


def warning(record: dict | None, run: dict, source: str) -> str | None:
    """The one-line warning for a run outside ``record`` (None: inside or no record)."""
    parts = outside(record, run)
    if not parts:
        return None
    return f"warning: this run is outside what {source} was tuned for: {'; '.join(parts)}"
