"""The ``tuned_for`` record a tuning run writes into its controller files:
the plant and the scenario envelope of its training distribution
(``cranejax.control.files``; ``cranejax simulate`` warns outside it).

Every factor of the scenario vocabulary is recorded: a named one as its
distribution's range (value: the number or boolean; uniform, loguniform,
choice: [min, max]; normal: its clip, or mean ± 4σ; drawn from a fit: mean ±
4 SE), every other one as the vocabulary's default.  Non-finite values (no kick, no saturation) are null.
"""

from __future__ import annotations

import math

import cranejax
from cranejax.plant.description import AXES
from cranejax.sim.factors import FACTORS, scaled_friction

from . import config as cfgmod

#: σ multiple taken as the range of an unclipped normal distribution.
NORMAL_SIGMAS = 4.0


def _clean(v):
    if isinstance(v, bool):
        return v
    v = float(v)
    return v if math.isfinite(v) else None


def _range(d):
    """A factor distribution's recorded value: a number, a boolean or [low, high]."""
    if d.kind == "value":
        return _clean(d.args[0])
    if d.kind == "normal":
        lo, hi = d.clip if d.clip is not None else (d.args[0] - NORMAL_SIGMAS * d.args[1],
                                                    d.args[0] + NORMAL_SIGMAS * d.args[1])
    elif all(isinstance(a, bool) for a in d.args):
        return _clean(d.args[0]) if len(set(d.args)) == 1 else None
    else:
        lo, hi = min(d.args), max(d.args)
    lo, hi = _clean(lo), _clean(hi)
    return [lo, hi] if lo is not None and hi is not None else None


def tuned_for_record(cfg: dict, source: str | None = None) -> dict:
    """The record of a resolved tuning config ``cfg`` (``tuning.config``)."""
    dist = cfgmod.scenario_distribution(cfg)
    envelope = {}
    for name, factor in FACTORS.items():
        d = dist.factors.get(name)
        envelope[name] = _range(d) if d is not None else _clean(factor.default)
    if dist.fit is not None:  # plants drawn from a fit: mean ± RANGE_SIGMAS SE within its bounds
        envelope.update(dist.fit.ranges())
    sim = cfg["simulation"]
    envelope["control_period"] = None if sim["continuous"] else float(sim["control_period"])
    desc = cfgmod.plant(cfg)
    plant = cranejax.CraneParams() if desc is None else desc.params
    record = {"plant": {"m_t": envelope.get("m_t"), "J": envelope.get("J"), "g": float(plant.g),
                        "l_min": float(plant.l_min), "l_max": float(plant.l_max), "friction": dist.friction},
              "envelope": envelope}
    if dist.friction:  # the nominal Coulomb levels that friction_scale multiplies (the paper's without a plant file)
        fr = scaled_friction(1.0, plant.friction)
        record["plant"]["friction_f1"] = {a: float(v) for a, v in zip(AXES, fr.f1)}
    if dist.fit is not None:
        record["plant"]["from_fit"] = dist.fit.file
    if source:
        record["source"] = source
    return record
