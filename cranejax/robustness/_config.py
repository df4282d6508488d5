"""Study configuration: parse and validate a robustness TOML file.

Sections (all optional except that a study needs scenarios; every key is
checked, an unknown or bad key raises ``ConfigError`` whose message starts
with the dotted key, e.g. ``factors.m_c.uniform: ...``)::

    [study]       name, seed, samples_per_cell, scenario_file
    [simulation]  duration, dt, record_every, dtype
    [run]         batch_size, max_memory_mb, share_programs
    [controllers.NAME]   type = a law of cranejax.LAWS ("proposed", "lqr", ...), plus options;
                  or gains = "FILE", a controller file (its law and options)
    [factors]     one entry per varied factor (see cranejax.sim.factors.FACTORS)
    [sensors]     base resolutions that quantization/noise multiply (Table II)
    [metrics]     residual_after, sway_tolerance_m
    [criteria]    success thresholds
    [figures]     envelope_every, envelope_percentiles, cdf, [[figures.heatmap]]

See ``docs/robustness.md`` for the full reference and examples.
"""

from __future__ import annotations

import copy
import hashlib
import json
import math
import os
import tomllib
from dataclasses import dataclass, field

from ..common.config import REQUIRED, ConfigError, choice, either, load_toml, number, section, sections, string, vector
from ..common.units import RAD_PER_DEG
from ..sim.distributions import parse_factors, table_size
from ..sim.factors import FACTORS, TABLE_II_RESOLUTION, factors_within, plant_defaults
from ..sim.fit_draws import from_config as fit_from_config
from ..sim.timing import TimeSettings

#: Per-scenario metric columns (CSV) and their meaning.
METRICS = {
    "success": "1 when the scenario did not fail and met every [criteria] threshold",
    "failed": "1 when the run went non-finite, the cable left (l_min, l_max) or a swing reached 90° (then frozen)",
    "fail_time_s": "time of the failure, s (inf: none)",
    "nonfinite": "1 when the run failed because its state went non-finite (Trajectory.fail_reason 1; "
                 "the records stay finite, frozen at the last good state)",
    "peak_swing_deg": "largest max(|θ1|, |θ2|) over the run, deg",
    "residual_swing_deg": "largest max(|θ1|, |θ2|) for t >= metrics.residual_after, deg",
    "swing_settling_time_s": "when max(|θ1|, |θ2|) drops below 0.5° for good, s (inf: never)",
    "settling_time_theta_s_s": "when |e_θs| enters max(2 % of the move, 0.5°) for good, s (inf: never)",
    "settling_time_x_s": "when |e_x| enters max(2 % of the move, 5 mm) for good, s (inf: never)",
    "settling_time_l_s": "when |e_l| enters max(2 % of the move, 5 mm) for good, s (inf: never)",
    "final_error_theta_s_deg": "θs − θsd at the end, deg",
    "final_error_x_m": "x − x_d at the end, m",
    "final_error_l_m": "l − l_d at the end, m",
    "final_m_hat_kg": "the controller's cargo-mass estimate at the end, kg (LQR: its nominal mass)",
    "m_hat_error_kg": "final_m_hat_kg − true m_c, kg",
    "max_abs_tau_s": "largest |τs| applied, N·m",
    "max_abs_F_x": "largest |Fx| applied, N",
    "max_abs_F_l": "largest |Fl| applied, N",
    "arrival_time_s": "when every actuated axis is inside its settling band for good, s (inf: never)",
    "sway_settling_after_arrival_s": "from arrival until the cargo's horizontal sway about the hook stays within "
                                     "metrics.sway_tolerance_m for good, s (inf: never arrives or never settles)",
    "final_sway_m": "the cargo's horizontal sway about the hook at the end, m",
}

#: Metrics whose sign carries no "better/worse": statistics use |value|.
SIGNED_METRICS = ("final_error_theta_s_deg", "final_error_x_m", "final_error_l_m", "m_hat_error_kg")

DEFAULT_CRITERIA = {
    "max_final_error_theta_s_deg": 1.0,
    "max_final_error_x_m": 0.01,
    "max_final_error_l_m": 0.01,
    "max_residual_swing_deg": 1.0,
    "max_peak_swing_deg": math.inf,
    "max_settling_time_s": math.inf,
    "max_swing_settling_time_s": math.inf,
    "max_abs_m_hat_error_kg": math.inf,
    "max_sway_settling_after_arrival_s": math.inf,  # the acceptance test: 5.0 (docs/acceptance.md)
}

DEFAULT_CDF = ["peak_swing_deg", "residual_swing_deg", "swing_settling_time_s", "settling_time_l_s",
               "final_error_x_m", "final_error_l_m"]

def _controller_types():
    """The law names a ``type`` may take (``cranejax.LAWS``)."""
    from ..control.build import LAWS

    return tuple(LAWS)

#: The config key of each ``TimeSettings`` field, for its error messages (the
#: control period is the factor ``control_period``, default 0.005 s; 0: continuous).
TIME_KEYS = TimeSettings.key_names("simulation.", control_period="factors.control_period",
                                   continuous="factors.control_period")

_POSITIVE = number(0.0, lo_open=True)
_HEATMAP = {
    "x": (choice(*FACTORS), REQUIRED), "y": (choice(*FACTORS), REQUIRED), "metric": (choice(*METRICS), "success"),
    "statistic": (choice("mean", "median", "max", "min", "p95"), "mean"), "bins": (number(1, integer=True), 8),
}


def _percentiles(key, v):
    pc = vector(None, number(0.0, 100.0))(key, v)
    if len(pc) not in (3, 5) or sorted(pc) != pc:
        raise ConfigError(f"{key}: must be 3 or 5 increasing percentiles in [0, 100] (outer band, [inner band,] "
                          f"median in the middle), got {v!r}")
    return tuple(pc)


def _heatmaps(key, v):
    hms = [v] if isinstance(v, dict) else v
    if not isinstance(hms, list):
        raise ConfigError(f"{key}: must be [[figures.heatmap]] tables with x, y, metric")
    return [section(f"{key}[{i}]", hm, _HEATMAP) for i, hm in enumerate(hms)]


#: [section] → {key: (spec, default)}; [controllers] and [factors] are parsed on their own.
SCHEMA = {
    "study": {"name": (string, "study"), "seed": (number(0, integer=True), 0),
              "samples_per_cell": (number(1, integer=True), 1), "scenario_file": (string, None)},
    "simulation": {"duration": (_POSITIVE, 30.0), "dt": (_POSITIVE, 1e-3), "record_every": (_POSITIVE, None),
                   "dtype": (choice("float32", "float64"), "float32")},
    "run": {"batch_size": (either(choice("auto"), number(1, integer=True), what='"auto" or a whole number >= 1'),
                           "auto"),
            "max_memory_mb": (_POSITIVE, 2048.0), "share_programs": (choice(True, False), False)},
    "sensors": {k: (number(0.0), v) for k, v in TABLE_II_RESOLUTION.items()},
    "metrics": {"residual_after": (number(0.0), None), "sway_tolerance_m": (number(0.0), None)},
    "criteria": {k: (number(0.0, allow_inf=True), v) for k, v in DEFAULT_CRITERIA.items()},
    "figures": {"envelope_every": (_POSITIVE, None), "envelope_percentiles": (_percentiles, (5.0, 25.0, 50.0, 75.0, 95.0)),
                "cdf": (vector(None, choice(*[m for m in METRICS if m not in ("success", "failed", "nonfinite")])),
                        DEFAULT_CDF),
                "heatmap": (_heatmaps, None)},
}


def resolve_path(p: str, base_dir: str) -> str:
    if os.path.isabs(p):
        return p
    first = os.path.normpath(os.path.join(base_dir, p))
    return first if os.path.exists(first) or not os.path.exists(p) else os.path.abspath(p)


@dataclass(frozen=True)
class ControllerSpec:
    """One controller of a study: ``type`` (a law of ``cranejax.LAWS``) and options.

    proposed (and every adaptive-family law): gains ("paper", a JSON file
    path relative to the config file, or an inline table of Gains fields),
    friction_feedforward (false, true or "auto" = on exactly where the plant
    has friction), filter_init ("paper" or "plant"), estimator ("paper" or
    "integral"), mcp0 (kg); the swing-aware laws also their parameters
    (k_swing, lam, schedule: nested lists of numbers).  With ``gains`` a
    controller file (``cranejax.save_controller``, ``cranejax tune``'s
    best_gains.json) the file fixes the law and every option: ``type`` is
    the file's law (a different one is an error) and no other key is allowed.
    lqr: design_target = [θsd deg, x_d m, l_d m] (default the Exp. 1 target
    [45, 0.5, 0.5]), nominal_m_c (kg, default 1).
    """

    name: str
    type: str
    options: dict
    from_file: bool = False  # options["gains"] is a controller file that fixes the law and options


@dataclass
class StudyConfig:
    """A parsed robustness study (see the module docstring for the sections)."""

    name: str = "study"
    seed: int = 0
    samples_per_cell: int = 1
    scenario_file: str | None = None
    duration: float = 30.0
    dt: float = 1e-3
    record_every: float | None = None
    dtype: str = "float32"
    batch_size: int | str = "auto"
    max_memory_mb: float = 2048.0
    share_programs: bool = False  # controllers of different laws in one program per group (``LawSwitch``)
    controllers: dict = field(default_factory=dict)
    factors: dict = field(default_factory=dict)
    sensor_base: dict = field(default_factory=lambda: dict(TABLE_II_RESOLUTION))
    residual_after: float = 5.0
    sway_tolerance: float = 0.005
    criteria: dict = field(default_factory=lambda: dict(DEFAULT_CRITERIA))
    envelope_every: float | None = None
    envelope_percentiles: tuple = (5.0, 25.0, 50.0, 75.0, 95.0)
    cdf: list = field(default_factory=lambda: list(DEFAULT_CDF))
    heatmaps: list | None = None
    base_dir: str = "."
    raw: dict = field(default_factory=dict)
    #: the nominal crane of ``[plant]`` (a ``cranejax.plant.PlantDescription``), None: the paper's rig
    plant: object = None
    #: ``[factors] plant_from_fit``: a ``cranejax.sim.fit_draws.FitDraws``, or None
    fit: object = None

    # ------------------------------------------------------------------ derived
    def time_settings(self, control_period: float) -> TimeSettings:
        """The validated ``TimeSettings`` of a group with this control period
        (s; 0: continuous), errors naming the config keys."""
        return TimeSettings(dt=self.dt, control_period=control_period, continuous=control_period == 0,
                            duration=self.duration, record_every=self.record_every, names=TIME_KEYS)

    def record_every_for(self, control_period: float) -> float:
        """Recording interval used for a group with this control period (s):
        ``simulation.record_every`` if given, else ``TimeSettings``' default
        rule (0.01 s when that is a whole multiple of the period, else the period)."""
        return self.time_settings(control_period).record_every

    def resolve_path(self, p: str) -> str:
        """A path named in the config: relative to the config file's folder;
        when nothing is there, relative to the current folder."""
        return resolve_path(p, self.base_dir)

    def fingerprint(self) -> str:
        """SHA-256 of everything that determines the simulated batches: the
        config minus [figures], [run] and [criteria] (those only change how
        finished batches are summarised), plus the contents of the gains and
        scenario files it names, of its plant and of a ``plant_from_fit``."""
        raw = copy.deepcopy(self.raw)
        raw.pop("figures", None)  # figures are redrawn from the batches
        raw.pop("run", None)  # the batch size of a study is kept (and checked) in its plan.json
        raw.pop("criteria", None)  # success is decided when the batches are assembled
        h = hashlib.sha256(json.dumps(raw, sort_keys=True, default=str).encode())
        files = [c.options["gains"] for c in self.controllers.values()
                 if isinstance(c.options.get("gains"), str) and c.options["gains"] != "paper"]
        if self.plant is not None:  # the plant itself, inline or from its file
            h.update(json.dumps(self.plant.to_dict(), sort_keys=True, default=str).encode())
        if self.fit is not None:  # the numbers drawn from, not only the fit file's path
            h.update(json.dumps(self.fit.to_dict(), sort_keys=True, default=str).encode())
        if self.scenario_file:
            files.append(self.scenario_file)
        for f in files:
            with open(self.resolve_path(f), "rb") as fh:
                h.update(hashlib.sha256(fh.read()).digest())
        return h.hexdigest()


def _gains_file(key, path):
    """(controller, True) of a controller file, (Gains, False) of an old gains
    file at ``path``; errors start with ``key``."""
    from ..control import files
    from ..control.gains import Gains

    try:
        got = files.controller_or_gains(files.read(path), source=os.fspath(path))
        return got, not isinstance(got, Gains)
    except (OSError, ValueError) as exc:
        raise ConfigError(f"{key}: {exc}") from None


def _gains_option(base_dir):
    def check(key, g):
        from cranejax import Gains

        if isinstance(g, dict):
            Gains.from_dict(g, source=key)
        elif not isinstance(g, str):
            raise ConfigError(f"{key}: must be \"paper\", a gains JSON file path or a table, got {g!r}")
        elif g != "paper":
            _gains_file(key, resolve_path(g, base_dir))
        return g

    return check


def _param_option(law, name):
    """The check of a law parameter given inline (k_swing, lam, schedule): the
    shape and numbers of a controller file's ``params.NAME``."""
    from ..control.build import LAWS
    from ..control.files import decode_field

    template = LAWS[law].template()
    return lambda key, v: (decode_field(key, name, v, getattr(template, name)), v)[1]


def _design_target(key, v):
    """(θsd deg, x_d m, l_d m); l_d is checked against the cable bounds when
    the plant is known (``parse_config``)."""
    return vector(3)(key, v)


def _file_controller(p, spec, base_dir):
    """The ``ControllerSpec`` options of an entry whose ``gains`` is a
    controller file (its law as the type), or None when it is not one."""
    from ..control.files import law_of

    g = spec.get("gains")
    if not isinstance(g, str) or g == "paper":
        return None
    ctrl, described = _gains_file(f"{p}.gains", resolve_path(g, base_dir))
    if not described:
        return None
    law = law_of(ctrl)
    if "type" in spec and spec["type"] != law:
        raise ConfigError(f"{p}.type: {spec['type']!r} conflicts with the controller file {g} (law {law!r}); "
                          "drop the key")
    for k in spec:
        if k not in ("type", "gains"):
            raise ConfigError(f"{p}.{k}: fixed by the controller file {g} (law {law!r}); drop the key")
    return law


def _parse_controller(name, spec, base_dir=".") -> ControllerSpec:
    p = f"controllers.{name}"
    if not isinstance(spec, dict):
        raise ConfigError(f"{p}: must be a table with type = \"proposed\" or \"lqr\" (or another law of "
                          "cranejax.LAWS), or gains = a controller file")
    law = _file_controller(p, spec, base_dir)
    if law is not None:
        return ControllerSpec(name, law, {"gains": spec["gains"]}, from_file=True)
    typ = choice(*_controller_types())(f"{p}.type", spec.get("type"))
    schema = {"type": (string, typ)}
    if typ != "lqr":
        from ..control.build import LAWS
        from ..control.options import config_schema

        schema.update(gains=(_gains_option(base_dir), "paper"), **config_schema(choice(True, False, "auto")))
        extra = [n for n in getattr(type(LAWS[typ].template()), "PARAMS", {}) if n != "gains"]
        schema.update({n: (_param_option(typ, n), None) for n in extra})
    else:
        schema.update(design_target=(_design_target, [45.0, 0.5, 0.5]), nominal_m_c=(_POSITIVE, 1.0))
    checked = section(p, spec, schema)
    return ControllerSpec(name, typ, {k: checked[k] for k in spec if k != "type"})


def parse_config(data: dict, base_dir: str = ".") -> StudyConfig:
    """Validate a config dict (the parsed TOML) into a ``StudyConfig``."""
    sec = sections(data, SCHEMA, extra=("controllers", "factors", "plant"))
    st, sim, run, fig = sec["study"], sec["simulation"], sec["run"], sec["figures"]
    plant = None
    if "plant" in data:
        from ..plant.description import resolve_plant

        plant = resolve_plant(data["plant"], base_dir)
        if "dt" not in (data.get("simulation") or {}):
            sim["dt"] = plant.dt
    cfg = StudyConfig(
        name=st["name"], seed=st["seed"], samples_per_cell=st["samples_per_cell"], scenario_file=st["scenario_file"],
        duration=sim["duration"], dt=sim["dt"], record_every=sim["record_every"], dtype=sim["dtype"],
        batch_size=run["batch_size"], max_memory_mb=run["max_memory_mb"],
        share_programs=run["share_programs"], sensor_base=sec["sensors"],
        criteria=sec["criteria"], envelope_every=fig["envelope_every"],
        envelope_percentiles=tuple(fig["envelope_percentiles"]), cdf=list(fig["cdf"]), heatmaps=fig["heatmap"],
        base_dir=base_dir, raw=copy.deepcopy(data), plant=plant)

    ctrls = data.get("controllers", {"proposed": {"type": "proposed"}, "lqr": {"type": "lqr"}})
    if isinstance(ctrls, list):  # shorthand: controllers = ["proposed", "lqr"] (paper gains, default options)
        for i, c in enumerate(ctrls):
            if c not in _controller_types():
                raise ConfigError(f"controllers[{i}]: expected one of {list(_controller_types())} (or "
                                  f"[controllers.NAME] tables with options), got {c!r}")
        ctrls = {c: {"type": c} for c in ctrls}
    if not isinstance(ctrls, dict):
        raise ConfigError("controllers: must be a table [controllers.NAME] or a list of controller types")
    if not ctrls:
        raise ConfigError("controllers: name at least one controller, e.g. [controllers.proposed] type = \"proposed\"")
    for name, spec in ctrls.items():
        if not name.replace("_", "").replace("-", "").isalnum():
            raise ConfigError(f"controllers.{name}: names may use letters, digits, '_' and '-' only")
        cfg.controllers[name] = _parse_controller(name, spec, base_dir)

    facs = data.get("factors", {})
    if not isinstance(facs, dict):
        raise ConfigError("factors: must be a table [factors]")
    facs = dict(facs)
    fit_spec = facs.pop("plant_from_fit", None)
    if plant is None:
        cfg.factors = parse_factors("factors", facs)
    else:  # the plant file's values where [factors] names nothing; lengths within its cable bounds
        cfg.plant, specs, base = plant_defaults(plant, facs)
        specs["control_period"] = plant.control_period
        if "sensors" not in data:
            cfg.sensor_base = base
        cfg.factors = parse_factors("factors", {**specs, **facs}, table=factors_within(plant.params.l_min,
                                                                                        plant.params.l_max))
        for spec in cfg.controllers.values():
            t = spec.options.get("design_target")
            if spec.type == "lqr" and t is not None and not plant.params.l_min < t[2] < plant.params.l_max:
                raise ConfigError(f"controllers.{spec.name}.design_target: l_d must lie in ({plant.params.l_min:g}, "
                                  f"{plant.params.l_max:g}) m (the plant's cable bounds), got {t[2]!r}")
    if fit_spec is not None:  # plants drawn from a fit's mean and covariance (cranejax.sim.fit_draws)
        cfg.fit = fit_from_config("factors.plant_from_fit", fit_spec, None if plant is None else plant.params.friction,
                                  facs, base_dir)
    table_size(cfg.factors, cfg.samples_per_cell)
    if cfg.scenario_file and (facs or fit_spec is not None):
        raise ConfigError("study.scenario_file: give either a scenario file or [factors], not both")

    cfg.residual_after = sec["metrics"]["residual_after"]
    from ..analysis.metrics import SWAY_TOLERANCE

    tol = sec["metrics"]["sway_tolerance_m"]
    cfg.sway_tolerance = SWAY_TOLERANCE if tol is None else tol
    if not (0 < cfg.sway_tolerance < math.inf):
        raise ConfigError(f"metrics.sway_tolerance_m: must be a finite number > 0 m, got {cfg.sway_tolerance}")
    if cfg.residual_after is None:  # 5 s, as cranejax simulate; half the run when that is shorter
        cfg.residual_after = 5.0 if cfg.duration > 5.0 else cfg.duration / 2
    elif cfg.residual_after >= cfg.duration:
        raise ConfigError(f"metrics.residual_after: {cfg.residual_after} s must be shorter than "
                          f"simulation.duration = {cfg.duration} s")

    # time settings: the same checks simulate makes, reported with config keys
    periods = {0.005}
    d = cfg.factors.get("control_period")
    if d is not None:
        periods = set(d.grid_values()) if d.swept else set(d.args)
    for ts in periods:
        if ts < 0 or not math.isfinite(ts):
            raise ConfigError(f"factors.control_period: must be >= 0 s (0: continuous), got {ts}")
        batch = 1 if cfg.batch_size == "auto" else cfg.batch_size  # "auto" sizes batches to run.max_memory_mb
        cfg.time_settings(ts).check_memory(batch=batch, dtype=cfg.dtype)
    return cfg


def load_config(source) -> StudyConfig:
    """Parse a study config from a TOML file path, a TOML string or a dict.

    Relative file paths inside (gains, scenario_file) are resolved against the
    config file's folder (the current folder for strings and dicts).
    Raises ``ConfigError`` naming the offending key.
    """
    if isinstance(source, dict):
        return parse_config(source)
    text = os.fspath(source)
    if os.path.exists(text) or text.endswith(".toml"):
        data, _ = load_toml(text, "config file")
        return parse_config(data, os.path.dirname(os.path.abspath(text)))
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"config: invalid TOML ({exc})") from None
    return parse_config(data)


def build_controller(spec: ControllerSpec, cfg: StudyConfig, friction: bool):
    """The controller object for one group (``friction``: plant friction on),
    through ``cranejax.build_controller``: the study's degrees and relative
    gains paths are turned into its options here."""
    import cranejax as cj

    o = dict(spec.options)
    g = o.get("gains", "paper")
    if isinstance(g, str) and g != "paper":
        ctrl, described = _gains_file(f"controllers.{spec.name}.gains", cfg.resolve_path(g))
        if described:  # the file's law and options, as they are
            return ctrl
        o["gains"] = ctrl
    p = cfg.plant
    if spec.type == "lqr":
        t = o.pop("design_target", [45.0, 0.5, 0.5] if p is None else _nominal_target_deg(cfg))
        if p is not None:  # designed on the plant file's crane (no friction), its nominal cargo by default
            o["params"] = p.params.replace(friction=None)
        return cj.build_controller("lqr", design_target=(t[0] * RAD_PER_DEG, t[1], t[2]),
                                   nominal_m_c=float(o.pop("nominal_m_c", 1.0 if p is None else p.params.m_c)), **o)
    if o.get("friction_feedforward") == "auto":
        o["friction_feedforward"] = friction
    if "mcp0" in o:
        o["mcp0"] = float(o["mcp0"])
    if p is not None:  # the laws' g and barrier bounds are the plant's
        o.update(l_min=p.params.l_min, l_max=p.params.l_max, g=p.params.g)
    return cj.build_controller(spec.type, **o)


def _nominal_target_deg(cfg: StudyConfig) -> list:
    """(θsd deg, x_d m, l_d m) at the middle of the study's target factors (``Distribution.middle``)."""
    return [float(FACTORS[n].default) if cfg.factors.get(n) is None else cfg.factors[n].middle
            for n in ("target_theta_s_deg", "target_x", "target_l")]
