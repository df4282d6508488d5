"""The ``cranejax tune`` configuration file (TOML): schema, defaults, validation.

Every key is optional except where noted; unknown keys are errors.  A bad
value raises ``ConfigError`` (a ``ValueError``) whose message names the key,
e.g. ``optimizer.learning_rate: must be a number > 0, got -1``.  See
``configs/tune_exp1.toml`` for a fully commented example and docs/tuning.md.

Sections::

  [run]         seed, iterations, progress, checkpoint_every
  [scenarios]   batch_size, resample, and every ScenarioDistribution field
                (mass, mass_sampling, swing_deg, start_*, target_*, kick_*,
                friction, m_t, J, u_max, sensor_resolution, sensor_noise_std)
  [simulation]  duration, dt, control_period, continuous, record_every, dtype
  [controller]  estimator, filter_init, mcp0, init_gains ("sane" (default,
                ``SANE_GAINS``), "paper" or a gains JSON path, relative to the
                config file); [controller.gains] inline overrides of them
  [gains]       free, frozen, transform, floor; [gains.lower], [gains.upper]
  [cost]        aggregate, cvar_alpha, failure_penalty, failed, settle_time,
                position_axis_weights, u_limit, cable_margin, filter_radius;
                [cost.weights]
  [optimizer]   name, learning_rate, schedule, warmup, decay_rate, final_fraction,
                clip_norm, b1, b2, weight_decay, momentum
  [curriculum]  stages = [{from = 0, duration = 6.0, settle_time = 4.0}, ...]
  [evaluation]  n, seed, duration, settle_time (held-out check at the end)
"""

from __future__ import annotations

import copy
import math
import os
import tomllib

from cranejax.common.config import ConfigError  # a ValueError; the message starts with the dotted key

from .constraints import TRANSFORMS, expand
from .costs import AGGREGATES, FAILED_MODES, TERMS

OPTIMIZERS = ("adam", "adamw", "sgd", "rmsprop", "adabelief")
SCHEDULES = ("constant", "cosine", "exponential", "warmup_cosine")
DTYPES = ("float32", "float64")


# ----------------------------------------------------------------- checkers
def _num(lo=None, hi=None, lo_open=False, integer=False, allow_inf=False):
    def check(key, v):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or (integer and not isinstance(v, int)):
            raise ConfigError(f"{key}: must be {'an integer' if integer else 'a number'}, got {v!r}")
        if math.isnan(v) or (math.isinf(v) and not allow_inf):
            raise ConfigError(f"{key}: must be finite, got {v!r}")
        if lo is not None and (v < lo or (lo_open and v == lo)):
            raise ConfigError(f"{key}: must be {'>' if lo_open else '>='} {lo}, got {v!r}")
        if hi is not None and v > hi:
            raise ConfigError(f"{key}: must be <= {hi}, got {v!r}")
        return int(v) if integer else float(v)

    return check


def _bool(key, v):
    if not isinstance(v, bool):
        raise ConfigError(f"{key}: must be true or false, got {v!r}")
    return v


def _choice(options):
    def check(key, v):
        if v not in options:
            raise ConfigError(f"{key}: must be one of {list(options)}, got {v!r}")
        return v

    return check


def _range(lo=None, lo_open=False):
    """A number or a pair [lo, hi]."""
    num = _num(lo, lo_open=lo_open)

    def check(key, v):
        if isinstance(v, list):
            if len(v) != 2:
                raise ConfigError(f"{key}: must be a number or a pair [lo, hi], got {v!r}")
            a, b = num(key, v[0]), num(key, v[1])
            if a > b:
                raise ConfigError(f"{key}: lower end {a} exceeds upper end {b}")
            return [a, b]
        return num(key, v)

    return check


def _vector(n, lo=None, allow_inf=False):
    num = _num(lo, allow_inf=allow_inf)

    def check(key, v):
        if not isinstance(v, list) or len(v) != n:
            raise ConfigError(f"{key}: must be a list of {n} numbers, got {v!r}")
        return [num(f"{key}[{i}]", x) for i, x in enumerate(v)]

    return check


def _string(key, v):
    if not isinstance(v, str):
        raise ConfigError(f"{key}: must be a string, got {v!r}")
    return v


def _gain_names(key, v):
    if not isinstance(v, list) or not all(isinstance(x, str) for x in v):
        raise ConfigError(f"{key}: must be a list of gain names like [\"kp\", \"phi[1]\", \"km1\"], got {v!r}")
    for x in v:
        try:
            expand(x)
        except ValueError as exc:
            raise ConfigError(f"{key}: {exc}") from None
    return v


def _gain_table(positive=True):
    def check(key, v):
        if not isinstance(v, dict):
            raise ConfigError(f"{key}: must be a table of gain = value")
        out = {}
        for name, value in v.items():
            k = f"{key}.{name}"
            try:
                entries = expand(name)
            except ValueError as exc:
                raise ConfigError(f"{k}: {exc}") from None
            if isinstance(value, list):
                if len(value) != len(entries):
                    raise ConfigError(f"{k}: must be a number or a list of {len(entries)} numbers, got {value!r}")
                out[name] = [_num(0.0, lo_open=positive, allow_inf=True)(f"{k}[{i}]", x) for i, x in enumerate(value)]
            else:
                out[name] = _num(0.0, lo_open=positive, allow_inf=True)(k, value)
        return out

    return check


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
    out = {}
    for name, w in v.items():
        if name not in TERMS:
            raise ConfigError(f"{key}.{name}: unknown cost term; allowed: {list(TERMS)}")
        out[name] = _num(0.0)(f"{key}.{name}", w)
    return out


def _stages(key, v):
    if not isinstance(v, list) or not v:
        raise ConfigError(f"{key}: must be a non-empty list of tables {{from = N, duration = S, settle_time = S}}")
    out = []
    for i, st in enumerate(v):
        k = f"{key}[{i}]"
        if not isinstance(st, dict):
            raise ConfigError(f"{k}: must be a table {{from = N, duration = S, settle_time = S}}")
        unknown = sorted(set(st) - {"from", "duration", "settle_time"})
        if unknown:
            raise ConfigError(f"{k}.{unknown[0]}: unknown key; allowed: from, duration, settle_time")
        if "from" not in st:
            raise ConfigError(f"{k}.from: missing (the first iteration of this stage)")
        s = {"from": _num(0, integer=True)(f"{k}.from", st["from"])}
        if "duration" in st:
            s["duration"] = _num(0.0, lo_open=True)(f"{k}.duration", st["duration"])
        if "settle_time" in st:
            s["settle_time"] = _num(0.0)(f"{k}.settle_time", st["settle_time"])
        out.append(s)
    if out[0]["from"] != 0:
        raise ConfigError(f"{key}[0].from: the first stage must start at iteration 0, got {out[0]['from']}")
    for i in range(1, len(out)):
        if out[i]["from"] <= out[i - 1]["from"]:
            raise ConfigError(f"{key}[{i}].from: stages must start at increasing iterations")
    return out


INF = math.inf
SCHEMA = {
    "run": {
        "seed": (_num(0, integer=True), 0),
        "iterations": (_num(1, integer=True), 100),
        "progress": (_bool, True),
    },
    "scenarios": {
        "batch_size": (_num(1, integer=True), 32),
        "resample": (_bool, False),
        "mass": (_range(0.0, lo_open=True), [0.5, 3.0]),
        "mass_sampling": (_choice(("uniform", "log")), "uniform"),
        "swing_deg": (_range(), 15.0),
        "start_slew_deg": (_range(), 0.0),
        "start_x": (_range(), 0.0),
        "start_l": (_range(0.0, lo_open=True), 0.3),
        "target_slew_deg": (_range(), 45.0),
        "target_x": (_range(), 0.5),
        "target_l": (_range(0.0, lo_open=True), 0.5),
        "kick_probability": (_num(0.0, 1.0), 0.0),
        "kick_time": (_range(0.0), 8.0),
        "kick_rate": (_range(0.0), 0.4),
        "friction": (_bool, False),
        "m_t": (_range(0.0, lo_open=True), 8.0),
        "J": (_range(0.0, lo_open=True), 6.8),
        "u_max": (_vector(3, 0.0, allow_inf=True), [INF, INF, INF]),
        "sensor_resolution": (_vector(5, 0.0), [0.0] * 5),
        "sensor_noise_std": (_vector(5, 0.0), None),
    },
    "simulation": {
        "duration": (_num(0.0, lo_open=True), 12.0),
        "dt": (_num(0.0, lo_open=True), 1e-3),
        "control_period": (_num(0.0, lo_open=True), 5e-3),
        "continuous": (_bool, False),
        "record_every": (_num(0.0, lo_open=True), 0.05),
        "dtype": (_choice(DTYPES), "float32"),
    },
    "controller": {
        "estimator": (_choice(("paper", "integral")), "paper"),
        "filter_init": (_choice(("paper", "plant")), "paper"),
        "mcp0": (_num(), 0.0),
        "init_gains": (_init_gains, "sane"),
        "gains": (_gain_table(), {}),
    },
    "gains": {
        "free": (_gain_names, None),
        "frozen": (_gain_names, []),
        "transform": (_choice(TRANSFORMS), "exp"),
        "floor": (_num(0.0, lo_open=True), 1e-4),
        "lower": (_gain_table(), {}),
        "upper": (_gain_table(), {}),
    },
    "cost": {
        "aggregate": (_choice(AGGREGATES), "mean"),
        "cvar_alpha": (_num(0.0, 1.0, lo_open=True), 0.2),
        "failure_penalty": (_num(0.0), 100.0),
        "failed": (_choice(FAILED_MODES), "penalize"),
        "settle_time": (_num(0.0), 8.0),
        "position_axis_weights": (_vector(3, 0.0), [1.0, 1.0, 1.0]),
        "u_limit": (_vector(3, 0.0, allow_inf=True), [60.0, 60.0, 80.0]),
        "cable_margin": (_num(0.0), 0.05),
        "filter_radius": (_num(0.0, lo_open=True), 2.0),
        "weights": (_weights, {}),
    },
    "optimizer": {
        "name": (_choice(OPTIMIZERS), "adam"),
        "learning_rate": (_num(0.0, lo_open=True), 0.03),
        "schedule": (_choice(SCHEDULES), "constant"),
        "warmup": (_num(0, integer=True), 0),
        "decay_rate": (_num(0.0, 1.0, lo_open=True), 0.1),
        "final_fraction": (_num(0.0, 1.0), 0.1),
        "clip_norm": (_num(0.0), 1.0),
        "b1": (_num(0.0, 1.0), 0.9),
        "b2": (_num(0.0, 1.0), 0.999),
        "weight_decay": (_num(0.0), 0.0),
        "momentum": (_num(0.0, 1.0), 0.0),
    },
    "curriculum": {
        "stages": (_stages, None),
    },
    "evaluation": {
        "n": (_num(0, integer=True), 0),
        "seed": (_num(0, integer=True), 1_000_003),
        "duration": (_num(0.0, lo_open=True), 30.0),
        "settle_time": (_num(0.0), 10.0),
    },
}


def defaults() -> dict:
    """The full default configuration (a nested dict)."""
    return {sec: {k: copy.deepcopy(d) for k, (_, d) in keys.items()} for sec, keys in SCHEMA.items()}


def validate(raw: dict, base_dir: str = ".") -> dict:
    """Check a parsed TOML dict against the schema, fill defaults, resolve the
    init_gains path against ``base_dir``, and check cross-key consistency.
    Returns the resolved config.  Raises ConfigError naming the key."""
    if not isinstance(raw, dict):
        raise ConfigError("config: must be a TOML table")
    cfg = defaults()
    for sec, body in raw.items():
        if sec not in SCHEMA:
            raise ConfigError(f"{sec}: unknown section; allowed: {list(SCHEMA)}")
        if not isinstance(body, dict):
            raise ConfigError(f"{sec}: must be a table [{sec}]")
        for key, value in body.items():
            if key not in SCHEMA[sec]:
                raise ConfigError(f"{sec}.{key}: unknown key; allowed in [{sec}]: {list(SCHEMA[sec])}")
            check, _ = SCHEMA[sec][key]
            cfg[sec][key] = check(f"{sec}.{key}", value)
    _cross_checks(cfg, base_dir)
    return cfg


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
    time_settings(cfg).check_memory(batch=batch, itemsize=_itemsize(cfg))
    for i, st in enumerate(cfg["curriculum"]["stages"] or ()):
        time_settings(cfg, st.get("duration"), f"curriculum.stages[{i}].duration").check_memory(
            batch=batch, itemsize=_itemsize(cfg))
    if cfg["evaluation"]["n"]:
        ev = time_settings(cfg, cfg["evaluation"]["duration"], "evaluation.duration", record_every=None)
        ev.check_memory(batch=cfg["evaluation"]["n"], itemsize=_itemsize(cfg))
    # build what the run will build, so that a bad value fails here with its section's name
    _named("scenarios: ", scenario_distribution, cfg)
    _named("gains: ", gain_space, cfg)
    _named("cost: ", build_objective, cfg)


def _named(prefix, fn, *args):
    """``fn(*args)``, its ValueError re-raised as a ConfigError whose message
    starts with ``prefix`` (the config key or section at fault)."""
    try:
        return fn(*args)
    except ValueError as exc:
        raise ConfigError(f"{prefix}{exc}") from None


#: The config key of each ``TimeSettings`` field, for its error messages.
TIME_KEYS = {f: f"simulation.{f}" for f in ("dt", "control_period", "continuous", "duration", "record_every")}


def time_settings(cfg, duration=None, duration_key="simulation.duration", **changes):
    """The validated ``cranejax.TimeSettings`` of ``[simulation]`` (errors name
    the keys); ``duration`` (named ``duration_key``) and ``changes`` (e.g.
    ``record_every=None``: the simulator's default rule) override it."""
    from cranejax import TimeSettings

    sim = cfg["simulation"]
    fields = dict(dt=sim["dt"], control_period=sim["control_period"], continuous=sim["continuous"],
                  duration=sim["duration"] if duration is None else duration, record_every=sim["record_every"])
    return TimeSettings(**{**fields, **changes}, names={**TIME_KEYS, "duration": duration_key})


def _itemsize(cfg):
    return 8 if cfg["simulation"]["dtype"] == "float64" else 4


def load(path: str) -> tuple[dict, str]:
    """(resolved config, raw TOML text) of the file at ``path``."""
    try:
        with open(path, "rb") as fh:
            text = fh.read().decode("utf-8")
    except OSError as exc:
        raise ConfigError(f"--config {path}: {exc.strerror}") from None
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"--config {path}: not valid TOML ({exc})") from None
    return validate(raw, os.path.dirname(os.path.abspath(path))), text


# ------------------------------------------------------------ builders
def scenario_distribution(cfg):
    from .scenarios import ScenarioDistribution

    s = dict(cfg["scenarios"])
    s.pop("batch_size")
    s.pop("resample")
    for k in ("u_max", "sensor_resolution"):
        s[k] = tuple(s[k])
    if s["sensor_noise_std"] is not None:
        s["sensor_noise_std"] = tuple(s["sensor_noise_std"])
    return ScenarioDistribution(**s)


def initial_gains(cfg):
    import cranejax

    ig = cfg["controller"]["init_gains"]
    if ig == "paper":
        base = cranejax.PAPER_GAINS
    elif ig == "sane":
        base = cranejax.Gains.from_dict(SANE_GAINS)
    else:
        base = cranejax.Gains.load(ig)
    overrides = {}
    for name, value in cfg["controller"]["gains"].items():
        from .constraints import expand as _expand

        entries = _expand(name)
        vals = value if isinstance(value, list) else [value] * len(entries)
        for e, v in zip(entries, vals):
            overrides[e] = v
    if not overrides:
        return base
    d = base.to_dict()
    for e, v in overrides.items():
        if "[" in e:
            f, i = e[: e.index("[")], int(e[e.index("[") + 1])
            d[f][i] = float(v)
        else:
            d[e] = float(v)
    return cranejax.Gains.from_dict(d)


def gain_space(cfg):
    from .constraints import GainSpace

    g = cfg["gains"]
    return GainSpace(base=initial_gains(cfg), free=g["free"], frozen=g["frozen"], transform=g["transform"],
                     floor=g["floor"], lower=g["lower"], upper=g["upper"])


def controller(cfg, gains=None):
    """The ``[controller]`` options' adaptive law (``cranejax.build_controller``),
    with ``gains`` or the config's initial gains."""
    import cranejax

    c = cfg["controller"]
    return cranejax.build_controller("proposed", gains=initial_gains(cfg) if gains is None else gains,
                                     estimator=c["estimator"], filter_init=c["filter_init"], mcp0=c["mcp0"])


def build_objective(cfg, duration=None, settle_time=None):
    from .costs import CostSettings, Objective

    sim, c = cfg["simulation"], cfg["cost"]
    settings = CostSettings(
        settle_time=c["settle_time"] if settle_time is None else settle_time,
        position_axis_weights=tuple(c["position_axis_weights"]), u_limit=tuple(c["u_limit"]),
        cable_margin=c["cable_margin"], filter_radius=c["filter_radius"],
    )
    return Objective(
        weights=dict(c["weights"]), settings=settings, aggregate=c["aggregate"], cvar_alpha=c["cvar_alpha"],
        failure_penalty=c["failure_penalty"], failed=c["failed"],
        duration=sim["duration"] if duration is None else duration, dt=sim["dt"],
        control_period=sim["control_period"], continuous=sim["continuous"], record_every=sim["record_every"],
        dtype=sim["dtype"],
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
