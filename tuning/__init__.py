"""Gain tuning for cranejax by gradients through batched closed-loop rollouts.

Uses the simulator only through its public API (``cranejax.simulate``,
``cranejax.Gains``, ``cranejax.metrics`` …).  Pieces, bottom up::

    ParamSpace                constraints: unconstrained z ↔ a valid controller (its PARAMS: positive/signed, bounds, frozen)
    costs.*, Objective        documented differentiable cost terms, mean/CVaR/worst aggregation
    loss                      z ↦ J(space.to_controller(z)) on a batch: the one objective of every optimiser
    ScenarioDistribution      the scenario family, in the core's factor vocabulary (cranejax.sim.factors: m_c, start_*_deg, ...)
    Tuner                     optax loop: clipping, schedules, non-finite guard, history, resume
    run_cma                   CMA-ES baseline (population evaluated as one batch)
    evaluate_controllers      held-out comparison (paper gains vs LQR vs tuned;
                              python -m tuning.evaluate: results table + figures)
    report                    held-out table and figures of finished runs (python -m tuning.report)

The command line is ``cranejax tune --config FILE.toml --out DIR [--resume]``
(``tuning.cli``); see configs/tune_exp1.toml and docs/tuning.md.  The studies
built on these pieces (the main job, the horizon study, the linear bounds, the
dither search) are scripts in the ``studies`` package beside this one.
"""

from typing import TYPE_CHECKING

from cranejax.common import lazy

if TYPE_CHECKING:  # the public names, imported on first use (cranejax.common.lazy)
    from .cma_baseline import population_objective, run_cma
    from .constraints import ParamSpace, entry_names, expand
    from .costs import (
        AGGREGATES,
        DEFAULT_WEIGHTS,
        TERMS,
        CostSettings,
        Objective,
        aggregate,
        cost_terms,
    )
    from .evaluate import baseline_controllers, evaluate_controllers, markdown_table
    from .history import read_history
    from .optimize import Tuner, guarded_update, make_optimizer
    from .problem import loss
    from .scenarios import ScenarioDistribution

__all__ = [
    "ParamSpace", "entry_names", "expand",
    "AGGREGATES", "DEFAULT_WEIGHTS", "TERMS", "CostSettings", "Objective", "aggregate", "cost_terms",
    "loss", "ScenarioDistribution", "Tuner", "guarded_update", "make_optimizer", "read_history",
    "population_objective", "run_cma", "baseline_controllers", "evaluate_controllers", "markdown_table",
]

__getattr__, __dir__ = lazy.facade(__name__, __file__)
del TYPE_CHECKING, lazy
