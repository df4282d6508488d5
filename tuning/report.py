"""Held-out report of finished tuning runs: table (JSON + markdown) and figures.

    python -m tuning.report --run "tuned (paper estimator)=out/tune_exp1" \
        --run "tuned (integral estimator)=out/tune_exp1_integral" --out docs/tuning

For the first run's config: draws the held-out batch ([evaluation] n, seed;
never the training seed), simulates the paper's gains, the LQR and every
run's best gains over [evaluation] duration, and writes

  heldout.json, heldout.md      the comparison table (``tuning.evaluate``)
  heldout_timeseries.png        one held-out scenario, every controller
  heldout_residual_cdf.png      residual swing after 10 s: distribution
  heldout_residual_vs_mass.png  residual swing against the true mass (tuned runs)
  training_curves.png           training objective per iteration of each run
"""

from __future__ import annotations

import argparse
import os
import sys

import numpy as np

import cranejax
from cranejax.common import jsonio
from cranejax.common.units import DEG_PER_RAD

from . import config as cfgmod
from .evaluate import RESIDUAL_AFTER, baseline_controllers, evaluate_controllers, heldout_batch, markdown_table
from .optimize import read_history


def _load_run(path):
    cfg = jsonio.load(os.path.join(path, "config.json"))
    return cfg, cranejax.load_controller(os.path.join(path, "best_gains.json"))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--run", action="append", required=True, metavar="LABEL=DIR", help="a finished run (repeatable)")
    p.add_argument("--n", type=int, default=0, help="held-out scenarios (default: the first run's [evaluation] n)")
    p.add_argument("--out", required=True, help="output folder")
    a = p.parse_args(argv)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs = {}
    for item in a.run:
        label, _, path = item.partition("=")
        runs[label] = (path,) + _load_run(path)
    cfg0 = next(iter(runs.values()))[1]
    if a.n:
        cfg0["evaluation"]["n"] = a.n
    scen = heldout_batch(cfg0)
    ctrls = baseline_controllers(cfg0)
    for label, (_, cfg, ctrl) in runs.items():
        ctrls[label] = ctrl
    res, trajs = evaluate_controllers(cfg0, ctrls, scenarios=scen, return_trajectories=True)
    os.makedirs(a.out, exist_ok=True)
    info = {"n": int(np.shape(scen.q0)[0]), "seed": cfg0["evaluation"]["seed"], "duration_s": cfg0["evaluation"]["duration"],
            "distribution": cfgmod.scenario_distribution(cfg0).to_dict(),
            "runs": {k: {"dir": v[0], "controller": v[1]["controller"], "gains": cranejax.controller_to_dict(v[2])} for k, v in runs.items()}}
    jsonio.write(os.path.join(a.out, "heldout.json"), {"setup": info, "results": res}, default=str)
    with open(os.path.join(a.out, "heldout.md"), "w") as fh:
        fh.write(markdown_table(res))
    print(markdown_table(res))

    m = np.asarray(scen.plant.m_c)
    sw0 = np.max(np.abs(np.asarray(scen.q0)[:, 3:]), axis=1)
    # a representative hard scenario: light cargo, large initial swing
    hard = np.argsort(-(sw0 / sw0.max() - m / m.max()))[0]
    t = np.asarray(next(iter(trajs.values())).t)
    fig, axes = plt.subplots(3, 2, figsize=(12, 9), sharex=True)
    names = [("θs (deg)", 0, DEG_PER_RAD), ("x (m)", 1, 1), ("l (m)", 2, 1), ("θ1 (deg)", 3, DEG_PER_RAD), ("θ2 (deg)", 4, DEG_PER_RAD)]
    for label, tr in trajs.items():
        q = np.asarray(tr.q)[hard]
        for k, (nm, i, sc) in enumerate(names):
            axes.flat[k].plot(t, q[:, i] * sc, label=label)
        axes.flat[5].plot(t, np.asarray(tr.m_hat)[hard], label=label)
    for k, (nm, _, _) in enumerate(names):
        axes.flat[k].set_ylabel(nm)
    axes.flat[5].axhline(m[hard], color="k", ls=":", lw=1, label="true m_c")
    axes.flat[5].set_ylabel("m̂_c (kg)")
    for ax in axes.flat:
        ax.grid(alpha=0.3)
    axes.flat[3].set_ylim(-20, 20)
    axes.flat[4].set_ylim(-20, 20)
    axes[2, 0].set_xlabel("t (s)")
    axes[2, 1].set_xlabel("t (s)")
    axes.flat[5].legend(fontsize=7)
    fig.suptitle(f"held-out scenario {hard}: m_c = {m[hard]:.2f} kg, θ1(0) = {np.asarray(scen.q0)[hard, 3] * DEG_PER_RAD:.1f}°, "
                 f"θ2(0) = {np.asarray(scen.q0)[hard, 4] * DEG_PER_RAD:.1f}° (5 ms sampled control; failed runs freeze)")
    fig.tight_layout()
    fig.savefig(os.path.join(a.out, "heldout_timeseries.png"), dpi=110)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    for label, tr in trajs.items():
        s = np.asarray(cranejax.metrics.summary(tr, RESIDUAL_AFTER)["residual_swing"]) * DEG_PER_RAD
        r = np.sort(s[~np.isnan(s)])  # a failed run has none (NaN): it counts as above every x
        ax.step(np.maximum(r, 1e-4), np.arange(1, r.size + 1) / s.size, where="post", label=label)
    ax.axvline(0.5, color="k", ls=":", lw=1)
    ax.axhline(0.95, color="k", ls=":", lw=1)
    ax.set_xscale("log")
    _finish(fig, ax, os.path.join(a.out, "heldout_residual_cdf.png"),
            "residual swing after 10 s, max(|θ1|, |θ2|) (deg; failed runs count as above any value)",
            "share of held-out scenarios ≤ x")

    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    for label in runs:
        tr = trajs[label]
        q = np.asarray(tr.q)
        after = t >= RESIDUAL_AFTER
        r1 = np.abs(q[:, after, 3]).max(axis=1) * DEG_PER_RAD
        r2 = np.abs(q[:, after, 4]).max(axis=1) * DEG_PER_RAD
        ax.scatter(m, r1, s=10, marker="o", label=f"{label}: θ1 (radial)")
        ax.scatter(m, r2, s=10, marker="x", label=f"{label}: θ2 (tangential)")
    ax.axhline(0.5, color="k", ls=":", lw=1)
    ax.set_yscale("log")
    _finish(fig, ax, os.path.join(a.out, "heldout_residual_vs_mass.png"), "true cargo mass m_c (kg)",
            "residual swing after 10 s (deg)", legend_size=7)

    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    for label, (path, _, _) in runs.items():
        h = [r for r in read_history(os.path.join(path, "history.jsonl")) if not r.get("final")]
        ax.semilogy([r["iteration"] for r in h], [r["cost"] if r["cost"] is not None else np.nan for r in h], label=label)
        changes = [r["iteration"] for i, r in enumerate(h) if i and r["stage"] != h[i - 1]["stage"]]
        for c in changes:
            ax.axvline(c, color="grey", lw=0.8, ls=":")
    _finish(fig, ax, os.path.join(a.out, "training_curves.png"),
            "iteration (dotted: curriculum stage changes, longer horizon)", "training objective")
    return 0


def _finish(fig, ax, path, xlabel, ylabel, legend_size=8):
    """Label, grid and legend one-axes figure ``fig`` and write it to ``path``."""
    import matplotlib.pyplot as plt

    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=legend_size)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    sys.exit(main())
