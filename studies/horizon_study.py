"""Gradient norm against horizon, and which remedies for exploding gradients help.

Part 1 (``gradient_norms``): for horizons H (default 1, 2, 4, 8, 15, 30 s) and
one or more gain sets, the norm of ∇_z J of the batch objective and the
per-scenario gradient norms (``jax.jacrev`` of the per-scenario costs), with
the integral terms of a config's objective (∫ swing², ∫ errors², ∫ effort …;
window and end-point terms off), so a longer horizon only adds time.  Gain sets: the config's start, any --gains, and
``--light`` (the start with the slew and trolley virtual damping φ scaled by
0.3: stable but lightly damped, large nonlinear swings).

Part 2 (``remedies``): short tuning runs from the same start, same batch,
same learning rate and iteration count, differing only in the remedy:

- ``full_noclip``: the full horizon (default 30 s), no clipping;
- ``full_clip``:   the full horizon, gradient clipped to global norm 1;
- ``trunc_clip``:  a truncated horizon (default 10 s), clipped;
- ``curriculum``:  horizons 4 s → 10 s → full, clipped (settling-phase curriculum).

Each run's best gains are then scored on the held-out set over 30 s.

    python -m studies.horizon_study --config configs/tune_exp1.toml \
        --gains out/tune_exp1/best_gains.json --out docs/tuning/horizon_study.json

Writes the JSON and a PNG next to it.
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import sys
import tempfile
import time

import jax
import jax.numpy as jnp
import numpy as np

import cranejax
from cranejax.common import cache, jsonio
from tuning import config as cfgmod
from tuning.evaluate import evaluate_controllers, heldout_batch
from tuning.optimize import Tuner, read_history


def gradient_norms(cfg, gain_sets: dict, horizons, batch_size=16, seed=None, settle_time=10.0):
    """[{label, horizon_s, objective, grad_norm, per_scenario_grad_norm_median/max, time_s}].

    The objective is the config's integral terms only (swing_ise,
    position_ise, effort, saturation, cable_margin; the window and end-point
    terms swing_residual, final_error, mass_error, swing_peak, effort_peak
    set to 0), so that a longer horizon only adds time to the same integrals."""
    space = cfgmod.param_space(cfg)
    batch = cfgmod.scenario_distribution(cfg).sample(batch_size, cfg["run"]["seed"] if seed is None else seed)
    out = []
    for H in horizons:
        obj = cfgmod.build_objective(cfg, duration=H, settle_time=settle_time)
        w = dict(obj.weights)
        for k in ("swing_residual", "final_error", "mass_error", "swing_peak", "effort_peak"):
            w[k] = 0.0
        obj = obj.replace(weights=w)

        def costs(z):
            traj = obj.simulate(space.to_controller(z), batch)
            return obj.scenario_costs(traj, batch)[0]

        jac = jax.jit(jax.jacrev(costs))
        val = jax.jit(costs)
        for label, gains in gain_sets.items():
            z = jnp.asarray(space.from_controller(space.base.replace(gains=gains)), jnp.float32)
            t0 = time.perf_counter()
            J = np.asarray(jax.block_until_ready(jac(z)))  # (B, n)
            c = np.asarray(val(z))
            dt_ = time.perf_counter() - t0
            g = J.mean(axis=0)  # ∇ of the mean objective
            per = np.linalg.norm(J, axis=1)
            out.append({"label": label, "horizon_s": H, "objective": float(np.mean(c)),
                        "grad_norm": float(np.linalg.norm(g)),
                        "per_scenario_grad_norm_median": float(np.median(per)),
                        "per_scenario_grad_norm_max": float(np.max(per)),
                        "non_finite_entries": int(np.sum(~np.isfinite(J))), "time_s": dt_})
            print(json.dumps(out[-1]), flush=True)
    return out


REMEDIES = ("full_noclip", "full_clip", "trunc_clip", "curriculum")
#: how the figure names each remedy
REMEDY_LABELS = {"full_noclip": "full horizon,\nno clipping", "full_clip": "full horizon,\nclipped",
                 "trunc_clip": "truncated horizon,\nclipped", "curriculum": "curriculum,\nclipped"}


def remedy_config(cfg, name, iterations, batch_size, full, trunc):
    c = copy.deepcopy(cfg)
    c["run"]["iterations"] = iterations
    c["run"]["progress"] = False
    c["scenarios"]["batch_size"] = batch_size
    c["evaluation"]["n"] = 0
    c["optimizer"]["schedule"] = "constant"
    settle = cfg["cost"]["settle_time"]
    if name == "full_noclip":
        c["optimizer"]["clip_norm"] = 0.0
        c["curriculum"]["stages"] = [{"from": 0, "duration": full, "settle_time": settle}]
    elif name == "full_clip":
        c["optimizer"]["clip_norm"] = 1.0
        c["curriculum"]["stages"] = [{"from": 0, "duration": full, "settle_time": settle}]
    elif name == "trunc_clip":
        c["optimizer"]["clip_norm"] = 1.0
        c["curriculum"]["stages"] = [{"from": 0, "duration": trunc, "settle_time": min(settle, trunc / 2)}]
    elif name == "curriculum":
        c["optimizer"]["clip_norm"] = 1.0
        n1, n2 = iterations // 3, 2 * iterations // 3
        c["curriculum"]["stages"] = [{"from": 0, "duration": 4.0, "settle_time": 2.0},
                                     {"from": n1, "duration": trunc, "settle_time": min(settle, trunc / 2)},
                                     {"from": n2, "duration": full, "settle_time": settle}]
    else:
        raise ValueError(name)
    return c


def remedies(cfg, iterations=40, batch_size=16, full=30.0, trunc=10.0, n_heldout=64, names=REMEDIES, workdir=None):
    """Run the remedy variants; returns {name: {history, heldout, wall_s}}."""
    workdir = workdir or tempfile.mkdtemp(prefix="horizon_study_")
    out = {}
    heldout_cfg = copy.deepcopy(cfg)
    heldout_cfg["evaluation"]["n"] = n_heldout
    scen = heldout_batch(heldout_cfg)
    for name in names:
        c = remedy_config(cfg, name, iterations, batch_size, full, trunc)
        t0 = time.perf_counter()
        tuner = Tuner(c, os.path.join(workdir, name), progress=False)
        res = tuner.run()
        wall = time.perf_counter() - t0
        hist = [r for r in read_history(os.path.join(workdir, name, "history.jsonl")) if not r.get("final")]
        best = cranejax.load_controller(res["best_gains"])
        ev = evaluate_controllers(heldout_cfg, {name: best}, scenarios=scen)[name]
        out[name] = {
            "wall_s": wall,
            "iterations": iterations,
            "train_cost": [r["cost"] for r in hist],
            "grad_norm": [r["grad_norm"] for r in hist],
            "duration": [r["duration"] for r in hist],
            "n_failed": [r["n_failed"] for r in hist],
            "cost_jumps_over_2x": int(
                sum(1 for a, b in zip(hist, hist[1:]) if a["cost"] and b["cost"] and b["cost"] > 2 * a["cost"])
            ),
            "heldout_objective": ev["objective"],
            "heldout_failed": ev["failed"],
            "heldout_residual_share_below_0.5deg": ev["residual_swing_10s_deg"]["share_below_0.5deg"],
            "heldout_residual_median_deg": ev["residual_swing_10s_deg"]["median"],
            "best_gains": cranejax.controller_to_dict(best),
        }
        print(name, json.dumps({k: v for k, v in out[name].items() if not isinstance(v, list)}), flush=True)
    return out


def plot(study, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3 if study.get("remedies") else 1, figsize=(15 if study.get("remedies") else 5.5, 5.2),
                             layout="constrained")
    axes = np.atleast_1d(axes)
    ax = axes[0]
    labels = sorted({r["label"] for r in study["gradient_norms"]})
    for lab in labels:
        rows = [r for r in study["gradient_norms"] if r["label"] == lab]
        H = [r["horizon_s"] for r in rows]
        ax.loglog(H, [r["grad_norm"] for r in rows], "o-", label=f"{lab}: ‖∇J‖ (batch mean)")
        ax.loglog(H, [r["per_scenario_grad_norm_max"] for r in rows], "s--", alpha=0.6, label=f"{lab}: max per-scenario")
    ax.set_xlabel("horizon (s)")
    ax.set_ylabel("gradient norm (w.r.t. z)")
    ax.set_title("gradient norm vs horizon")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.15), frameon=False)
    if study.get("remedies"):
        ax = axes[1]
        for name, r in study["remedies"].items():
            c = np.asarray([np.nan if v is None else v for v in r["train_cost"]], dtype=float)
            ax.semilogy(c, label=REMEDY_LABELS.get(name, name).replace("\n", " "))
        ax.set_xlabel("iteration")
        ax.set_ylabel("training objective (its own horizon)")
        ax.set_title("training curves")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.15), frameon=False, ncol=2)
        ax = axes[2]
        names = list(study["remedies"])
        vals = [study["remedies"][n]["heldout_objective"] for n in names]
        ax.bar([REMEDY_LABELS.get(n, n) for n in names], vals, color="C0")
        for i, n in enumerate(names):
            share = study["remedies"][n]["heldout_residual_share_below_0.5deg"]
            ax.text(i, vals[i], f"{vals[i]:.2f}\n{100 * share:.0f}% <0.5°", ha="center", va="bottom", fontsize=8)
        ax.set_ylim(0, 1.25 * max(vals))
        ax.set_ylabel("held-out objective, 30 s (lower is better)")
        ax.set_title("after equal iterations")
        ax.tick_params(axis="x", labelsize=8)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m studies.horizon_study", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--config", required=True)
    p.add_argument("--gains", nargs="*", default=[], metavar="LABEL=FILE.json",
                   help="extra gain sets to measure (the config's start gains are always included)")
    p.add_argument("--horizons", nargs="+", type=float, default=[1, 2, 4, 8, 15, 30])
    p.add_argument("--batch", type=int, default=16)
    p.add_argument("--remedy-iterations", type=int, default=40, help="0 skips part 2")
    p.add_argument("--remedy-batch", type=int, default=16)
    p.add_argument("--full", type=float, default=30.0, help="full horizon of the remedy runs, s")
    p.add_argument("--trunc", type=float, default=10.0, help="truncated horizon of the remedy runs, s")
    p.add_argument("--heldout", type=int, default=64, help="held-out scenarios scoring the remedy runs")
    p.add_argument("--light", type=float, default=0.3, help="φ scale of the lightly damped gain set (0: omit)")
    p.add_argument("--reuse-remedies", metavar="JSON", help="take part 2 from an earlier study's JSON")
    p.add_argument("--out", required=True, help="JSON path (PNG written beside it)")
    a = p.parse_args(argv)
    cache.start(p.prog, p.error)  # the persistent compilation cache, as every command line
    cfg, _ = cfgmod.load(a.config)
    sets = {"start": cfgmod.initial_gains(cfg)}
    if a.light:
        d = sets["start"].to_dict()
        d["phi"] = [d["phi"][0] * a.light, d["phi"][1] * a.light, d["phi"][2]]
        sets[f"light (φ×{a.light:g})"] = cranejax.Gains.from_dict(d)
    for item in a.gains:
        label, _, path = item.partition("=")
        sets[label if path else "tuned"] = cranejax.load_controller(path or label).gains  # gains or controller file
    study = {"config": a.config, "batch": a.batch, "gradient_norms": gradient_norms(cfg, sets, a.horizons, a.batch)}
    if a.reuse_remedies:
        study["remedies"] = jsonio.load(a.reuse_remedies)["remedies"]
    elif a.remedy_iterations:
        study["remedies"] = remedies(cfg, a.remedy_iterations, a.remedy_batch, a.full, a.trunc, a.heldout)
    jsonio.write(a.out, study)
    plot(study, os.path.splitext(a.out)[0] + ".png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
