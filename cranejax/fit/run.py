"""Run a fit from a checked ``FitConfig``: logs → windows → Levenberg–Marquardt → table, plant file, validation."""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np

from ..common.config import ConfigError
from ..plant.description import load_plant
from ..plant.params import Friction
from . import model
from .config import si_sensors
from .logs import read_log

#: Relative standard error above which a parameter is reported as not identified.
REL_SE_LIMIT = 0.5
#: Scale of a coordinate whose sensor is exact and noiseless (m or rad).
EXACT_SCALE = 1e-6


def residual_scale(resolution, noise_std):
    """σ_i = sqrt(r_i²/12 + n_i²) (uniform quantisation error plus noise), SI."""
    r = np.asarray(resolution, float)
    n = np.zeros(5) if noise_std is None else np.asarray(noise_std, float)
    s = np.sqrt(r * r / 12 + n * n)
    return np.where(s > 0, s, EXACT_SCALE)


def prepare(cfg):
    """(description, logs, validate logs, specs, Problem) of a config."""
    desc = load_plant(cfg.plant, flag="plant")
    base = desc.params
    logs = [read_log(p, cfg.window, f"logs.fit[{i}]") for i, p in enumerate(cfg.fit_logs)]
    vlogs = [read_log(p, cfg.window, f"logs.validate[{i}]") for i, p in enumerate(cfg.validate_logs)]
    every = logs + vlogs
    step = every[0]["step"]
    for lg in every:
        if abs(lg["step"] - step) > 1e-9 * step:
            raise ConfigError(f"{lg['path']}: sampled every {lg['step']:.9g} s, {every[0]['path']} every {step:.9g} s; "
                              "all logs of a fit need one interval")
    sub = round(step / desc.dt)
    if sub < 1 or abs(sub * desc.dt - step) > 1e-6 * step:
        raise ConfigError(f"{every[0]['path']}: column 't': the sampling interval {step:.9g} s is not a whole multiple "
                          f"of the plant's dt = {desc.dt:g} s (plant {cfg.plant})")
    rows = max(int(round(cfg.window / step)), 1)
    n_fit = len(logs)
    specs = []
    friction_free = {p.name for p in cfg.params if p.name in model.FRICTION_NAMES}
    if friction_free and base.friction is None:
        base = dataclasses.replace(base, friction=Friction(np.zeros(3), np.zeros(3), np.zeros(3)))
    fr = base.friction
    for p in cfg.params:
        if p.name in model.FRICTION_NAMES and p.name.endswith("f1"):
            axis = p.name.split("_")[0]
            i = model.AXES.index(axis)
            if float(fr.f2[i]) <= 0 and f"{axis}_f2" not in friction_free:
                raise ConfigError(f"params.{p.name}: f1 acts through tanh(f2·v); the plant's {axis} f2 is 0, so "
                                  f"set friction.{axis} in the plant file or free {axis}_f2 too")
        logs_of = list(range(n_fit + len(vlogs))) if p.per_log else [None]
        for k in logs_of:
            start = p.start
            if start is None:
                start = _plant_value(base, p.name)
            elif start == "hoist":
                lg = every[k] if k is not None else logs[0]
                start = float(-np.median(lg["u"][:, 2]) / float(base.g))
                start = min(max(start, p.lo * 1.001), p.hi / 1.001 if math.isfinite(p.hi) else start)
            elif isinstance(start, list):
                start = start[k] if k < n_fit else float(np.mean(start))
            if not p.lo < start < p.hi:
                raise ConfigError(f"params.{p.name}.start: {start!r} (the plant file's value) lies outside the bounds "
                                  f"({p.lo:g}, {p.hi:g}); give a start")
            specs.append(model.Spec(p.name, float(start), p.lo, p.hi, k))
    if not any(p.name == "m_c" and p.per_log for p in cfg.params):
        pass
    wins = model.make_windows([{"t": lg["t"], "q": lg["q"], "u": lg["u"]} for lg in every], rows)
    res = si_sensors(cfg.resolution) if cfg.resolution is not None else list(desc.sensor_resolution)
    noise = si_sensors(cfg.noise_std) if cfg.noise_std is not None else desc.sensor_noise_std
    scale = residual_scale(res, noise)
    vel = np.maximum(np.abs(wins.dq_fd).max(axis=0), 1e-3) * 0.1
    problem = model.Problem(base, specs, wins, len(every), sub, desc.dt, scale, cfg.residual_every, vel,
                            free_start=cfg.free_start)
    return desc, logs, vlogs, specs, problem


def start_at_bound(specs, start_values) -> np.ndarray:
    """(len(specs),) bool: the (mapped) start lies within ``model.CAP_FLOOR`` × |start| of a bound.  The step
    bound counts that parameter's distance to the bound relative to the start's own, so any step that moves it
    by a fraction of its value is cut to almost nothing, and with it the whole step: on the toy problem of
    ``tests/test_fit.py`` (c started at 1e-9·(1 + 1e-6) above its 1e-9 floor) the solve stopped after 2 steps with
    every parameter at its start, reported as converged.  The release (``model.PINNED``) compares with the
    start's distance too, so it never releases it."""
    th = np.asarray(start_values, float)
    lo, hi = model.bounds(specs)
    tol = model.CAP_FLOOR * np.abs(th)
    with np.errstate(invalid="ignore"):
        return ((th - lo) <= tol) | (np.isfinite(hi) & ((hi - th) <= tol))


def _plant_value(p, name):
    if name in ("m_t", "J", "m_c"):
        return float(getattr(p, name))
    axis, k = name.split("_")
    return float(getattr(p.friction, k)[model.AXES.index(axis)])


def fit(cfg, log=print) -> dict:
    """Fit; returns a dict with everything the outputs need."""
    import jax

    jax.config.update("jax_enable_x64", True)
    desc, logs, vlogs, specs, pb = prepare(cfg)
    n_fit = len(logs)
    fit_w = (pb.windows.log < n_fit).astype(float)
    val_w = 1.0 - fit_w
    g_fit = np.array([1.0 if s.log is None or s.log < n_fit else 0.0 for s in specs])
    g_val = np.array([1.0 if s.log is not None and s.log >= n_fit else 0.0 for s in specs])
    log(f"fit: {len(logs)} logs, {int(fit_w.sum())} windows of {cfg.window:g} s, {pb.n_g} global parameters "
        f"({', '.join(s.label for s in specs)}); compiling the residual's Jacobian ...")
    t0 = time.perf_counter()
    z0 = pb.z_start()
    pb.wmask, pb.gmask = jax.numpy.asarray(fit_w), jax.numpy.asarray(g_fit)
    cost0 = pb.cost(z0, pb.zv_start())
    t_compile = time.perf_counter() - t0
    log(f"fit: compiled in {t_compile:.1f} s; start cost {cost0:.6g}; solving (Levenberg–Marquardt) ...")
    t0 = time.perf_counter()
    zg, zv, info = pb.solve(z0, None, cfg.max_steps, cfg.rtol, cfg.atol, fit_w, g_fit, release=True)
    t_solve = time.perf_counter() - t0
    cost = pb.cost(zg, zv)
    for r in info["released"]:
        log(f"fit: released {', '.join(r['params'])} (pinned at a bound) and refitted: cost {r['cost_before']:.6g} -> "
            f"{r['cost_after']:.6g} in {r['steps']} steps, " + ("kept" if r["kept"] else "not kept"))
    log(f"fit: {info['steps']} steps in {t_solve:.1f} s; cost {cost:.6g}" + ("" if info["converged"] else
                                                                             f" (not converged: {info['message']})"))
    vals_all = np.asarray(pb.values(zg))
    vals, cov, sigma2, weak, cov_rob = model.covariance(pb, zg, zv, robust=True)
    se = np.sqrt(np.maximum(np.diag(cov), 0.0))
    se_rob = np.sqrt(np.maximum(np.diag(cov_rob), 0.0))
    fit_specs = [s for s, g in zip(specs, g_fit) if g]
    stuck = start_at_bound(fit_specs, np.asarray(pb.values(jax.numpy.asarray(z0)))[g_fit > 0])
    weak_names = set()
    for ratio, vec in weak:
        for i in np.flatnonzero(np.abs(vec) > 0.3):
            weak_names.add(fit_specs[i].label)
    table = []
    for i, s in enumerate(fit_specs):
        # the larger of the two SEs: the Gauss–Newton one assumes a window's residuals independent, which its
        # logged start position (noise shared by all of its samples) breaks; the sandwich one does not
        rel = max(se[i], se_rob[i]) / abs(vals[i]) if vals[i] else math.inf
        warn = []
        if rel > REL_SE_LIMIT:
            warn.append(f"not identified: relative SE {rel:.0%} > {REL_SE_LIMIT:.0%}")
        if s.label in weak_names:
            warn.append("in a near-singular direction of JᵀJ")
        at_bound = (vals[i] <= s.lo * (1 + 1e-6) + 1e-12) or (math.isfinite(s.hi) and vals[i] >= s.hi * (1 - 1e-6))
        if at_bound:
            warn.append("at a bound")
        if stuck[i]:
            warn.append("started at a bound (within CAP_FLOOR): the step bound then holds every step near zero; "
                        "give a start inside")
        table.append({"name": s.label, "unit": model.UNITS[s.name], "start": s.start, "value": float(vals[i]),
                      "se": float(se[i]), "se_robust": float(se_rob[i]), "rel_se": float(rel), "lo": s.lo, "hi": s.hi,
                      "warning": "; ".join(warn)})
    # validation: the held-out windows, the shared globals fixed (per-log m_c and velocities estimated)
    validation = None
    if vlogs:
        validation = {}
        for label, zg_v in (("start", z0), ("fitted", zg)):
            validation[label] = windowed_error(pb, zg_v, val_w, g_val, cfg)
        log(f"fit: validation windowed RMS (σ units): start {validation['start']['rms']:.4g}, "
            f"fitted {validation['fitted']['rms']:.4g}")
    pb.wmask, pb.gmask = jax.numpy.asarray(fit_w), jax.numpy.asarray(g_fit)
    return {"desc": desc, "problem": pb, "specs": specs, "fit_specs": fit_specs, "zg": zg, "zv": zv, "z0": z0,
            "values": vals_all, "table": table, "cov": cov, "sigma2": sigma2, "cost": cost, "cost0": cost0,
            "info": info, "t_compile": t_compile, "t_solve": t_solve, "validation": validation, "logs": logs,
            "vlogs": vlogs, "n_fit": n_fit, "weak": weak}


def windowed_error(pb, zg, val_w, g_val, cfg) -> dict:
    """RMS scaled residual of the windows ``val_w`` with the globals ``zg``
    held (except those in ``g_val``: a held-out log's own m_c), the window
    velocities (and ``g_val``) estimated by Levenberg–Marquardt.  The solve
    runs on ``pb.restricted(val_w, g_val)`` (made once per masks and kept on
    ``pb``, so that the solves at the start and at the fitted values share
    its compiled Jacobian pass and solver loop)."""
    key = (tuple(np.asarray(val_w) > 0), tuple(np.asarray(g_val) > 0))
    cache = pb.__dict__.setdefault("_restricted", {})
    if key not in cache:
        cache[key] = pb.restricted(val_w, g_val)
    sub = cache[key]
    vals = np.asarray(pb.values(jax_array(zg)))
    sub.hold(vals)
    free = np.asarray(g_val) > 0
    zs = sub.z_of(vals[free]) if sub.n_g else np.zeros(0)
    zg_v, zv_v, info = sub.solve(zs, None, cfg.max_steps, cfg.rtol, cfg.atol)
    r = sub.residual_array(zg_v, zv_v)
    return {"rms": float(np.sqrt(np.mean(r * r))), "steps": info["steps"],
            "m_c": [float(v) for v in np.asarray(sub.values(jax_array(zg_v)))]}


def jax_array(x):
    import jax.numpy as jnp

    return jnp.asarray(x, jnp.float64)


def fitted_description(result):
    """The plant file's description with the fitted values (m_c: the mean
    of per-log fits, or the shared one)."""
    desc, pb = result["desc"], result["problem"]
    vals, specs = result["values"], result["specs"]
    p = pb.plant_values(vals, 0)
    mc = [v for v, s in zip(vals, specs) if s.name == "m_c" and (s.log is None or s.log < result["n_fit"])]
    params = dataclasses.replace(p, m_c=float(np.mean(mc)) if mc else float(desc.params.m_c))
    return dataclasses.replace(desc, params=params, name=f"{desc.name}_fitted",
                               description=f"fitted by cranejax fit from {len(result['logs'])} logs (base {desc.name})")
