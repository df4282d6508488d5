"""Study configuration: parse and validate a robustness TOML file.

Sections (all optional except that a study needs scenarios; every key is
checked, an unknown or bad key raises ``ConfigError`` whose message starts
with the dotted key, e.g. ``factors.m_c.uniform: ...``)::

    [study]       name, seed, samples_per_cell, scenario_file
    [simulation]  duration, dt, record_every, dtype
    [run]         batch_size, max_memory_mb
    [controllers.NAME]   type = "proposed" | "lqr", plus options
    [factors]     one entry per varied factor (see cranejax.robustness.FACTORS)
    [sensors]     base resolutions that quantization/noise multiply (Table II)
    [metrics]     residual_after
    [criteria]    success thresholds
    [figures]     envelope_every, envelope_percentiles, cdf, [[figures.heatmap]]

See ``docs/robustness.md`` for the full reference and examples.
"""

from __future__ import annotations

import copy
import difflib
import hashlib
import json
import math
import os
import tomllib
from dataclasses import dataclass, field

from ..sim.timing import TimeSettings
from ._factors import FACTORS, TABLE_II_RESOLUTION, ConfigError, Distribution, check_support, parse_distribution
from ..common.units import RAD_PER_DEG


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
}

DEFAULT_CDF = ["peak_swing_deg", "residual_swing_deg", "swing_settling_time_s", "settling_time_l_s",
               "final_error_x_m", "final_error_l_m"]

PROPOSED_OPTIONS = ("gains", "friction_feedforward", "filter_init", "estimator", "mcp0")
LQR_OPTIONS = ("design_target", "nominal_m_c")
CONTROLLER_TYPES = ("proposed", "lqr")

#: The config key of each ``TimeSettings`` field, for its error messages (the
#: control period is the factor ``control_period``, default 0.005 s).
TIME_KEYS = {"dt": "simulation.dt", "control_period": "factors.control_period", "duration": "simulation.duration",
             "record_every": "simulation.record_every"}

_SECTIONS = {
    "study": ("name", "seed", "samples_per_cell", "scenario_file"),
    "simulation": ("duration", "dt", "record_every", "dtype"),
    "run": ("batch_size", "max_memory_mb"),
    "controllers": None,
    "factors": None,
    "sensors": tuple(TABLE_II_RESOLUTION),
    "metrics": ("residual_after",),
    "criteria": tuple(DEFAULT_CRITERIA),
    "figures": ("envelope_every", "envelope_percentiles", "cdf", "heatmap"),
}


def _unknown(key_prefix, got, allowed):
    for k in got:
        if k not in allowed:
            hint = difflib.get_close_matches(k, list(allowed), n=1)
            sug = f" (did you mean '{hint[0]}'?)" if hint else ""
            raise ConfigError(f"{key_prefix}{k}: unknown key{sug}; allowed: {', '.join(allowed)}")


def _get(section, key, prefix, kind, default, *, positive=False, nonneg=False, finite=True):
    if key not in section:
        return default
    v = section[key]
    k = f"{prefix}.{key}"
    if kind is bool:
        if not isinstance(v, bool):
            raise ConfigError(f"{k}: expected true or false, got {v!r}")
        return v
    if kind is str:
        if not isinstance(v, str):
            raise ConfigError(f"{k}: expected a string, got {v!r}")
        return v
    if kind is int:
        if isinstance(v, bool) or not isinstance(v, int):
            raise ConfigError(f"{k}: expected a whole number, got {v!r}")
    elif isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ConfigError(f"{k}: expected a number, got {v!r}")
    v = kind(v)
    if isinstance(v, float) and math.isnan(v):
        raise ConfigError(f"{k}: NaN is not allowed")
    if finite and not math.isfinite(v):
        raise ConfigError(f"{k}: must be finite, got {v!r}")
    if positive and not v > 0:
        raise ConfigError(f"{k}: must be > 0, got {v!r}")
    if nonneg and not v >= 0:
        raise ConfigError(f"{k}: must be >= 0, got {v!r}")
    return v


def resolve_path(p: str, base_dir: str) -> str:
    if os.path.isabs(p):
        return p
    first = os.path.normpath(os.path.join(base_dir, p))
    return first if os.path.exists(first) or not os.path.exists(p) else os.path.abspath(p)


@dataclass(frozen=True)
class ControllerSpec:
    """One controller of a study: ``type`` ("proposed" or "lqr") and options.

    proposed: gains ("paper", a JSON file path relative to the config file,
    or an inline table of Gains fields), friction_feedforward (false, true or
    "auto" = on exactly where the plant has friction), filter_init ("paper" or
    "plant"), estimator ("paper" or "integral"), mcp0 (kg).
    lqr: design_target = [θsd deg, x_d m, l_d m] (default the Exp. 1 target
    [45, 0.5, 0.5]), nominal_m_c (kg, default 1).
    """

    name: str
    type: str
    options: dict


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
    controllers: dict = field(default_factory=dict)
    factors: dict = field(default_factory=dict)
    sensor_base: dict = field(default_factory=lambda: dict(TABLE_II_RESOLUTION))
    residual_after: float = 5.0
    criteria: dict = field(default_factory=lambda: dict(DEFAULT_CRITERIA))
    envelope_every: float | None = None
    envelope_percentiles: tuple = (5.0, 25.0, 50.0, 75.0, 95.0)
    cdf: list = field(default_factory=lambda: list(DEFAULT_CDF))
    heatmaps: list | None = None
    base_dir: str = "."
    raw: dict = field(default_factory=dict)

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
        scenario files it names."""
        raw = copy.deepcopy(self.raw)
        raw.pop("figures", None)  # figures are redrawn from the batches
        raw.pop("run", None)  # the batch size of a study is kept (and checked) in its plan.json
        raw.pop("criteria", None)  # success is decided when the batches are assembled
        h = hashlib.sha256(json.dumps(raw, sort_keys=True, default=str).encode())
        files = [c.options["gains"] for c in self.controllers.values()
                 if isinstance(c.options.get("gains"), str) and c.options["gains"] != "paper"]
        if self.scenario_file:
            files.append(self.scenario_file)
        for f in files:
            with open(self.resolve_path(f), "rb") as fh:
                h.update(hashlib.sha256(fh.read()).digest())
        return h.hexdigest()


def _parse_controller(name, spec, base_dir=".") -> ControllerSpec:
    p = f"controllers.{name}"
    if not isinstance(spec, dict):
        raise ConfigError(f"{p}: expected a table with type = \"proposed\" or \"lqr\"")
    typ = spec.get("type")
    if typ not in CONTROLLER_TYPES:
        raise ConfigError(f"{p}.type: must be one of {list(CONTROLLER_TYPES)}, got {typ!r}")
    allowed = ("type",) + (PROPOSED_OPTIONS if typ == "proposed" else LQR_OPTIONS)
    _unknown(f"{p}.", spec, allowed)
    opts = {k: v for k, v in spec.items() if k != "type"}
    if typ == "proposed":
        g = opts.get("gains", "paper")
        if isinstance(g, dict):
            from cranejax import Gains

            try:
                Gains.from_dict(g)
            except ValueError as exc:
                raise ConfigError(f"{p}.gains: {exc}") from None
        elif not isinstance(g, str):
            raise ConfigError(f"{p}.gains: expected \"paper\", a gains JSON file path or a table, got {g!r}")
        elif g != "paper":
            path = resolve_path(g, base_dir)
            from cranejax import Gains

            try:
                Gains.load(path)
            except (OSError, ValueError) as exc:
                raise ConfigError(f"{p}.gains: {exc}") from None
        ff = opts.get("friction_feedforward", False)
        if ff not in (True, False, "auto"):
            raise ConfigError(f"{p}.friction_feedforward: expected true, false or \"auto\", got {ff!r}")
        if opts.get("filter_init", "paper") not in ("paper", "plant"):
            raise ConfigError(f"{p}.filter_init: expected \"paper\" or \"plant\", got {opts['filter_init']!r}")
        if opts.get("estimator", "paper") not in ("paper", "integral"):
            raise ConfigError(f"{p}.estimator: expected \"paper\" or \"integral\", got {opts['estimator']!r}")
        _get(opts, "mcp0", p, float, 0.0)
    else:
        t = opts.get("design_target", [45.0, 0.5, 0.5])
        if (not isinstance(t, list) or len(t) != 3
                or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in t)):
            raise ConfigError(f"{p}.design_target: expected [theta_sd_deg, x_d_m, l_d_m], got {t!r}")
        if not 0.01 < t[2] < 1.0:
            raise ConfigError(f"{p}.design_target: l_d must lie in (0.01, 1) m, got {t[2]!r}")
        _get(opts, "nominal_m_c", p, float, 1.0, positive=True)
    return ControllerSpec(name, typ, opts)


def parse_config(data: dict, base_dir: str = ".") -> StudyConfig:
    """Validate a config dict (the parsed TOML) into a ``StudyConfig``."""
    if not isinstance(data, dict):
        raise ConfigError("config: expected a TOML table")
    _unknown("", data, tuple(_SECTIONS))
    for sec, keys in _SECTIONS.items():
        if sec == "controllers" and isinstance(data.get(sec), list):
            continue
        if sec in data and not isinstance(data[sec], dict):
            raise ConfigError(f"{sec}: expected a table [{sec}]")
        if keys is not None and sec in data:
            _unknown(f"{sec}.", data[sec], keys)
    cfg = StudyConfig(base_dir=base_dir, raw=copy.deepcopy(data))
    s = data.get("study", {})
    cfg.name = _get(s, "name", "study", str, "study")
    cfg.seed = _get(s, "seed", "study", int, 0, nonneg=True)
    cfg.samples_per_cell = _get(s, "samples_per_cell", "study", int, 1, positive=True)
    cfg.scenario_file = _get(s, "scenario_file", "study", str, None)

    sim = data.get("simulation", {})
    cfg.dt = _get(sim, "dt", "simulation", float, 1e-3, positive=True)
    cfg.duration = _get(sim, "duration", "simulation", float, 30.0, positive=True)
    cfg.record_every = _get(sim, "record_every", "simulation", float, None, positive=True)
    cfg.dtype = _get(sim, "dtype", "simulation", str, "float32")
    if cfg.dtype not in ("float32", "float64"):
        raise ConfigError(f"simulation.dtype: expected \"float32\" or \"float64\", got {cfg.dtype!r}")

    run = data.get("run", {})
    bs = run.get("batch_size", "auto")
    if bs != "auto" and (isinstance(bs, bool) or not isinstance(bs, int) or bs < 1):
        raise ConfigError(f"run.batch_size: expected \"auto\" or a whole number >= 1, got {bs!r}")
    cfg.batch_size = bs
    cfg.max_memory_mb = _get(run, "max_memory_mb", "run", float, 2048.0, positive=True)

    ctrls = data.get("controllers", {"proposed": {"type": "proposed"}, "lqr": {"type": "lqr"}})
    if isinstance(ctrls, list):  # shorthand: controllers = ["proposed", "lqr"] (paper gains, default options)
        for i, c in enumerate(ctrls):
            if c not in CONTROLLER_TYPES:
                raise ConfigError(f"controllers[{i}]: expected \"proposed\" or \"lqr\" (or [controllers.NAME] "
                                  f"tables with options), got {c!r}")
        ctrls = {c: {"type": c} for c in ctrls}
    if not ctrls:
        raise ConfigError("controllers: name at least one controller, e.g. [controllers.proposed] type = \"proposed\"")
    for name, spec in ctrls.items():
        if not name.replace("_", "").replace("-", "").isalnum():
            raise ConfigError(f"controllers.{name}: names may use letters, digits, '_' and '-' only")
        cfg.controllers[name] = _parse_controller(name, spec, base_dir)

    facs = data.get("factors", {})
    _unknown("factors.", facs, tuple(FACTORS))
    cfg.factors = {n: parse_distribution(f"factors.{n}", v, FACTORS[n]) for n, v in facs.items()}
    for n, d in cfg.factors.items():
        check_support(f"factors.{n}", d, FACTORS[n])
    if cfg.scenario_file and facs:
        raise ConfigError("study.scenario_file: give either a scenario file or [factors], not both")

    sens = data.get("sensors", {})
    for k in TABLE_II_RESOLUTION:
        cfg.sensor_base[k] = _get(sens, k, "sensors", float, TABLE_II_RESOLUTION[k], nonneg=True)

    met = data.get("metrics", {})
    cfg.residual_after = _get(met, "residual_after", "metrics", float, None, nonneg=True)
    if cfg.residual_after is None:  # 5 s, as cranejax simulate; half the run when that is shorter
        cfg.residual_after = 5.0 if cfg.duration > 5.0 else cfg.duration / 2
    elif cfg.residual_after >= cfg.duration:
        raise ConfigError(f"metrics.residual_after: {cfg.residual_after} s must be shorter than "
                          f"simulation.duration = {cfg.duration} s")
    crit = data.get("criteria", {})
    for k in DEFAULT_CRITERIA:
        cfg.criteria[k] = _get(crit, k, "criteria", float, DEFAULT_CRITERIA[k], nonneg=True, finite=False)

    fig = data.get("figures", {})
    cfg.envelope_every = _get(fig, "envelope_every", "figures", float, None, positive=True)
    if "envelope_percentiles" in fig:
        pc = fig["envelope_percentiles"]
        if (not isinstance(pc, list) or len(pc) not in (3, 5)
                or not all(isinstance(v, (int, float)) and 0 <= v <= 100 for v in pc) or sorted(pc) != pc):
            raise ConfigError("figures.envelope_percentiles: expected 3 or 5 increasing percentiles in [0, 100] "
                              f"(outer band, [inner band,] median in the middle), got {pc!r}")
        cfg.envelope_percentiles = tuple(float(v) for v in pc)
    if "cdf" in fig:
        if not isinstance(fig["cdf"], list):
            raise ConfigError(f"figures.cdf: expected a list of metric names, got {fig['cdf']!r}")
        for i, m in enumerate(fig["cdf"]):
            if m not in METRICS or m in ("success", "failed", "nonfinite"):
                raise ConfigError(f"figures.cdf[{i}]: unknown metric {m!r}; choose from {list(METRICS)[3:]}")
        cfg.cdf = list(fig["cdf"])
    if "heatmap" in fig:
        hms = fig["heatmap"]
        if isinstance(hms, dict):
            hms = [hms]
        if not isinstance(hms, list):
            raise ConfigError("figures.heatmap: expected [[figures.heatmap]] tables with x, y, metric")
        cfg.heatmaps = []
        for i, hm in enumerate(hms):
            p = f"figures.heatmap[{i}]"
            if not isinstance(hm, dict):
                raise ConfigError(f"{p}: expected a table with x, y, metric")
            _unknown(f"{p}.", hm, ("x", "y", "metric", "statistic", "bins"))
            for ax in ("x", "y"):
                if hm.get(ax) not in FACTORS:
                    raise ConfigError(f"{p}.{ax}: expected a factor name, got {hm.get(ax)!r}; choose from {list(FACTORS)}")
            if hm.get("metric", "success") not in METRICS:
                raise ConfigError(f"{p}.metric: unknown metric {hm.get('metric')!r}; choose from {list(METRICS)}")
            if hm.get("statistic", "mean") not in ("mean", "median", "max", "min", "p95"):
                raise ConfigError(f"{p}.statistic: expected mean, median, max, min or p95, got {hm.get('statistic')!r}")
            bins = _get(hm, "bins", p, int, 8, positive=True)
            cfg.heatmaps.append({"x": hm["x"], "y": hm["y"], "metric": hm.get("metric", "success"),
                                 "statistic": hm.get("statistic", "mean"), "bins": bins})

    # time settings: the same checks simulate makes, reported with config keys
    periods = {0.005}
    d = cfg.factors.get("control_period")
    if d is not None:
        periods = set(d.grid_values()) if d.swept else set(d.args)
    for ts in periods:
        if ts < 0 or not math.isfinite(ts):
            raise ConfigError(f"factors.control_period: must be >= 0 s (0: continuous), got {ts}")
        batch = 1 if cfg.batch_size == "auto" else cfg.batch_size  # "auto" sizes batches to run.max_memory_mb
        cfg.time_settings(ts).check_memory(batch=batch, itemsize=8 if cfg.dtype == "float64" else 4)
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
        try:
            with open(text, "rb") as fh:
                data = tomllib.load(fh)
        except FileNotFoundError:
            raise ConfigError(f"config file {text} not found") from None
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"config file {text}: invalid TOML ({exc})") from None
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
    if spec.type == "lqr":
        t = o.pop("design_target", [45.0, 0.5, 0.5])
        return cj.build_controller("lqr", design_target=(t[0] * RAD_PER_DEG, t[1], t[2]),
                                   nominal_m_c=float(o.pop("nominal_m_c", 1.0)), **o)
    g = o.get("gains", "paper")
    if isinstance(g, str) and g != "paper":
        try:
            o["gains"] = cj.Gains.load(cfg.resolve_path(g))
        except (OSError, ValueError) as exc:
            raise ConfigError(f"controllers.{spec.name}.gains: {exc}") from None
    if o.get("friction_feedforward") == "auto":
        o["friction_feedforward"] = friction
    if "mcp0" in o:
        o["mcp0"] = float(o["mcp0"])
    return cj.build_controller("proposed", **o)
