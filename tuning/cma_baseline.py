"""Derivative-free baseline: CMA-ES (the ``cma`` package) on the same objective.

The search runs in the same unconstrained space z as the gradient tuner
(``ParamSpace``, any law's parameters), from the same start, on the same
objective (``tuning.problem.loss``).  Each generation's whole population is
evaluated as **one** batched computation: ``jax.vmap`` over the population of
the objective (which itself vmaps over the scenario batch), so P candidates ×
B scenarios are P·B rollouts in one compiled XLA call.  Non-finite costs are
replaced by ``BAD_COST`` (CMA-ES ranks, so any large number works).
"""

from __future__ import annotations

import time

import jax
import jax.numpy as jnp
import numpy as np

from .problem import loss

BAD_COST = 1e12


def population_objective(space, objective, scenarios):
    """Jitted zs (P, n) -> J (P,): the objective of every candidate, one call."""
    f = loss(space, objective)
    return jax.jit(jax.vmap(lambda z: f(z, scenarios)[0]))


def run_cma(space, objective, scenarios, *, z0=None, sigma0=0.3, popsize=None, seed=0,
            max_seconds=None, max_generations=None, callback=None):
    """Minimise the objective by CMA-ES.

    Args:
      space, objective, scenarios: as for the gradient tuner (``space.base``
        supplies the law and its options).
      z0: start (default ``space.start()``); sigma0: initial step in z
        (with the "exp" transform 0.3 ≈ ±30 % per gain; a signed parameter
        moves by 0.3·max(|start|, scale_floor)).
      popsize: λ (default CMA's 4 + ⌊3 ln n⌋).
      seed: CMA's random seed (+1: cma treats 0 as "random").
      max_seconds: wall-time budget (compilation excluded, reported separately).
      max_generations: generation budget.
      callback(record): called after every generation.

    Returns dict(best_z, best_cost, history=[{generation, evaluations,
    rollouts, wall_s, best_cost, mean_cost, sigma}], compile_s, popsize).
    """
    import cma

    z0 = space.start() if z0 is None else np.asarray(z0, dtype=float)
    opts = {"seed": int(seed) + 1, "verbose": -9}
    if popsize:
        opts["popsize"] = int(popsize)
    es = cma.CMAEvolutionStrategy(np.asarray(z0, dtype=float), float(sigma0), opts)
    P = es.popsize
    f = population_objective(space, objective, scenarios)
    dtype = objective.jnp_dtype
    t0 = time.perf_counter()
    jax.block_until_ready(f(jnp.asarray(np.tile(z0, (P, 1)), dtype)))  # compile
    compile_s = time.perf_counter() - t0
    B = int(np.shape(scenarios.q0)[0])
    best_z, best_cost = np.asarray(z0, dtype=float), np.inf
    history = []
    start = time.perf_counter()
    gen = 0
    while not es.stop():
        if max_generations is not None and gen >= max_generations:
            break
        if max_seconds is not None and time.perf_counter() - start >= max_seconds:
            break
        X = es.ask()
        vals = np.asarray(f(jnp.asarray(np.stack(X), dtype)), dtype=float)
        vals = np.where(np.isfinite(vals), vals, BAD_COST)
        es.tell(X, vals.tolist())
        i = int(np.argmin(vals))
        if vals[i] < best_cost:
            best_cost, best_z = float(vals[i]), np.asarray(X[i], dtype=float)
        gen += 1
        rec = {"generation": gen, "evaluations": gen * P, "rollouts": gen * P * B,
               "wall_s": time.perf_counter() - start, "best_cost": best_cost,
               "mean_cost": float(np.mean(vals)), "sigma": float(es.sigma)}
        history.append(rec)
        if callback is not None:
            callback(rec)
    return {"best_z": best_z, "best_cost": best_cost, "history": history, "compile_s": compile_s, "popsize": P}
