"""Held-out evaluation: paper gains vs LQR vs the tuned controller on unseen scenarios.

``evaluate_controllers`` simulates each controller on one held-out batch
(drawn from the config's distribution with a seed the tuner never uses) over
the full horizon (default 30 s) and reports, per controller:

- the objective (the config's weights and aggregation; settle time 10 s) and
  the same without the failure penalty;
- peak swing, residual swing after 10 s (max |θ1|,|θ2| for t ≥ 10 s) — median,
  95th percentile, worst, and the share of scenarios under 0.5° (a failed
  scenario never counts as under, whatever its frozen swing);
- settling times per axis (θs, x, l; 2 % band, ``cranejax.metrics``) and of
  the swing (0.5° band): median over the scenarios that settle, and the count
  that did not fail and never settle;
- final errors |e_i(T)| (mean and worst), final m̂_c error |m̂_c(T) − m_c|;
- the number of non-finite / failed scenarios.

A failed scenario has no residual swing, settling time, final error or final
m̂_c (``cranejax.metrics.summary`` gives NaN): those statistics are over the
scenarios that did not fail, None (— in ``evaluation.md``) when every one
failed.  The peak swing (up to the failure) counts for all.
"""

from __future__ import annotations

import os

import jax.numpy as jnp
import numpy as np

import cranejax
from cranejax import metrics
from cranejax.common.units import DEG_PER_RAD
from cranejax.common import jsonio

from . import config as cfgmod

RESIDUAL_AFTER = 10.0
RESIDUAL_BAND_DEG = 0.5


def heldout_batch(cfg, n=None, seed=None):
    """The held-out scenario batch of a config ([evaluation] n and seed)."""
    ev = cfg["evaluation"]
    n = n or ev["n"] or 128
    seed = ev["seed"] if seed is None else seed
    if seed == cfg["run"]["seed"]:
        raise ValueError("evaluation.seed must differ from run.seed (the held-out set must not be the training set)")
    return cfgmod.scenario_distribution(cfg).sample(n, seed)


def _record_every(cfg):
    """The simulator's default recording interval for the config's time settings."""
    return cfgmod.time_settings(cfg, cfg["evaluation"]["duration"], "evaluation.duration", record_every=None).record_every


def evaluation_objective(cfg):
    ev = cfg["evaluation"]
    return cfgmod.build_objective(cfg, duration=ev["duration"], settle_time=ev["settle_time"]).replace(
        record_every=_record_every(cfg), aggregate="mean")


def baseline_controllers(cfg, tuned=None) -> dict:
    """{label: controller}: the paper's law with the paper's gains (faithful
    options), the LQR designed on the nominal 1 kg plant, and ``tuned`` (a
    controller, e.g. ``cranejax.load_controller(best_gains.json)``) if given."""
    dist = cfgmod.scenario_distribution(cfg)
    out = {
        "paper gains": cranejax.build_controller("proposed"),
        "LQR (1 kg nominal)": cranejax.build_controller("lqr", design_target=dist.nominal_target(), nominal_m_c=1.0),
    }
    if tuned is not None:
        out["tuned"] = tuned
    return out


def summarize(traj, scenarios, objective) -> dict:
    """Per-controller statistics of a held-out run (plain floats)."""
    costs, terms = objective.scenario_costs(traj, scenarios)
    s = metrics.summary(traj, residual_after=RESIDUAL_AFTER)
    failed = np.asarray(traj.failed)
    finite = np.all(np.isfinite(np.asarray(traj.q)), axis=(1, 2)) & np.isfinite(np.asarray(traj.m_hat)).all(axis=1)
    peak = np.asarray(s["peak_swing"]) * DEG_PER_RAD
    res = np.asarray(s["residual_swing"]) * DEG_PER_RAD
    st = np.asarray(s["settling_time"])
    sst = np.asarray(s["swing_settling_time"])
    fe = np.abs(np.asarray(s["final_error"]))
    m_err = np.abs(np.asarray(s["final_m_hat"]) - np.asarray(scenarios.plant.m_c))
    costs = np.asarray(costs)
    no_pen = costs - objective.failure_penalty * failed

    def med_settled(x):
        ok = np.isfinite(x)
        return float(np.median(x[ok])) if ok.any() else None

    def over_ok(stat, x):  # x over the scenarios that did not fail (NaN for failed ones); None if none
        x = x[~np.isnan(x)]
        return float(stat(x)) if x.size else None

    return {
        "n": int(costs.shape[0]),
        "objective": float(np.mean(costs)),
        "objective_no_penalty": float(np.mean(no_pen)),
        "objective_median": float(np.median(costs)),
        "failed": int(failed.sum()),
        "non_finite": int((~finite).sum()),
        "peak_swing_deg": {"median": float(np.median(peak)), "max": float(np.max(peak))},
        "residual_swing_10s_deg": {"median": over_ok(np.median, res), "p95": over_ok(lambda v: np.percentile(v, 95), res),
                                   "max": over_ok(np.max, res),
                                   "share_below_0.5deg": float(np.mean((res < RESIDUAL_BAND_DEG) & ~failed))},
        "settling_time_s": {ax: {"median_settled": med_settled(st[:, i]), "never": int(np.sum(np.isinf(st[:, i])))}
                            for i, ax in enumerate(("theta_s", "x", "l"))},
        "swing_settling_time_s": {"median_settled": med_settled(sst), "never": int(np.sum(np.isinf(sst)))},
        "final_error": {ax: {"mean_abs": over_ok(np.mean, fe[:, i]), "max_abs": over_ok(np.max, fe[:, i])}
                        for i, ax in enumerate(("theta_s_rad", "x_m", "l_m"))},
        "final_m_hat_error_kg": {"mean_abs": over_ok(np.mean, m_err), "max_abs": over_ok(np.max, m_err)},
        "terms_mean": {k: float(np.mean(np.asarray(v))) for k, v in terms.items()},
    }


def evaluate_controllers(cfg, controllers: dict, scenarios=None, return_trajectories=False):
    """{label: summary} for each controller on the held-out batch."""
    scenarios = heldout_batch(cfg) if scenarios is None else scenarios
    obj = evaluation_objective(cfg)
    out, trajs = {}, {}
    for label, ctrl in controllers.items():
        traj = obj.simulate(ctrl, scenarios)
        out[label] = summarize(traj, scenarios, obj)
        if return_trajectories:
            trajs[label] = traj
    return (out, trajs) if return_trajectories else out


def _fmt(x, nd=3):
    if x is None:
        return "—"
    if isinstance(x, float) and (abs(x) >= 1e4 or (0 < abs(x) < 1e-3)):
        return f"{x:.2e}"
    return f"{x:.{nd}f}" if isinstance(x, float) else str(x)


def _fixed(x, nd, scale=1.0):
    """``x * scale`` with ``nd`` decimals; — when not available (None)."""
    return "—" if x is None else f"{x * scale:.{nd}f}"


def markdown_table(results: dict) -> str:
    """A markdown table (one column per controller) of ``evaluate_controllers``' output."""
    labels = list(results)
    rows = [
        ("held-out objective (mean)", lambda r: _fmt(r["objective"], 3)),
        ("… without failure penalty", lambda r: _fmt(r["objective_no_penalty"], 3)),
        ("failed / non-finite scenarios", lambda r: f"{r['failed']} / {r['non_finite']} of {r['n']}"),
        ("peak swing, median / max (deg)", lambda r: f"{r['peak_swing_deg']['median']:.2f} / {r['peak_swing_deg']['max']:.2f}"),
        ("residual swing after 10 s, median / p95 / max (deg)",
         lambda r: " / ".join(_fixed(r["residual_swing_10s_deg"][k], 3) for k in ("median", "p95", "max"))),
        ("share with residual swing < 0.5°", lambda r: f"{100 * r['residual_swing_10s_deg']['share_below_0.5deg']:.1f} %"),
    ]
    for ax, name in (("theta_s", "θs"), ("x", "x"), ("l", "l")):
        rows.append((f"settling time {name}, median (s) [never settled]",
                     lambda r, ax=ax: f"{_fmt(r['settling_time_s'][ax]['median_settled'], 2)} [{r['settling_time_s'][ax]['never']}]"))
    rows.append(("swing settling time (0.5°), median (s) [never]",
                 lambda r: f"{_fmt(r['swing_settling_time_s']['median_settled'], 2)} [{r['swing_settling_time_s']['never']}]"))
    for ax, name, scale, unit in (("theta_s_rad", "θs", DEG_PER_RAD, "deg"), ("x_m", "x", 1000, "mm"), ("l_m", "l", 1000, "mm")):
        rows.append((f"final error abs(e_{name}), mean / max ({unit})",
                     lambda r, ax=ax, scale=scale: " / ".join(_fixed(r["final_error"][ax][k], 2, scale)
                                                              for k in ("mean_abs", "max_abs"))))
    rows.append(("final abs(m̂_c − m_c), mean / max (kg)",
                 lambda r: " / ".join(_fixed(r["final_m_hat_error_kg"][k], 3) for k in ("mean_abs", "max_abs"))))
    lines = ["| metric | " + " | ".join(labels) + " |", "|---|" + "---|" * len(labels)]
    for name, f in rows:
        lines.append(f"| {name} | " + " | ".join(f(results[l]) for l in labels) + " |")
    return "\n".join(lines) + "\n"


def write_evaluation(results: dict, out_dir) -> None:
    """``evaluate_controllers``' output as ``out_dir``/evaluation.json (strict
    JSON: null where not available) and evaluation.md (—)."""
    jsonio.write(os.path.join(out_dir, "evaluation.json"), results)
    with open(os.path.join(out_dir, "evaluation.md"), "w") as fh:
        fh.write(markdown_table(results))


def evaluate_run(cfg, gains_path, out_dir) -> dict:
    """Held-out check of a finished run (its controller file ``gains_path``):
    writes evaluation.json/.md to ``out_dir``."""
    res = evaluate_controllers(cfg, baseline_controllers(cfg, cranejax.load_controller(gains_path)))
    write_evaluation(res, out_dir)
    return {k: {"objective": v["objective"], "failed": v["failed"],
                "share_residual_below_0.5deg": v["residual_swing_10s_deg"]["share_below_0.5deg"]} for k, v in res.items()}
