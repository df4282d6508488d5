"""``cranejax.scenarios_from_arrays``: a batch built from arrays equals the
stack of single ``cranejax.scenario`` calls leaf for leaf, and its vectorised
checks give ``scenario``'s message for the first bad scenario."""

from __future__ import annotations

import math

import numpy as np
import pytest
from helpers import assert_same_tree

import cranejax as cj
from cranejax.robustness import ScenarioSet, generate_columns, parse_factors


def test_equals_stack_of_single_scenarios():
    rng = np.random.default_rng(1)
    n = 7
    start = np.column_stack([rng.uniform(-1, 1, n), rng.uniform(0, 0.5, n), rng.uniform(0.2, 0.8, n),
                             rng.uniform(-0.3, 0.3, (n, 2))])
    per = dict(m_c=rng.uniform(0.5, 3, n), start=start, target=np.tile([0.7, 0.5, 0.6], (n, 1)),
               kick_time=np.array([1.0, math.inf] * 3 + [2.0]), u_max=np.tile([50.0, math.inf, 80.0], (n, 1)),
               sensor_noise_std=rng.uniform(0, 1e-3, (n, 5)), seed=np.arange(n) + 3)
    plant = cj.CraneParams(m_t=np.linspace(6, 10, n), friction=cj.PAPER_FRICTION)
    shared = dict(kick_dq=(0, 0, 0, 0.2, -0.1), sensor_resolution=(1e-3,) * 5)
    got = cj.scenarios_from_arrays(plant=plant, **per, **shared)
    singles = [cj.scenario(plant=cj.CraneParams(m_t=plant.m_t[i], friction=cj.PAPER_FRICTION),
                           **{k: v[i] for k, v in per.items()}, **shared) for i in range(n)]
    assert_same_tree(got, cj.stack_scenarios(singles))
    assert got.batch_shape == (n,)
    assert_same_tree(cj.scenarios_from_arrays(batch=3), cj.stack_scenarios([cj.scenario()] * 3))


def test_robustness_set_equals_its_single_scenarios():
    """``ScenarioSet.to_scenarios`` (built from arrays) against the set's own
    single-scenario path (``cranejax.scenario``), every factor varying."""
    specs = {"m_c": {"uniform": [0.5, 2]}, "m_t": {"uniform": [6, 10]}, "start_theta1_deg": {"uniform": [-10, 10]},
             "target_l": {"uniform": [0.3, 0.7]}, "kick_time": {"choice": [1.0, math.inf]},
             "kick_speed_deg_s": {"uniform": [0, 20]}, "kick_direction_deg": {"uniform": [0, 360]},
             "quantization": {"choice": [0.0, 1.0]}, "noise": {"choice": [0.5, 1.0]}, "u_max_F_x": {"choice": [math.inf, 60.0]},
             "friction": True}
    sset = ScenarioSet(*generate_columns(parse_factors("factors", specs), 5, 9))
    idx = np.arange(len(sset))
    assert_same_tree(sset.to_scenarios(idx), cj.stack_scenarios([sset.scenario(i)[0] for i in idx]))


BAD = [  # one bad value for scenario(), placed in row 2 of a batch of 4
    ("start", (0, 0, 1.5, 0, 0)), ("start", (0, 0, 0.5, 2.0, 0)), ("start", (0, math.nan, 0.5, 0, 0)),
    ("target", (0, 0, 0.005)), ("start_velocity", (0, 0, math.inf, 0, 0)), ("kick_dq", (0, 0, 0, math.nan, 0)),
    ("kick_time", math.nan), ("u_max", (1.0, -1.0, math.inf)), ("u_max", (1.0, math.nan, 1.0)),
    ("sensor_resolution", (0, 0, -1e-3, 0, 0)), ("sensor_noise_std", (0, 0, 0, 0, -1.0)), ("m_c", -1.0),
    ("m_c", math.inf),
]
GOOD = {"start": (0, 0, 0.3, 0, 0), "target": (0.5, 0.5, 0.5), "start_velocity": (0,) * 5, "kick_dq": (0,) * 5,
        "kick_time": math.inf, "u_max": (math.inf,) * 3, "sensor_resolution": (0,) * 5, "sensor_noise_std": (0,) * 5,
        "m_c": 1.0}


@pytest.mark.parametrize("field,value", BAD)
def test_batched_message_is_the_single_message_plus_the_row(field, value):
    with pytest.raises(ValueError) as single:
        cj.scenario(**{field: value})
    column = np.array([GOOD[field], GOOD[field], value, value], dtype=float)
    with pytest.raises(ValueError) as batched:
        cj.scenarios_from_arrays(**{field: column})
    assert str(batched.value) == f"{single.value} (scenario 2)"


def test_per_scenario_cable_bounds():
    plant = cj.CraneParams(l_min=np.array([0.01, 0.4]), l_max=np.array([1.0, 1.0]))
    with pytest.raises(ValueError, match=r"open interval \(0.4, 1.0\) m, got 0.3 \(scenario 1\)$"):
        cj.scenarios_from_arrays(plant=plant)


@pytest.mark.parametrize("kwargs,message", [
    (dict(start=np.zeros((2, 3, 5))), r"start must have shape \(5,\) or \(B,\) \+ \(5,\), got shape \(2, 3, 5\)"),
    (dict(start=np.zeros((4,))), r"start must have shape \(5,\) or \(B,\) \+ \(5,\), got shape \(4,\)"),
    (dict(m_c=np.ones(3), target=np.full((4, 3), 0.5)), r"batch sizes differ: m_c has 3 scenarios, target has 4"),
    (dict(m_c=np.ones(3), batch=2), r"batch = 2, but m_c has 3 scenarios"),
])
def test_shape_errors(kwargs, message):
    with pytest.raises(ValueError, match=message):
        cj.scenarios_from_arrays(**kwargs)
