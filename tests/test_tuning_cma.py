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
    # 6 candidates, the population size of test_cma_reduces_the_cost: that test's population program is
    # then this one, loaded from the session's cache instead of compiled again
    zs = np.stack([z0, z0 + 0.1, z0 - 0.2, z0 + np.linspace(-0.3, 0.3, space.size), z0 + 0.05,
                   z0 - np.linspace(-0.2, 0.2, space.size)])
    vals = np.asarray(f(jnp.asarray(zs, jnp.float32)))
    assert vals.shape == (6,)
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


def test_comparison_share_of_cma_time():
    from benchmarks.tuning_vs_cma import compare, curve

    grad = curve(10.0, [{"wall_s": 1.0, "best_cost": 8.0}, {"wall_s": 2.0, "best_cost": 5.0},
                        {"wall_s": 3.0, "best_cost": 6.0}])
    assert grad == [[0.0, 10.0], [1.0, 8.0], [2.0, 5.0], [3.0, 5.0]]  # best so far, from the common start
    cma = curve(10.0, [{"wall_s": 4.0, "best_cost": 9.0}, {"wall_s": 10.0, "best_cost": 5.5},
                       {"wall_s": 20.0, "best_cost": 5.5}])
    c = compare(grad, cma, 30.0)
    assert c["cma_final_best"] == 5.5 and c["gradient_reaches_cma_best_s"] == 2.0
    assert c["cma_reaches_its_best_s"] == 10.0 and c["share_of_cma_time"] == 0.2
    assert c["share_of_cma_budget"] == pytest.approx(2.0 / 30.0)
    never = compare([[0.0, 10.0], [1.0, 7.0]], cma, 30.0)
    assert never["gradient_reaches_cma_best_s"] is None and never["share_of_cma_time"] is None


@pytest.mark.slow
def test_benchmark_on_a_swing_law_writes_the_curves(tmp_path, strict_json):
    """``python -m benchmarks.tuning_vs_cma`` on a swing-aware law, tiny budget: same start, the JSON as specified."""
    from test_tuning_cli import TINY_SWING

    from benchmarks import tuning_vs_cma

    cfg = tmp_path / "swing.toml"
    cfg.write_text(TINY_SWING)
    out = tmp_path / "cmp.json"
    assert tuning_vs_cma.main(["--config", str(cfg), "--seconds", "1", "--batch", "2", "--horizon", "0.3",
                               "--popsize", "4", "--heldout", "0", "--no-plot", "--out", str(out)]) == 0
    res = strict_json(out)
    assert res["parameters"] == 19  # 17 gains (kl frozen) + k_swing (2)
    assert res["settings"]["law"] == "swing_feedback"
    for run in ("gradient", "cma"):
        c = res[run]["curve"]
        assert c[0] == [0.0, res["start_objective"]] and len(c) >= 2
        assert all(b[0] >= a[0] and b[1] <= a[1] for a, b in zip(c, c[1:]))  # time on, best so far down
        assert len(res[run]["best_z"]) == 19
    cmp_ = res["comparison"]
    assert cmp_["cma_final_best"] == res["cma"]["curve"][-1][1]
    t = cmp_["gradient_reaches_cma_best_s"]
    if t is not None:
        assert next(v for s, v in res["gradient"]["curve"] if s == t) <= cmp_["cma_final_best"]
        if cmp_["cma_reaches_its_best_s"]:  # 0 when CMA-ES never improved on the start
            assert cmp_["share_of_cma_time"] == pytest.approx(t / cmp_["cma_reaches_its_best_s"])
