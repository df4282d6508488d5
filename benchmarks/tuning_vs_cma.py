"""Gradient tuning (Adam through cranejax.simulate) vs CMA-ES at equal wall time, on any law.

Both optimisers start from the config's start controller, work in the same
unconstrained space z (``tuning.ParamSpace`` of the config's ``[controller]
law`` and ``[gains]``: the paper's 17 gains, or e.g. the scheduled law's 155
parameters) and minimise the same objective (``tuning.problem.loss``) on the
same fixed training batch (--batch scenarios of the config's distribution,
horizon --horizon s).  Each gets --seconds of wall time after compilation
(compile times are reported separately).  CMA-ES evaluates its whole
population as one batched (vmapped) computation per generation.

    python -m benchmarks.tuning_vs_cma --config configs/tune_exp1.toml --seconds 240 \
        --out out/tuning_vs_cma.json          # also writes out/tuning_vs_cma.png

FILE.json holds ``parameters`` (the number tuned), ``start_objective``, and
for ``gradient`` and ``cma`` a ``curve`` of [wall_seconds, best_objective_so_far]
pairs (the first is [0, start_objective]: both start at the same point) plus
their settings, compile times and per-step records (``history``);
``comparison`` gives the wall time at which the gradient run first reaches
CMA-ES's final best (``gradient_reaches_cma_best_s``, null if it never does),
the time CMA-ES took to reach it (``cma_reaches_its_best_s``) and the share
``share_of_cma_time`` = the first over the second (also over CMA-ES's whole
budget, ``share_of_cma_budget``).  With --heldout N each optimiser's best
controller is scored on N held-out scenarios over [evaluation] duration.

Uses the public API only (cranejax and tuning).
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import sys
import time

import numpy as np

from benchmarks import write_json

HERE = os.path.dirname(os.path.abspath(__file__))
CONFIG = os.path.join(os.path.dirname(HERE), "configs", "tune_exp1.toml")


def gradient_run(f, z0, ocfg, seconds, batch):
    """Adam (the config's optimizer, constant rate) on ``f(z, batch)`` for
    ``seconds`` of wall time after compilation."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    from tuning.optimize import guarded_update, make_optimizer

    vg = jax.jit(jax.value_and_grad(lambda z: f(z, batch)[0]))
    fwd = jax.jit(lambda z: f(z, batch)[0])
    z = jnp.asarray(z0)
    t0 = time.perf_counter()
    jax.block_until_ready(vg(z))
    compile_s = time.perf_counter() - t0
    jax.block_until_ready(fwd(z))
    t0 = time.perf_counter()
    jax.block_until_ready(fwd(z))
    fwd_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    jax.block_until_ready(vg(z))
    grad_s = time.perf_counter() - t0
    opt, _ = make_optimizer(ocfg, 1)
    state = opt.init(z)
    B = int(np.shape(batch.q0)[0])
    hist, best, best_z, k = [], np.inf, np.asarray(z), 0
    start = time.perf_counter()
    while time.perf_counter() - start < seconds:
        val, g = vg(z)
        val = float(val)
        if np.isfinite(val) and val < best:
            best, best_z = val, np.asarray(z)
        z, state, skipped, _ = guarded_update(opt, z, state, val, g)
        k += 1
        hist.append({"iteration": k, "wall_s": time.perf_counter() - start, "rollouts": k * B,
                     "cost": val, "best_cost": best, "skipped": skipped})
    return {"history": hist, "best_objective": best, "best_z": np.asarray(best_z, dtype=float).tolist(),
            "iterations": k, "compile_s": compile_s, "forward_s": fwd_s, "grad_s": grad_s,
            "grad_over_forward": grad_s / fwd_s}


def curve(start_objective, history):
    """[[0, J0], [wall_s, best so far], ...] of a run's per-step records."""
    out, best = [[0.0, start_objective]], start_objective
    for h in history:
        best = min(best, h["best_cost"])
        out.append([h["wall_s"], best])
    return out


def first_time(curve_, level):
    """The first wall time at which ``curve_`` is at or below ``level`` (None if never)."""
    return next((t for t, v in curve_ if v <= level), None)


def compare(grad_curve, cma_curve, cma_seconds) -> dict:
    """When the gradient run reaches CMA-ES's final best, as a share of CMA-ES's time."""
    target = cma_curve[-1][1]
    t_grad, t_cma = first_time(grad_curve, target), first_time(cma_curve, target)
    share = lambda t, total: None if t is None or not total else t / total
    return {"cma_final_best": target, "gradient_reaches_cma_best_s": t_grad, "cma_reaches_its_best_s": t_cma,
            "cma_seconds": cma_seconds, "share_of_cma_time": share(t_grad, t_cma),
            "share_of_cma_budget": share(t_grad, cma_seconds)}


def best_so_far(values) -> np.ndarray:
    """Running minimum of ``values`` (None/NaN: no value, the best so far
    stays): what a "best so far" curve must show, never rising."""
    v = np.array([np.inf if x is None or not np.isfinite(x) else x for x in values], dtype=float)
    best = np.minimum.accumulate(v)
    return np.where(np.isfinite(best), best, np.nan)


def plot(res, path):
    """Best training objective so far against wall time and against rollouts,
    from the start objective on (a running minimum: monotone by construction)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.8), layout="constrained")
    g, c = res["gradient"], res["cma"]
    ratio = g["grad_over_forward"]
    start = [{"wall_s": 0.0, "rollouts": 1, "best_cost": res["start_objective"]}]
    for ax, key, xlabel in ((axes[0], "wall_s", "wall time after compilation (s)"),
                            (axes[1], "rollouts", "rollouts (scenario simulations)")):
        a, b = start + g["history"], start + c["history"]
        ax.plot([h[key] for h in a], best_so_far([h["best_cost"] for h in a]), label="Adam (gradients)")
        if key == "rollouts":
            ax.plot([h[key] * ratio for h in a], best_so_far([h["best_cost"] for h in a]), ":", color="C0",
                    label=f"Adam, in forward-rollout cost (×{ratio:.1f})")
        ax.plot([h[key] for h in b], best_so_far([h["best_cost"] for h in b]), label=f"CMA-ES (λ = {c['popsize']})")
        ax.set_xlabel(xlabel)
        ax.set_ylabel("best training objective so far")
        ax.set_yscale("log")
        if key == "rollouts":
            ax.set_xscale("log")
        ax.grid(True, which="both", alpha=0.3)
    handles, labels = axes[1].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=3, fontsize=8, frameon=False)
    s = res["settings"]
    fig.suptitle(f"{s['law']}: equal wall time {s['seconds']:.0f} s each; B = {s['batch']} scenarios × "
                 f"{s['horizon_s']:g} s; {res['parameters']} tuned parameters")
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--config", default=CONFIG)
    p.add_argument("--seconds", type=float, default=240.0, help="wall-time budget of each optimiser, s")
    p.add_argument("--batch", type=int, default=16, help="training scenarios")
    p.add_argument("--horizon", type=float, default=10.0, help="training horizon, s")
    p.add_argument("--sigma0", type=float, default=0.3, help="CMA-ES initial step in z")
    p.add_argument("--popsize", type=int, default=0, help="CMA-ES population (0: its default)")
    p.add_argument("--heldout", type=int, default=64, help="held-out scenarios scoring the results; 0 skips")
    p.add_argument("--no-plot", action="store_true", help="skip the PNG")
    p.add_argument("--out", default="out/tuning_vs_cma.json")
    a = p.parse_args(argv)

    import jax.numpy as jnp
    import numpy as np

    import cranejax
    from tuning import config as cfgmod
    from tuning.cma_baseline import run_cma
    from tuning.evaluate import evaluate_controllers
    from tuning.problem import loss

    cfg, _ = cfgmod.load(a.config)
    space = cfgmod.param_space(cfg)
    obj = cfgmod.build_objective(cfg, duration=a.horizon, settle_time=min(cfg["cost"]["settle_time"], a.horizon / 2))
    batch = cfgmod.scenario_distribution(cfg).sample(a.batch, cfg["run"]["seed"])
    f = loss(space, obj)  # the one objective of both runs
    z0 = np.asarray(space.start(), dtype=float)
    start_objective = float(f(jnp.asarray(z0, obj.jnp_dtype), batch)[0])
    ocfg = dict(cfg["optimizer"], schedule="constant", warmup=0)
    settings = {"config": a.config, "law": cfg["controller"]["law"], "seconds": a.seconds, "batch": a.batch,
                "horizon_s": a.horizon, "dtype": obj.dtype,
                "gradient": {k: ocfg[k] for k in ("name", "learning_rate", "clip_norm")}, "cma_sigma0": a.sigma0}
    print(f"{space.size} parameters, start objective {start_objective:.4g}; gradient ...", flush=True)
    grad = gradient_run(f, jnp.asarray(z0, obj.jnp_dtype), ocfg, a.seconds, batch)
    grad["curve"] = curve(start_objective, grad["history"])
    print(f"gradient: {grad['iterations']} iterations, best {grad['best_objective']:.4g}", flush=True)
    print("cma ...", flush=True)
    cma = run_cma(space, obj, batch, z0=z0, sigma0=a.sigma0, popsize=a.popsize or None, seed=cfg["run"]["seed"],
                  max_seconds=a.seconds)
    cma = {"best_objective": cma["best_cost"], "best_z": np.asarray(cma["best_z"]).tolist(),
           "generations": len(cma["history"]), **{k: cma[k] for k in ("popsize", "compile_s", "history")}}
    cma["curve"] = curve(start_objective, cma["history"])
    print(f"cma: {cma['generations']} generations, best {cma['best_objective']:.4g}", flush=True)
    res = {"settings": settings, "parameters": space.size, "start_objective": start_objective,
           "gradient": grad, "cma": cma, "comparison": compare(grad["curve"], cma["curve"], a.seconds)}
    print(json.dumps(res["comparison"]), flush=True)
    if a.heldout:
        hcfg = copy.deepcopy(cfg)
        hcfg["evaluation"]["n"] = a.heldout
        ctrls = {"start": space.base, "gradient": space.to_controller(jnp.asarray(grad["best_z"])),
                 "CMA-ES": space.to_controller(jnp.asarray(cma["best_z"]))}
        ev = evaluate_controllers(hcfg, ctrls)
        res["heldout"] = {k: {"objective": v["objective"], "failed": v["failed"],
                              "residual_share_below_0.5deg": v["residual_swing_10s_deg"]["share_below_0.5deg"],
                              "residual_median_deg": v["residual_swing_10s_deg"]["median"],
                              "controller": cranejax.controller_to_dict(ctrls[k])} for k, v in ev.items()}
        print(json.dumps({k: {n: x for n, x in v.items() if n != "controller"} for k, v in res["heldout"].items()},
                         indent=1), flush=True)
    write_json(a.out, res, default=float)
    if not a.no_plot:
        plot(res, os.path.splitext(a.out)[0] + ".png")
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
