"""CMA-ES baseline: the population is evaluated in one batched call that
matches per-candidate evaluations, and a few generations reduce the cost."""

import jax.numpy as jnp
import numpy as np
import pytest

import cranejax
from tuning.cma_baseline import population_objective, run_cma
from tuning.constraints import ParamSpace
from tuning.costs import CostSettings, Objective
from tuning.scenarios import ScenarioDistribution

SANE = cranejax.Gains.from_dict(dict(kp=[35, 86, 400], kv1=[200, 300, 1000], kv2=[5, 5, 5], phi=[25, 40, 30],
                                     mv=[0.1, 0.1, 0.1], km1=1.12, km2=0.15, kl=0.01))


@pytest.fixture(scope="module")
def setup():
    ctrl = cranejax.AdaptiveController(gains=SANE)
    space = ParamSpace(base=ctrl, free=["kp", "phi"])
    obj = Objective(duration=0.5, record_every=0.05, settings=CostSettings(settle_time=0.3))
    batch = ScenarioDistribution().sample(3, 11)
    return space, ctrl, obj, batch


@pytest.mark.slow
def test_population_is_one_batched_call_equal_to_single_evaluations(setup):
    space, ctrl, obj, batch = setup
    f = population_objective(space, obj, batch)
    z0 = space.start()
    zs = np.stack([z0, z0 + 0.1, z0 - 0.2, z0 + np.linspace(-0.3, 0.3, space.size)])
    vals = np.asarray(f(jnp.asarray(zs, jnp.float32)))
    assert vals.shape == (4,)
    single = [float(obj.evaluate(space.to_controller(jnp.asarray(z, jnp.float32)), batch)[0]) for z in zs]
    np.testing.assert_allclose(vals, single, rtol=2e-4)


@pytest.mark.slow
def test_cma_reduces_the_cost(setup):
    space, ctrl, obj, batch = setup
    res = run_cma(space, obj, batch, sigma0=0.3, popsize=6, seed=0, max_generations=4)
    z0 = space.start()
    start = float(obj.evaluate(ctrl, batch)[0])
    assert res["popsize"] == 6 and len(res["history"]) == 4
    assert res["history"][-1]["rollouts"] == 4 * 6 * 3
    assert res["best_cost"] < start
    assert np.all(np.isfinite(res["best_z"])) and res["best_z"].shape == z0.shape
    costs = [h["best_cost"] for h in res["history"]]
    assert costs == sorted(costs, reverse=True)
