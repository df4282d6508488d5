"""The tuning problem every optimiser solves: z ↦ J(z) on a scenario batch.

``loss(space, objective)`` is the one function from the unconstrained
parameters z (``ParamSpace``) to the objective (``Objective``) of the
controller ``space.to_controller(z)`` on a scenario batch.  The gradient
tuner (``tuning.optimize.Tuner``, ``jax.value_and_grad`` of it), CMA-ES
(``tuning.cma_baseline``, ``jax.vmap`` of it over the population) and
``benchmarks.tuning_vs_cma`` (both, on one batch) all call it, so they
optimise the same space and objective by construction.
"""

from __future__ import annotations

import jax.numpy as jnp


def loss(space, objective):
    """f(z, scenarios) -> (J, aux): J the objective of ``space.to_controller(z)``
    on the batch (scalar), aux = {"terms": {term: batch mean}, "n_failed":
    number of failed scenarios}.  Pure and traceable (jit, grad, vmap)."""

    def f(z, scenarios):
        J, aux = objective.evaluate(space.to_controller(z), scenarios)
        return J, {"terms": {k: jnp.mean(v) for k, v in aux["terms"].items()}, "n_failed": jnp.sum(aux["failed"])}

    return f
