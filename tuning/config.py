"""The ``cranejax tune`` configuration file (TOML): schema, defaults, validation.

Every key is optional except where noted; unknown keys are errors.  A bad
value raises ``ConfigError`` (a ``ValueError``) whose message names the key,
e.g. ``optimizer.learning_rate: must be > 0, got -1`` (the kit of
``cranejax.common.config``).  See
``configs/tune_exp1.toml`` for a fully commented example and docs/tuning.md.

Sections::

  [run]         seed, iterations, progress
  [scenarios]   batch_size, resample, and factor specs in the one scenario
                vocabulary (``cranejax.sim.factors.FACTORS``: m_c, start_*_deg,
                target_*, kick_*, friction, m_t, J, u_max_*, quantization,
                noise); see ``tuning.scenarios``.  Old keys (mass, swing_deg,
                kick_rate, ...) are refused with the name of their replacement.
                plant_from_fit = "FIT/fit.json" draws m_t, J and the friction
                coefficients from a fit's mean and covariance
                (``cranejax.sim.fit_draws``).
  [plant]       file = "PLANT.toml" (relative to the config) or the plant tables
                inline (docs/plant.md): the nominal crane.  Its masses, friction,
                saturation, delay, lag and sensors are the defaults of
                [scenarios]; its g and cable bounds are the laws' and the
                scenarios'; its dt and control_period those of [simulation]
                unless named there (``plant_defaults`` in tuning/scenarios.py)
  [sensors]     theta_s_deg, x_mm, l_mm, swing_deg: the resolutions that
                quantization and noise multiply (as a robustness study's; Table II)
  [simulation]  duration, dt, control_period, continuous, record_every, dtype
  [controller]  law (a tunable ``cranejax.LAWS`` name: "proposed" (default; alias
                "paper"), "swing_feedback", "enhanced_coupling", "scheduled", "friction_swing"),
                estimator, filter_init, mcp0, friction_feedforward (true: the
                paper's identified friction fed forward, ``PAPER_FRICTION``), init_gains ("sane" (default,
                ``SANE_GAINS``), "paper", or a gains or controller JSON file,
                relative to the config file: its gains and those of its other
                parameters that the law has); [controller.gains] inline
                overrides of the gains; [controller.params] initial values of
                the law's other parameters (k_swing, lam, schedule; default 0)
  [gains]       the tuned parameters (every ``PARAMS`` leaf of the law, names
                as in ``tuning.constraints``): free, frozen, transform, floor,
                scale_floor; [gains.lower], [gains.upper]
  [cost]        aggregate, cvar_alpha, failure_penalty, failed, settle_time,
                position_axis_weights, u_limit, cable_margin; [cost.weights]
                (``cost.filter_radius`` and the ``filter_margin`` weight are
                refused: the filter update is exact now)
  [optimizer]   name, learning_rate, schedule, warmup, decay_rate, final_fraction,
                clip_norm, b1, b2, weight_decay, momentum
  [curriculum]  stages = [{from = 0, duration = 6.0, settle_time = 4.0}, ...]
  [evaluation]  n, seed, duration, settle_time (held-out check at the end)
"""

from __future__ import annotations

import copy
import dataclasses
import math
import os

import numpy as np

from cranejax.common.config import (
    REQUIRED,
    ConfigError,
    boolean,
    check_keys,
    choice,
    either,
    load_toml,
    named,
    number,
    section,
    sections,
    string,
    vector,
)
from cranejax.control.options import config_schema
from cranejax.sim.distributions import MAX_SCENARIOS
from cranejax.sim.factors import OLD_NAMES, TABLE_II_RESOLUTION
from cranejax.sim.fit_draws import resolve as resolve_fit

from .constraints import DEFAULT_SCALE_FLOOR, TRANSFORMS, entry_names, expand, flat, free_entries, leaves, unflat
from .costs import AGGREGATES, FAILED_MODES, TERMS
from .figures import RESIDUAL_AFTER
from .scenarios import SCENARIO_FACTORS, TUNING_DEFAULTS, ScenarioDistribution


def check_heldout_duration(duration, key: str) -> None:
    """A held-out run is judged by its residual swing after ``RESIDUAL_AFTER``
    s, so it must last longer than that (``ConfigError`` naming ``key``)."""
    if not duration > RESIDUAL_AFTER:
        raise ConfigError(f"{key}: must be > {RESIDUAL_AFTER:g} s (held-out moves are judged by their residual swing "
                          f"after {RESIDUAL_AFTER:g} s), got {duration:g}")


OPTIMIZERS = ("adam", "adamw", "sgd", "rmsprop", "adabelief")
SCHEDULES = ("constant", "cosine", "exponential", "warmup_cosine")
DTYPES = ("float32", "float64")


_POS = number(0.0, lo_open=True)
_NONNEG = number(0.0)
_UNIT = number(0.0, 1.0)
_COUNT = number(0, integer=True)


def _names(key, v):
    """A list of parameter names (checked against the law in ``_cross_checks``)."""
    return vector(None, string)(key, v) if v != [] else []


def _dotted(v, prefix=""):
    """{name: value} of a table, nested tables joined by dots (TOML reads an
    unquoted ``kp.l = 1`` as {"kp": {"l": 1}})."""
    out = {}
    for k, x in v.items():
        if isinstance(x, dict):
            out.update(_dotted(x, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = x
    return out


def _table(key, v):
    if not isinstance(v, dict):
        raise ConfigError(f"{key}: must be a table of name = value")
    return _dotted(v)


def _entry_values(key, table, controller, value=number(allow_inf=True)) -> dict:
    """{entry: float} of a {name: number or list} table for ``controller``'s
    parameters; a list holds one number per selected entry (a 2-D selection
    such as ``schedule`` may be nested, row by row)."""
    out = {}
    for name, x in table.items():
        entries = named(f"{key}.{name}: ", expand, name, controller)
        n = len(entries)
        if isinstance(x, list) and x and all(isinstance(r, list) for r in x):
            x = [y for r in x for y in r]
        one_or_list = either(value, vector(n, value), what=f"a number or a list of {n} numbers")
        got = one_or_list(f"{key}.{name}", x)
        out.update(zip(entries, got if isinstance(got, list) else [got] * n))
    return out


def _gain_table(key, v):
    """{entry: value} of a table gain = value (or a list of one value per entry), values > 0."""
    from cranejax import build_controller

    return _entry_values(key, _table(key, v), build_controller("proposed"), number(0.0, lo_open=True))


def _law(key, v):
    """A tunable law of ``cranejax.LAWS`` (one that takes gains); "paper" = "proposed"."""
    from cranejax import LAWS

    tunable = sorted(n for n, law in LAWS.items() if "gains" in law.options)
    v = "proposed" if v == "paper" else v
    if v not in tunable:
        why = f" (the {v!r} law has no tunable gains)" if v in LAWS else ""
        raise ConfigError(f"{key}: must be one of {tunable} (or \"paper\" for \"proposed\"){why}, got {v!r}")
    return v


#: The default start ("sane"): the paper's gains fail on the frictionless plant
#: (swing to 90° within 1–7 s), so tuning starts from a stable hand-made point:
#: light virtual masses with real virtual damping (each filter acts as a
#: damper on its axis), a stiffer hoist, k_m1 putting m̂_cp(l_d) = 1.75 kg.
SANE_GAINS = dict(kp=[35.0, 86.0, 400.0], kv1=[200.0, 300.0, 1000.0], kv2=[5.0, 5.0, 5.0], phi=[25.0, 40.0, 30.0],
                  mv=[0.1, 0.1, 0.1], km1=1.12, km2=0.15, kl=0.01)


def _init_gains(key, v):
    if not isinstance(v, str) or not v:
        raise ConfigError(f"{key}: must be \"sane\", \"paper\" or the path of a gains JSON file, got {v!r}")
    return v


def _weights(key, v):
    if not isinstance(v, dict):
        raise ConfigError(f"{key}: must be a table of term = weight")
    check_keys(f"{key}.", v, TERMS, "cost term")
    return {name: _NONNEG(f"{key}.{name}", w) for name, w in v.items()}


_STAGE = {"from": (_COUNT, REQUIRED), "duration": (_POS, None), "settle_time": (_NONNEG, None)}


def _stages(key, v):
    if not isinstance(v, list) or not v:
        raise ConfigError(f"{key}: must be a non-empty list of tables {{from = N, duration = S, settle_time = S}}")
    out = [{k: x for k, x in section(f"{key}[{i}]", st, _STAGE).items() if x is not None} for i, st in enumerate(v)]
    if out[0]["from"] != 0:
        raise ConfigError(f"{key}[0].from: the first stage must start at iteration 0, got {out[0]['from']}")
    for i in range(1, len(out)):
        if out[i]["from"] <= out[i - 1]["from"]:
            raise ConfigError(f"{key}[{i}].from: stages must start at increasing iterations")
    return out


INF = math.inf
SCHEMA = {
    "run": {
        "seed": (_COUNT, 0),
        "iterations": (number(1, integer=True), 100),
        "progress": (boolean, True),
    },
    "scenarios": {
        "batch_size": (number(1, MAX_SCENARIOS, integer=True), 32),
        "resample": (boolean, False),
        # plants drawn from a cranejax fit's mean and covariance: its fit.json (relative to the config), resolved by
        # validate into the numbers themselves (cranejax.sim.fit_draws)
        "plant_from_fit": (lambda key, v: v, None),
        # factor specs in the scenario vocabulary, checked by scenario_distribution (None: the default)
        **{name: (lambda key, v: v, copy.deepcopy(TUNING_DEFAULTS.get(name))) for name in SCENARIO_FACTORS},
    },
    # the resolutions that [scenarios] quantization and noise multiply, as a robustness study's [sensors]
    "sensors": {k: (number(0.0), v) for k, v in TABLE_II_RESOLUTION.items()},
    "simulation": {
        "duration": (_POS, 12.0),
        "dt": (_POS, 1e-3),
        "control_period": (_POS, 5e-3),
        "continuous": (boolean, False),
        "record_every": (_POS, 0.05),
        "dtype": (choice(*DTYPES), "float32"),
    },
    "controller": {
        "law": (_law, "proposed"),
        **config_schema(boolean),
        "init_gains": (_init_gains, "sane"),
        "gains": (_gain_table, {}),
        "params": (_table, {}),
    },
    "gains": {
        "free": (_names, None),
        "frozen": (_names, []),
        "transform": (choice(*TRANSFORMS), "exp"),
        "floor": (_POS, 1e-4),
        "scale_floor": (_POS, DEFAULT_SCALE_FLOOR),
        "lower": (_table, {}),
        "upper": (_table, {}),
    },
    "cost": {
        "aggregate": (choice(*AGGREGATES), "mean"),
        "cvar_alpha": (number(0.0, 1.0, lo_open=True), 0.2),
        "failure_penalty": (_NONNEG, 100.0),
        "failed": (choice(*FAILED_MODES), "penalize"),
        "settle_time": (_NONNEG, 8.0),
        "position_axis_weights": (vector(3, _NONNEG), [1.0, 1.0, 1.0]),
        "u_limit": (vector(3, number(0.0, allow_inf=True)), [60.0, 60.0, 80.0]),
        "cable_margin": (_NONNEG, 0.05),
        "weights": (_weights, {}),
    },
    "optimizer": {
        "name": (choice(*OPTIMIZERS), "adam"),
        "learning_rate": (_POS, 0.03),
        "schedule": (choice(*SCHEDULES), "constant"),
        "warmup": (_COUNT, 0),
        "decay_rate": (number(0.0, 1.0, lo_open=True), 0.1),
        "final_fraction": (_UNIT, 0.1),
        "clip_norm": (_NONNEG, 1.0),
        "b1": (_UNIT, 0.9),
        "b2": (_UNIT, 0.999),
        "weight_decay": (_NONNEG, 0.0),
        "momentum": (_UNIT, 0.0),
    },
    "curriculum": {
        "stages": (_stages, None),
    },
    "evaluation": {
        "n": (number(0, MAX_SCENARIOS, integer=True), 0),
        "seed": (_COUNT, 1_000_003),
        "duration": (_POS, 30.0),
        "settle_time": (_NONNEG, 10.0),
    },
}


def defaults() -> dict:
    """The full default configuration (a nested dict)."""
    return {sec: {k: copy.deepcopy(d) for k, (_, d) in keys.items()} for sec, keys in SCHEMA.items()}


def validate(raw: dict, base_dir: str = ".") -> dict:
    """Check a parsed TOML dict against the schema, fill defaults, resolve the
    init_gains path against ``base_dir``, and check cross-key consistency.
    Returns the resolved config.  Raises ConfigError naming the key."""
    _refuse_removed(raw)
    cfg = sections(raw, SCHEMA, extra=("plant",), renamed={"scenarios": OLD_NAMES})
    cfg["plant"] = None
    if "plant" in raw:
        from cranejax.plant.description import resolve_plant

        desc = resolve_plant(raw["plant"], base_dir)
        cfg["plant"] = desc.to_dict()  # the resolved tables: a stored config.json needs no file
        given = raw.get("simulation", {})
        given = given if isinstance(given, dict) else {}
        for key in ("dt", "control_period"):  # the plant file's times, unless [simulation] names them
            if key not in given:
                cfg["simulation"][key] = getattr(desc, key)
        if "record_every" not in given:  # the multiple of the control period nearest the default
            ts = cfg["simulation"]["control_period"]
            cfg["simulation"]["record_every"] = ts * max(1, round(SCHEMA["simulation"]["record_every"][1] / ts))
        if "sensors" not in raw:
            cfg["sensors"] = None  # quantization and noise multiply the plant file's resolutions
    if cfg["scenarios"]["plant_from_fit"] is not None:
        cfg["scenarios"]["plant_from_fit"] = resolve_fit("scenarios.plant_from_fit", cfg["scenarios"]["plant_from_fit"],
                                                         base_dir)
    _cross_checks(cfg, base_dir)
    return cfg


def plant(cfg):
    """The ``PlantDescription`` of ``[plant]``, or None (the paper's rig)."""
    if cfg.get("plant") is None:
        return None
    from cranejax.plant.description import parse_plant

    return parse_plant(cfg["plant"], "plant")


def controller_bounds(cfg) -> dict:
    """The nominal crane's g and cable bounds, for the laws that use them
    (empty without ``[plant]``: the laws' defaults, the paper's rig)."""
    d = plant(cfg)
    return {} if d is None else {"l_min": d.params.l_min, "l_max": d.params.l_max, "g": d.params.g}


#: Keys that no longer exist, and why.
REMOVED = {
    ("cost", "filter_radius"): "the controller's filter is now advanced by its exact zero-order-hold update, "
                               "stable at any Ts·|λ|, so there is no step-size limit to keep away from; delete the key",
    ("cost", "weights", "filter_margin"): "the term kept the former RK4 filter update below Ts·|λ| ≈ 2.6; the update "
                                          "is exact now (any Ts·|λ|); delete the key",
}


def _refuse_removed(raw):
    for path, why in REMOVED.items():
        t = raw
        for k in path[:-1]:
            t = t.get(k) if isinstance(t, dict) else None
        if isinstance(t, dict) and path[-1] in t:
            raise ConfigError(f"{'.'.join(path)}: removed: {why}")


def _cross_checks(cfg, base_dir):
    sim = cfg["simulation"]
    if sim["dtype"] == "float64":
        import jax

        if not jax.config.jax_enable_x64:
            jax.config.update("jax_enable_x64", True)
    ig = cfg["controller"]["init_gains"]
    if ig not in ("paper", "sane"):
        path = ig if os.path.isabs(ig) else os.path.normpath(os.path.join(base_dir, ig))
        if not os.path.isfile(path):
            raise ConfigError(f"controller.init_gains: no such gains file {path!r}")
        cfg["controller"]["init_gains"] = path
    batch = cfg["scenarios"]["batch_size"]
    time_settings(cfg).check_memory(batch=batch, dtype=cfg["simulation"]["dtype"])
    for i, st in enumerate(cfg["curriculum"]["stages"] or ()):
        time_settings(cfg, st.get("duration"), f"curriculum.stages[{i}].duration").check_memory(
            batch=batch, dtype=cfg["simulation"]["dtype"])
    if cfg["evaluation"]["n"]:
        ev = time_settings(cfg, cfg["evaluation"]["duration"], "evaluation.duration", record_every=None)
        ev.check_memory(batch=cfg["evaluation"]["n"], dtype=cfg["simulation"]["dtype"])
    # build what the run will build, so that a bad value fails here with its section's name
    named("scenarios: ", scenario_distribution, cfg)
    ctrl = named("controller: ", controller, cfg)
    g = cfg["gains"]
    for key in ("free", "frozen"):
        for x in g[key] or ():
            named(f"gains.{key}: ", expand, x, ctrl)
    for key in ("lower", "upper"):
        _entry_values(f"gains.{key}", g[key], ctrl)
    if not free_entries(g["free"], g["frozen"], ctrl):
        raise ConfigError(f"gains.{'frozen' if g['frozen'] else 'free'}: leaves no gain entry to tune (free = "
                          f"{g['free'] or 'all'}, frozen = {g['frozen']}); free at least one")
    named("gains: ", param_space, cfg)
    named("cost: ", build_objective, cfg)


def time_settings(cfg, duration=None, duration_key="simulation.duration", **changes):
    """The validated ``cranejax.TimeSettings`` of ``[simulation]`` (errors name
    the keys); ``duration`` (named ``duration_key``) and ``changes`` (e.g.
    ``record_every=None``: the simulator's default rule) override it."""
    from cranejax import TimeSettings

    sim = cfg["simulation"]
    fields = dict(dt=sim["dt"], control_period=sim["control_period"], continuous=sim["continuous"],
                  duration=sim["duration"] if duration is None else duration, record_every=sim["record_every"])
    return TimeSettings(**{**fields, **changes}, names=TimeSettings.key_names("simulation.", duration=duration_key))


def load(path: str) -> tuple[dict, str]:
    """(resolved config, raw TOML text) of the file at ``path``; every
    ConfigError names the file."""
    raw, text = load_toml(path)  # its errors start with "--config PATH:"
    try:
        return validate(raw, os.path.dirname(os.path.abspath(path))), text
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None


# ------------------------------------------------------------ builders
def scenario_distribution(cfg):
    """The ``ScenarioDistribution`` of [scenarios], its control period from [simulation]."""
    s, sim = cfg["scenarios"], cfg["simulation"]
    check_keys("scenarios.", s, SCHEMA["scenarios"], renamed=OLD_NAMES)  # also a stored config.json on --resume
    specs = {n: v for n, v in s.items() if n in SCENARIO_FACTORS and v is not None}
    return ScenarioDistribution(control_period=0.0 if sim["continuous"] else sim["control_period"],
                                sensor_base=cfg.get("sensors"), plant=plant(cfg),
                                plant_from_fit=s.get("plant_from_fit"), **specs)


def _start_file(cfg):
    """The controller of ``controller.init_gains`` when it is a file (else None)."""
    import cranejax

    ig = cfg["controller"]["init_gains"]
    return None if ig in ("paper", "sane") else cranejax.load_controller(ig)


def controller(cfg, gains=None):
    """The start controller: ``[controller]`` law and options
    (``cranejax.build_controller``), its gains from ``init_gains`` and
    ``[controller.gains]``, its other parameters from an ``init_gains``
    controller file (those the law has; of the same law, also the options
    that ``[controller]`` has no key for, e.g. ``dither_periods``) and
    ``[controller.params]`` (the rest: the law's defaults, 0).  ``gains``: use these gains instead."""
    import cranejax

    c = cfg["controller"]
    start = _start_file(cfg)
    template = cranejax.build_controller(c["law"])
    params = {name: getattr(template, name) for name, _, _ in leaves(template)}
    if start is not None:
        if not isinstance(getattr(start, "gains", None), cranejax.Gains):
            raise ConfigError(f"controller.init_gains: {c['init_gains']} holds a {type(start).__name__}, which has no "
                              "gains; give a gains file or a controller file of an adaptive law")
        params.update({n: getattr(start, n) for n in params
                       if hasattr(start, n) and np.shape(getattr(start, n)) == np.shape(params[n])})
    elif c["init_gains"] == "paper":
        params["gains"] = cranejax.PAPER_GAINS
    else:
        params["gains"] = cranejax.Gains.from_dict(SANE_GAINS)
    params.update(controller_bounds(cfg))
    ctrl = cranejax.build_controller(c["law"], estimator=c["estimator"], filter_init=c["filter_init"],
                                     mcp0=c["mcp0"], friction_feedforward=c["friction_feedforward"], **params)
    if type(start) is type(ctrl):  # a start file of the same law: the options [controller] and [plant] do not set
        fixed = set(type(ctrl).PARAMS) | set(c) | {"g", "l_min", "l_max"}  # the bounds: the plant's or the law's
        carried = {f.name: getattr(start, f.name) for f in dataclasses.fields(ctrl) if f.name not in fixed}
        ctrl = ctrl.replace(**carried) if carried else ctrl
    gain_names = set(entry_names(cranejax.build_controller("proposed")))
    for name in c["params"]:
        if set(named(f"controller.params.{name}: ", expand, name, ctrl)) & gain_names:
            raise ConfigError(f"controller.params.{name}: a gain; set gains in [controller.gains]")
    overrides = {**_entry_values("controller.gains", c["gains"], ctrl),
                 **_entry_values("controller.params", c["params"], ctrl, number())}
    if overrides:
        names, vec = entry_names(ctrl), flat(ctrl)
        for e, v in overrides.items():
            vec[names.index(e)] = v
        ctrl = ctrl.replace(**unflat(vec, ctrl))
    return ctrl if gains is None else ctrl.replace(gains=gains)


def initial_gains(cfg):
    """The start controller's gains (``controller(cfg).gains``)."""
    return controller(cfg).gains


def param_space(cfg):
    """The ``ParamSpace`` of ``[gains]`` around the start controller."""
    from .constraints import ParamSpace

    g = cfg["gains"]
    ctrl = controller(cfg)
    return ParamSpace(base=ctrl, free=g["free"], frozen=g["frozen"], transform=g["transform"], floor=g["floor"],
                      scale_floor=g["scale_floor"], lower=_entry_values("gains.lower", g["lower"], ctrl),
                      upper=_entry_values("gains.upper", g["upper"], ctrl))


def build_objective(cfg, duration=None, settle_time=None):
    from .costs import CostSettings, Objective

    sim, c = cfg["simulation"], cfg["cost"]
    settings = CostSettings(
        settle_time=c["settle_time"] if settle_time is None else settle_time,
        position_axis_weights=tuple(c["position_axis_weights"]), u_limit=tuple(c["u_limit"]),
        cable_margin=c["cable_margin"],
    )
    return Objective(
        weights=dict(c["weights"]), settings=settings, aggregate=c["aggregate"], cvar_alpha=c["cvar_alpha"],
        failure_penalty=c["failure_penalty"], failed=c["failed"],
        duration=sim["duration"] if duration is None else duration, dt=sim["dt"],
        control_period=sim["control_period"], continuous=sim["continuous"], record_every=sim["record_every"],
        dtype=sim["dtype"], max_delay=scenario_distribution(cfg).max_delay,
    )


def stage_at(cfg, iteration: int) -> tuple[int, dict]:
    """(stage index, {duration, settle_time}) in force at ``iteration``."""
    stages = cfg["curriculum"]["stages"] or [{"from": 0}]
    idx = 0
    for i, st in enumerate(stages):
        if iteration >= st["from"]:
            idx = i
    st = stages[idx]
    return idx, {"duration": st.get("duration", cfg["simulation"]["duration"]),
                 "settle_time": st.get("settle_time", cfg["cost"]["settle_time"])}
