"""Gradient tuning (Adam through cranejax.simulate) vs CMA-ES at equal wall time.

Both optimisers start from the config's start gains, work in the same
unconstrained space z (``tuning.GainSpace``) and minimise the same objective
on the same fixed training batch (B scenarios of the config's distribution,
horizon --horizon s).  Each gets --seconds of wall time after compilation
(compile times are reported separately).  CMA-ES evaluates its whole
population as one batched (vmapped) computation per generation.

Reported against wall time and against rollouts (one rollout = one scenario
simulated over the horizon; an Adam rollout also runs the backward pass, so
its cost in forward rollouts is also given, using the measured gradient /
forward time ratio).  Each optimiser's best gains are finally scored on a
held-out batch over 30 s.

    python -m benchmarks.tuning_vs_cma --config configs/tune_exp1.toml --seconds 240 \
        --out out/tuning_vs_cma.json          # also writes out/tuning_vs_cma.png

Uses the public API only (cranejax and tuning).
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import sys
import time

from benchmarks import write_json

HERE = os.path.dirname(os.path.abspath(__file__))
CONFIG = os.path.join(os.path.dirname(HERE), "configs", "tune_exp1.toml")


def adam_run(space, ctrl0, obj, batch, ocfg, seconds):
    import jax
    import jax.numpy as jnp
    import numpy as np

    from tuning.optimize import guarded_update, make_optimizer

    def J(z):
        return obj.evaluate(ctrl0.replace(gains=space.to_gains(z)), batch)[0]

    vg = jax.jit(jax.value_and_grad(J))
    fwd = jax.jit(J)
    z = jnp.asarray(space.from_gains(space.base), jnp.float32)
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
    return {"history": hist, "best_cost": best, "best_z": best_z.tolist(), "compile_s": compile_s,
            "forward_s": fwd_s, "grad_s": grad_s, "grad_over_forward": grad_s / fwd_s}


def plot(res, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    a, c = res["adam"]["history"], res["cma"]["history"]
    ratio = res["adam"]["grad_over_forward"]
    for ax, key, xlabel in ((axes[0], "wall_s", "wall time after compilation (s)"), (axes[1], "rollouts", "rollouts (scenario simulations)")):
        ax.plot([h[key] for h in a], [h["best_cost"] for h in a], label="Adam (gradients)")
        if key == "rollouts":
            ax.plot([h[key] * ratio for h in a], [h["best_cost"] for h in a], ":", color="C0",
                    label=f"Adam, in forward-rollout cost (×{ratio:.1f})")
        ax.plot([h[key] for h in c], [h["best_cost"] for h in c], label=f"CMA-ES (λ = {res['cma']['popsize']})")
        ax.set_xlabel(xlabel)
        ax.set_ylabel("best training objective so far")
        ax.set_yscale("log")
        if key == "rollouts":
            ax.set_xscale("log")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    s = res["settings"]
    fig.suptitle(f"equal wall time {s['seconds']:.0f} s each; B = {s['batch']} scenarios × {s['horizon_s']:g} s; {s['n_free']} free gains")
    fig.tight_layout()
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
    p.add_argument("--heldout", type=int, default=64, help="held-out scenarios (30 s) scoring the results; 0 skips")
    p.add_argument("--out", default="out/tuning_vs_cma.json")
    a = p.parse_args(argv)

    import jax.numpy as jnp
    import numpy as np

    import cranejax
    from tuning import config as cfgmod
    from tuning.cma_baseline import run_cma
    from tuning.evaluate import evaluate_controllers

    cfg, _ = cfgmod.load(a.config)
    space, ctrl0 = cfgmod.gain_space(cfg), cfgmod.controller(cfg)
    obj = cfgmod.build_objective(cfg, duration=a.horizon, settle_time=min(cfg["cost"]["settle_time"], a.horizon / 2))
    batch = cfgmod.scenario_distribution(cfg).sample(a.batch, cfg["run"]["seed"])
    ocfg = dict(cfg["optimizer"], schedule="constant", warmup=0)
    settings = {"config": a.config, "seconds": a.seconds, "batch": a.batch, "horizon_s": a.horizon, "n_free": space.size,
                "adam": {k: ocfg[k] for k in ("learning_rate", "clip_norm")}, "cma_sigma0": a.sigma0}
    print("adam ...", flush=True)
    adam = adam_run(space, ctrl0, obj, batch, ocfg, a.seconds)
    print(f"adam: {len(adam['history'])} iterations, best {adam['best_cost']:.4g}", flush=True)
    print("cma ...", flush=True)
    cma = run_cma(space, ctrl0, obj, batch, sigma0=a.sigma0, popsize=a.popsize or None, seed=cfg["run"]["seed"],
                  max_seconds=a.seconds)
    print(f"cma: {len(cma['history'])} generations, best {cma['best_cost']:.4g}", flush=True)
    cma["best_z"] = np.asarray(cma["best_z"]).tolist()
    res = {"settings": settings, "start_cost": adam["history"][0]["cost"], "adam": adam, "cma": cma}
    if a.heldout:
        hcfg = copy.deepcopy(cfg)
        hcfg["evaluation"]["n"] = a.heldout
        ctrls = {
            "start": cfgmod.controller(cfg),
            "Adam": cfgmod.controller(cfg, space.to_gains(jnp.asarray(adam["best_z"]))),
            "CMA-ES": cfgmod.controller(cfg, space.to_gains(jnp.asarray(cma["best_z"]))),
        }
        ev = evaluate_controllers(hcfg, ctrls)
        res["heldout"] = {k: {"objective": v["objective"], "failed": v["failed"],
                              "residual_share_below_0.5deg": v["residual_swing_10s_deg"]["share_below_0.5deg"],
                              "residual_median_deg": v["residual_swing_10s_deg"]["median"]} for k, v in ev.items()}
        for k in ("Adam", "CMA-ES"):
            res["heldout"][k]["gains"] = ctrls[k].gains.to_dict()
        print(json.dumps(res["heldout"], indent=1), flush=True)
    write_json(a.out, res, default=float)
    plot(res, os.path.splitext(a.out)[0] + ".png")
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
