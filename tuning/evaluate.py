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
- the number of non-finite / failed scenarios;
- peak |τs|, |Fx|, |Fl| over the whole run of every scenario that did not fail.

``python -m tuning.evaluate`` (``tuning.cli.evaluate_main``) is the held-out
results tool: the baselines and any controller files (``heldout_moves``,
``write_results``), one table (``results_table``, markdown + JSON) and the
figures of ``tuning.report`` (swing envelope, a light and a heavy cargo's
time series).

A failed scenario has no residual swing, settling time, final error or final
m̂_c (``cranejax.metrics.summary`` gives NaN): those statistics are over the
scenarios that did not fail, None (— in ``evaluation.md``) when every one
failed.  The peak swing (up to the failure) counts for all.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor

import jax
import jax.numpy as jnp
import numpy as np

import cranejax
from cranejax import metrics
from cranejax.common import jsonio
from cranejax.common.units import DEG_PER_RAD

from . import config as cfgmod
from .figures import RESIDUAL_AFTER  # defined with the figures that use it too

RESIDUAL_BAND_DEG = 0.5
#: Final-error tolerances of the "target reached" rates: |e_θs| (deg), |e_x| (m), |e_l| (m).
TARGET_TOLERANCE = {"theta_s_deg": 0.5, "x_m": 0.01, "l_m": 0.01}

#: The harder held-out envelope (``--envelope hard``), beside a config's own (nominal) one: the
#: paper's friction at 0.5–1.5× (f1 and f3 of every axis), Table II quantisation with Table II
#: noise, a one-period measurement delay, true m_t and J ±20 % (the controllers keep 8 kg and
#: 6.8 kg·m²), cargo 0.3–4 kg, targets 20–70° / 0.3–0.7 m / 0.35–0.7 m, initial swings ±15°.
HARD_ENVELOPE = {
    "friction": True, "friction_scale": {"uniform": [0.5, 1.5]},
    "quantization": 1.0, "noise": 1.0, "delay_periods": 1,
    "m_t": {"uniform": [6.4, 9.6]}, "J": {"uniform": [5.44, 8.16]},
    "m_c": {"uniform": [0.3, 4.0]},
    "start_theta_s_deg": 0.0, "start_x": 0.0, "start_l": {"uniform": [0.3, 0.4]},
    "start_theta1_deg": {"uniform": [-15.0, 15.0]}, "start_theta2_deg": {"uniform": [-15.0, 15.0]},
    "target_theta_s_deg": {"uniform": [20.0, 70.0]}, "target_x": {"uniform": [0.3, 0.7]},
    "target_l": {"uniform": [0.35, 0.7]},
}
#: The harder envelope's held-out seed (never a tuning seed: the tune configs use 0 and 1000003).
HARD_SEED = 20261221


def hard_distribution(control_period: float = 0.005):
    """The ``ScenarioDistribution`` of ``HARD_ENVELOPE`` at ``control_period`` s (> 0: it has a delay)."""
    from .scenarios import ScenarioDistribution

    return ScenarioDistribution(control_period=control_period, **HARD_ENVELOPE)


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
    plant = cfgmod.plant(cfg)
    if plant is None:
        out = {
            "paper gains": cranejax.build_controller("proposed"),
            "LQR (1 kg nominal)": cranejax.build_controller("lqr", design_target=dist.nominal_target(), nominal_m_c=1.0),
        }
    else:  # the LQR designed on the plant file's crane, its nominal cargo, no friction; the paper's gains with its g and bounds
        m = float(plant.params.m_c)
        design = plant.params.replace(friction=None)  # m_c: the file's nominal cargo
        out = {
            "paper gains": cranejax.build_controller("proposed", **cfgmod.controller_bounds(cfg)),
            f"LQR ({m:g} kg nominal)": cranejax.build_controller("lqr", design_target=dist.nominal_target(), params=design),
        }
    if tuned is not None:
        out["tuned"] = tuned
    return out


def summarize(traj, scenarios, objective) -> dict:
    """Per-controller statistics of a held-out run (plain floats)."""
    costs, terms = objective.scenario_costs(traj, scenarios)
    t = metrics.table(traj, scenarios.plant.m_c, residual_after=RESIDUAL_AFTER)
    failed = t["failed"] > 0
    finite = np.all(np.isfinite(np.asarray(traj.q)), axis=(1, 2)) & np.isfinite(np.asarray(traj.m_hat)).all(axis=1)
    peak, res, sst = t["peak_swing_deg"], t["residual_swing_deg"], t["swing_settling_time_s"]
    st = np.stack([t[f"settling_time_{ax}_s"] for ax in AXES], axis=-1)
    fe = np.abs(np.stack([t["final_error_theta_s_deg"] / DEG_PER_RAD, t["final_error_x_m"], t["final_error_l_m"]], -1))
    m_err = np.abs(t["m_hat_error_kg"])
    costs = np.asarray(costs)
    no_pen = costs - objective.failure_penalty * failed
    tol = np.array([TARGET_TOLERANCE["theta_s_deg"] / DEG_PER_RAD, TARGET_TOLERANCE["x_m"], TARGET_TOLERANCE["l_m"]])
    within = (fe <= tol[None, :]) & ~failed[:, None]  # NaN (failed) compares False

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
                            for i, ax in enumerate(AXES)},
        "swing_settling_time_s": {"median_settled": med_settled(sst), "never": int(np.sum(np.isinf(sst)))},
        "final_error": {ax: {"mean_abs": over_ok(np.mean, fe[:, i]), "max_abs": over_ok(np.max, fe[:, i])}
                        for i, ax in enumerate(("theta_s_rad", "x_m", "l_m"))},
        "final_m_hat_error_kg": {"mean_abs": over_ok(np.mean, m_err), "max_abs": over_ok(np.max, m_err)},
        "acceptance": acceptance_stats(t, failed),
        "share_within_tolerance": {**{ax: float(np.mean(within[:, i])) for i, ax in enumerate(TARGET_TOLERANCE)},
                                   "all": float(np.mean(within.all(axis=1))), "tolerance": dict(TARGET_TOLERANCE)},
        "terms_mean": {k: float(np.mean(np.asarray(v))) for k, v in terms.items()},
        "peak_input": dict(zip(INPUTS, peak_inputs(t))),
    }


def acceptance_stats(t, failed) -> dict:
    """The acceptance measure over a batch (its ``cranejax.metrics.table`` ``t``; docs/acceptance.md):
    median arrival time and sway time after arrival (over the runs that have
    them) with the count that never do, and the share of all runs (failed ones
    count as misses) whose sway settles within ``metrics.ACCEPTANCE_WINDOW``
    of arrival."""
    arrive, sway = t["arrival_time_s"], t["sway_settling_after_arrival_s"]

    def med(x):
        ok = np.isfinite(x)
        return float(np.median(x[ok])) if ok.any() else None

    with np.errstate(invalid="ignore"):
        accepted = (sway <= metrics.ACCEPTANCE_WINDOW) & ~failed
    return {"sway_tolerance_m": metrics.SWAY_TOLERANCE, "window_s": metrics.ACCEPTANCE_WINDOW,
            "arrival_time_s": {"median": med(arrive), "never": int(np.sum(np.isinf(arrive)))},
            "sway_settling_after_arrival_s": {"median": med(sway), "never": int(np.sum(np.isinf(sway)))},
            "share_accepted": float(np.mean(accepted))}


#: Keys of ``summarize``'s "peak_input" (τs N·m, Fx N, Fl N).
INPUTS = ("tau_s_Nm", "F_x_N", "F_l_N")
#: The actuated axes of the settling times.
AXES = ("theta_s", "x", "l")


def peak_inputs(t):
    """max |u| per actuator (τs N·m, Fx N, Fl N) over time and the scenarios that did not
    fail (their ``cranejax.metrics.table`` ``t``), a list of 3 floats (None each if every one failed)."""
    ok = t["failed"] == 0
    if not ok.any():
        return [None] * 3
    return [float(t[k][ok].max()) for k in ("max_abs_tau_s", "max_abs_F_x", "max_abs_F_l")]


def evaluate_controllers(cfg, controllers: dict, scenarios=None, return_trajectories=False):
    """{label: summary} for each controller on the held-out batch."""
    scenarios = heldout_batch(cfg) if scenarios is None else scenarios
    obj = evaluation_objective(cfg)
    out, trajs = {}, {}
    # Each law is its own compiled program; XLA compiles without holding the
    # GIL, so threads let the compilations share the cores (the results do not
    # depend on it: each simulation is the same program on the same inputs).
    with ThreadPoolExecutor(max_workers=max(1, min(len(controllers), os.cpu_count() or 1))) as pool:
        done = dict(zip(controllers, pool.map(lambda c: obj.simulate(c, scenarios), controllers.values())))
    for label in controllers:
        traj = done[label]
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
        rows.append(
            (
                f"settling time {name}, median (s) [never settled]",
                lambda r, ax=ax: f"{_fmt(r['settling_time_s'][ax]['median_settled'], 2)} [{r['settling_time_s'][ax]['never']}]",
            )
        )
    rows.append(("swing settling time (0.5°), median (s) [never]",
                 lambda r: f"{_fmt(r['swing_settling_time_s']['median_settled'], 2)} [{r['swing_settling_time_s']['never']}]"))
    for ax, name, scale, unit in (("theta_s_rad", "θs", DEG_PER_RAD, "deg"), ("x_m", "x", 1000, "mm"), ("l_m", "l", 1000, "mm")):
        rows.append((f"final error abs(e_{name}), mean / max ({unit})",
                     lambda r, ax=ax, scale=scale: " / ".join(_fixed(r["final_error"][ax][k], 2, scale)
                                                              for k in ("mean_abs", "max_abs"))))
    rows.append(("final abs(m̂_c − m_c), mean / max (kg)",
                 lambda r: " / ".join(_fixed(r["final_m_hat_error_kg"][k], 3) for k in ("mean_abs", "max_abs"))))
    rows.append(
        (
            "acceptance: sway ≤ 5 mm within 5 s of arrival / arrival, median (s) [never]",
            lambda r: (
                f"{100 * r['acceptance']['share_accepted']:.1f} % / "
                f"{_fmt(r['acceptance']['arrival_time_s']['median'], 2)} [{r['acceptance']['arrival_time_s']['never']}]"
            ),
        )
    )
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


#: The held-out results table: (header, function of one ``summarize`` result).
RESULT_COLUMNS = (
    ("failed", lambda r: f"{r['failed']} of {r['n']}"),
    ("residual swing < 0.5° after 10 s", lambda r: f"{100 * r['residual_swing_10s_deg']['share_below_0.5deg']:.1f} %"),
    ("sway ≤ 5 mm within 5 s of arrival", lambda r: f"{100 * r['acceptance']['share_accepted']:.1f} %"),
    ("worst final abs(e_θs) (deg)", lambda r: _fixed(r["final_error"]["theta_s_rad"]["max_abs"], 3, DEG_PER_RAD)),
    ("worst final abs(e_x) (mm)", lambda r: _fixed(r["final_error"]["x_m"]["max_abs"], 2, 1000)),
    ("worst final abs(e_l) (mm)", lambda r: _fixed(r["final_error"]["l_m"]["max_abs"], 2, 1000)),
    ("abs(e_θs) ≤ 0.5°", lambda r: f"{100 * r['share_within_tolerance']['theta_s_deg']:.1f} %"),
    ("abs(e_x) ≤ 10 mm", lambda r: f"{100 * r['share_within_tolerance']['x_m']:.1f} %"),
    ("abs(e_l) ≤ 10 mm", lambda r: f"{100 * r['share_within_tolerance']['l_m']:.1f} %"),
    ("all three", lambda r: f"{100 * r['share_within_tolerance']['all']:.1f} %"),
    ("worst final abs(m̂c − m_c) (kg)", lambda r: _fixed(r["final_m_hat_error_kg"]["max_abs"], 3)),
    ("peak abs(τs) (N·m)", lambda r: _fixed(r["peak_input"]["tau_s_Nm"], 1)),
    ("peak abs(Fx) (N)", lambda r: _fixed(r["peak_input"]["F_x_N"], 1)),
    ("peak abs(Fl) (N)", lambda r: _fixed(r["peak_input"]["F_l_N"], 1)),
)


def results_table(results: dict) -> str:
    """The held-out results as one markdown table, a row per controller and the
    columns of ``RESULT_COLUMNS`` (final errors, m̂c and peak inputs over the
    scenarios that did not fail; — where every one failed)."""
    lines = ["| controller | " + " | ".join(h for h, _ in RESULT_COLUMNS) + " |",
             "|---|" + "---|" * len(RESULT_COLUMNS)]
    for label, r in results.items():
        lines.append(f"| {label} | " + " | ".join(f(r) for _, f in RESULT_COLUMNS) + " |")
    return "\n".join(lines) + "\n"


def heldout_moves(cfg, n, seed=None, envelope="config"):
    """(distribution, seed, scenarios): ``n`` held-out moves of the config's [scenarios]
    (``envelope="config"``) or of ``HARD_ENVELOPE`` (``"hard"``, seed ``HARD_SEED`` by default);
    ``seed`` None: the envelope's default.  Raises ``ValueError`` on a seed used for tuning."""
    if envelope == "hard":
        sim = cfg["simulation"]
        dist = hard_distribution(0.0 if sim["continuous"] else sim["control_period"])
        seed = HARD_SEED if seed is None else seed
        if seed in (cfg["run"]["seed"], cfg["evaluation"]["seed"]):
            raise ValueError(f"--seed: {seed} is a seed of the config (run.seed or evaluation.seed); the harder "
                             "envelope needs one never used for tuning or choice")
        return dist, seed, jax.tree.map(jnp.asarray, dist.scenario_set(n, seed).to_scenarios(np.arange(n)))
    dist = cfgmod.scenario_distribution(cfg)
    return dist, cfg["evaluation"]["seed"] if seed is None else seed, heldout_batch(cfg, n, seed)


def write_results(out_dir, cfg, controllers: dict, scenarios, setup: dict) -> str:
    """Simulate ``controllers`` on ``scenarios`` and write results.json (``setup`` beside the
    results), results.md (``results_table``, also returned), swing_envelope.png and
    light_heavy_timeseries.png to ``out_dir``."""
    res, trajs = evaluate_controllers(cfg, controllers, scenarios=scenarios, return_trajectories=True)
    os.makedirs(out_dir, exist_ok=True)
    jsonio.write(os.path.join(out_dir, "results.json"), {"setup": setup, "results": res})
    table = results_table(res)
    with open(os.path.join(out_dir, "results.md"), "w") as fh:
        fh.write(table)
    from .figures import light_heavy_figure, swing_envelope_figure

    swing_envelope_figure(trajs, os.path.join(out_dir, "swing_envelope.png"))
    light_heavy_figure(trajs, scenarios, os.path.join(out_dir, "light_heavy_timeseries.png"))
    return table


if __name__ == "__main__":  # python -m tuning.evaluate: the command line lives in tuning.cli
    import sys

    from tuning.cli import evaluate_main

    sys.exit(evaluate_main())
