"""Delay and actuator lag in the scenario vocabulary: ``delay_periods`` and
``actuator_lag_s`` are factors of robustness studies and of tuning's
``[scenarios]``, and a tuning gradient (a jitted, traced batch) runs with a
delay through ``simulate(max_delay=...)``."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import cranejax as cj
from cranejax.common.config import ConfigError
from cranejax.robustness import FACTORS, ScenarioSet
from tuning.costs import Objective
from tuning.problem import loss
from tuning.scenarios import ScenarioDistribution


def test_the_factors_draw_delay_and_lag():
    d = ScenarioDistribution(delay_periods={"choice": [0, 1, 3]}, actuator_lag_s=0.02, quantization=1.0)
    assert d.max_delay == 3
    sc = d.sample(64, 5)
    delay = np.asarray(sc.delay)
    assert delay.dtype == np.int32 and set(delay.tolist()) == {0, 1, 3}
    np.testing.assert_array_equal(np.asarray(sc.actuator_lag), np.full((64, 3), 0.02))
    plain = ScenarioDistribution().sample(4, 5)  # neither named: the delay- and lag-free scenario
    assert plain.delay is None and plain.actuator_lag is None and ScenarioDistribution().max_delay == 0


@pytest.mark.parametrize("spec,message", [
    ({"delay_periods": 1.5}, "scenarios.delay_periods: delay_periods must lie in [0, 100] periods (a whole number), got 1.5"),
    ({"delay_periods": {"uniform": [0, 2]}}, "scenarios.delay_periods.uniform: delay_periods takes value, choice"),
    ({"delay_periods": -1}, "scenarios.delay_periods: delay_periods must lie in [0, 100]"),
    ({"actuator_lag_s": -0.1}, "scenarios.actuator_lag_s: actuator_lag_s must lie in [0, inf) s"),
])
def test_bad_specs_name_the_key(spec, message):
    with pytest.raises(ConfigError, match="^" + message.replace("[", r"\[").replace("(", r"\(").replace(")", r"\)")):
        ScenarioDistribution(**spec)


def _set(**cols):
    n = 2
    columns = {name: np.full(n, f.default, dtype=bool if f.kind == "bool" else float) for name, f in FACTORS.items()}
    columns.update({k: np.asarray(v, float) for k, v in cols.items()})
    return ScenarioSet(columns=columns, cell=np.zeros(n, int), noise_seed=np.arange(n))


@pytest.mark.parametrize("cols,message", [
    ({"delay_periods": [0, 2], "control_period": [0.0, 0.0]}, "factors.delay_periods: a delay needs sampled control"),
    ({"actuator_lag_s": [0.0, 0.02], "control_period": [0.0, 0.0]}, "factors.actuator_lag_s: actuator lag needs sampled"),
    ({"actuator_lag_s": [0.0, 0.0005]}, "factors.actuator_lag_s: must be 0 (ideal actuators) or >= simulation.dt = 0.001 s"),
])
def test_a_set_refuses_what_the_loop_cannot_simulate(cols, message):
    with pytest.raises(ConfigError, match="^" + message.replace("(", r"\(").replace(")", r"\)")):
        _set(**cols).validate(dt=1e-3)


def test_a_set_saved_before_the_delay_factors_loads_without_them():
    full = _set()
    old = {n: v for n, v in full.columns.items() if n not in ("delay_periods", "actuator_lag_s")}
    s = ScenarioSet(columns=old, cell=full.cell, noise_seed=full.noise_seed)
    np.testing.assert_array_equal(s.columns["delay_periods"], 0.0)
    assert s.to_scenarios(np.arange(2)).delay is None


def test_a_single_row_and_a_batch_carry_the_same_delay_and_lag():
    s = _set(delay_periods=[2, 0], actuator_lag_s=[0.01, 0.0])
    batch = s.to_scenarios(np.arange(2))
    one, _ = s.scenario(0)
    np.testing.assert_array_equal(np.asarray(batch.delay), [2, 0])
    assert int(one.delay) == 2
    np.testing.assert_array_equal(np.asarray(one.actuator_lag), [0.01] * 3)
    np.testing.assert_array_equal(np.asarray(batch.actuator_lag)[1], [0.0] * 3)


class _Space:  # the smallest tuning space: z scales the paper's gains
    def to_controller(self, z):
        base = cj.build_controller("proposed")
        return base.replace(gains=jax.tree.map(lambda g: g * z, base.gains))


@pytest.fixture(scope="module")
def delayed_batch():
    return ScenarioDistribution(delay_periods={"choice": [1, 2]}, quantization=1.0).sample(2, 3)


def test_a_traced_delayed_batch_needs_max_delay(delayed_batch):
    f = loss(_Space(), Objective(duration=0.2, record_every=0.05))
    with pytest.raises(ValueError, match=r"give simulate\(max_delay=D\)"):
        jax.jit(f)(jnp.float32(1.0), delayed_batch)


@pytest.mark.slow  # 40-100 s: out of the quick subset
def test_the_jitted_gradient_with_a_delay_matches_the_concrete_run(delayed_batch):
    obj = Objective(duration=0.5, record_every=0.05, max_delay=2)
    f = loss(_Space(), obj)
    (J, _), g = jax.jit(jax.value_and_grad(f, has_aux=True))(jnp.float32(1.0), delayed_batch)
    J_concrete, _ = obj.evaluate(_Space().to_controller(jnp.float32(1.0)), delayed_batch)
    assert float(J) == pytest.approx(float(J_concrete), rel=1e-6)
    assert np.isfinite(float(g)) and float(g) != 0.0
    # the delay matters: the same moves without it (a delay of 0 periods; the same buffered program as the
    # concrete run above, not one more compilation) cost something else
    J_free, _ = obj.evaluate(_Space().to_controller(jnp.float32(1.0)),
                             delayed_batch.replace(delay=jnp.zeros_like(delayed_batch.delay)))
    assert abs(float(J_free) - float(J)) > 1e-6 * abs(float(J))
    with pytest.raises(ValueError, match="exceeds max_delay = 1"):
        obj.replace(max_delay=1).evaluate(_Space().to_controller(jnp.float32(1.0)), delayed_batch)
