"""Tuning's scenario distributions (tuning.scenarios) in the one scenario
vocabulary: ranges, reproducibility, validation, old keys, and the same draws
as a robustness study with the same specs and seed."""

import math

import numpy as np
import pytest

import cranejax
from cranejax import robustness as rb
from cranejax.common.units import DEG_PER_RAD, RAD_PER_DEG
from tuning import config as cfgmod
from tuning.scenarios import ScenarioDistribution


def test_default_is_the_robust_exp1_family():
    b = ScenarioDistribution().sample(200, 0)
    assert isinstance(b, cranejax.Scenario)
    m = np.asarray(b.plant.m_c)
    q0 = np.asarray(b.q0)
    assert m.shape == (200,) and 0.5 <= m.min() and m.max() <= 3.0
    assert np.all(np.abs(q0[:, 3:]) <= 15 * RAD_PER_DEG + 1e-12) and np.max(np.abs(q0[:, 3:])) > 12 * RAD_PER_DEG
    np.testing.assert_allclose(q0[:, :3], np.tile([0.0, 0.0, 0.3], (200, 1)))
    np.testing.assert_allclose(np.asarray(b.target), np.tile([45 * RAD_PER_DEG, 0.5, 0.5], (200, 1)))
    assert np.all(np.isinf(np.asarray(b.kick_time))) and b.plant.friction is None


def test_reproducible_and_seed_dependent():
    d = ScenarioDistribution()
    a, b, c = d.sample(8, 3), d.sample(8, 3), d.sample(8, 4)
    np.testing.assert_array_equal(np.asarray(a.plant.m_c), np.asarray(b.plant.m_c))
    assert not np.allclose(np.asarray(a.plant.m_c), np.asarray(c.plant.m_c))
    # resampling seeds [run seed, iteration]: reproducible, and each iteration its own batch
    r0, r0b, r1 = d.sample(8, [3, 0]), d.sample(8, [3, 0]), d.sample(8, [3, 1])
    np.testing.assert_array_equal(np.asarray(r0.q0), np.asarray(r0b.q0))
    assert not np.allclose(np.asarray(r0.q0), np.asarray(r1.q0))


def test_options():
    # the old kick_rate = 0.4 rad/s on both swing axes with random signs, in the new names
    d = ScenarioDistribution(m_c={"loguniform": [0.5, 3.0]}, kick_time={"uniform": [7, 9]},
                             kick_speed_deg_s=0.4 * math.sqrt(2) * DEG_PER_RAD,
                             kick_direction_deg={"choice": [45, 135, 225, 315]}, friction=True,
                             target_theta_s_deg={"uniform": [30, 60]}, u_max_tau_s=50.0, u_max_F_x=50.0,
                             u_max_F_l=60.0, noise=1.0)
    b = d.sample(16, 1)
    kt = np.asarray(b.kick_time)
    assert np.all((7 <= kt) & (kt <= 9))
    np.testing.assert_allclose(np.abs(np.asarray(b.kick_dq)[:, 3:]), 0.4, rtol=1e-6)
    assert len({tuple(np.sign(r)) for r in np.asarray(b.kick_dq)[:, 3:]}) > 1
    assert b.plant.friction is not None and np.shape(b.plant.friction.f1) == (16, 3)
    th = np.asarray(b.target)[:, 0] * DEG_PER_RAD
    assert np.all((30 <= th) & (th <= 60 + 1e-4))
    np.testing.assert_allclose(np.asarray(b.u_max), np.tile([50.0, 50.0, 60.0], (16, 1)))
    assert np.shape(b.sensor_noise_std) == (16, 5)


@pytest.mark.parametrize("kw,msg", [
    (dict(m_c={"uniform": [-1, 2]}), "scenarios.m_c.uniform: m_c must lie in"),
    (dict(m_c={"uniform": [3, 1]}), "exceeds"),
    (dict(start_theta1_deg=95), "scenarios.start_theta1_deg: start_theta1_deg must lie in (-90, 90) deg"),
    (dict(target_l=1.2), "target_l must lie inside the cable bounds"),
    (dict(m_c={"normal": [1.0, 0.3]}), "scenarios.m_c.normal: m_c must lie in (0, inf) kg; a normal draw"),
    (dict(kick_time={"choice": [8.0, math.inf], "weights": [2, -1]}), "scenarios.kick_time.weights[1]: must be >= 0"),
    (dict(u_max_F_x=-1), "scenarios.u_max_F_x: u_max_F_x must lie in"),
    (dict(m_c={"grid": [1, 2]}), "scenarios.m_c.grid: m_c takes value, uniform"),
    (dict(friction={"choice": [True, False]}), "scenarios.friction: must be a fixed true or false"),
    (dict(control_period={"choice": [0.005, 0.01]}), "scenarios.control_period.choice: control_period takes value"),
    (dict(m_c=[0.5, 3.0]), "scenarios.m_c: must be a value or a table such as { uniform = [lo, hi] }"),
])
def test_validation(kw, msg):
    with pytest.raises(rb.ConfigError) as err:
        ScenarioDistribution(**kw)
    assert msg in str(err.value)


@pytest.mark.parametrize("old,new", [("mass", "m_c"), ("mass_sampling", "loguniform"),
                                     ("swing_deg", "start_theta1_deg and start_theta2_deg"),
                                     ("start_slew_deg", "start_theta_s_deg"), ("target_slew_deg", "target_theta_s_deg"),
                                     ("kick_rate", "kick_speed_deg_s = r·√2·180/π"), ("kick_probability", "weights"),
                                     ("u_max", "u_max_tau_s"), ("sensor_resolution", "quantization"),
                                     ("sensor_noise_std", "noise")])
def test_old_tuning_keys_name_their_replacement(old, new):
    with pytest.raises(rb.ConfigError) as err:
        cfgmod.validate({"scenarios": {old: 1.0}})
    assert str(err.value).startswith(f"scenarios.{old}: renamed; use ") and new in str(err.value)


def test_negative_swing_deg_is_refused_naming_it():
    with pytest.raises(rb.ConfigError, match=r"^scenarios\.swing_deg: renamed; use start_theta1_deg"):
        cfgmod.validate({"scenarios": {"swing_deg": -15.0}})


SPECS = {"m_c": {"loguniform": [0.4, 2.5]}, "start_theta1_deg": {"normal": [0.0, 5.0], "clip": [-20, 20]},
         "start_theta2_deg": {"uniform": [-10.0, 10.0]}, "target_x": {"uniform": [0.3, 0.6]},
         "kick_time": {"choice": [1.0, math.inf], "weights": [0.5, 0.5]}, "kick_speed_deg_s": 20.0,
         "kick_direction_deg": {"uniform": [0, 360]}, "noise": 1.0, "m_t": {"uniform": [7.0, 9.0]}}


def test_tuning_and_robustness_draw_the_same_scenarios():
    n, seed = 12, 5
    tune_cfg = cfgmod.validate({"run": {"seed": 0}, "scenarios": dict(SPECS, batch_size=n)})
    batch = cfgmod.scenario_distribution(tune_cfg).sample(n, seed)
    study = rb.load_config({"study": {"seed": seed, "samples_per_cell": n}, "factors": dict(SPECS)})
    sset = rb.make_scenario_set(study)
    assert cfgmod.scenario_distribution(tune_cfg).scenario_set(n, seed) == sset
    ref = sset.to_scenarios(np.arange(n))
    import jax

    for a, b in zip(jax.tree.leaves(batch), jax.tree.leaves(ref), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b).astype(np.asarray(a).dtype))
    # and the draws are really random: a different seed changes every random factor
    other = rb.make_scenario_set(rb.load_config({"study": {"seed": seed + 1, "samples_per_cell": n},
                                                 "factors": dict(SPECS)}))
    for name in ("m_c", "start_theta1_deg", "start_theta2_deg", "target_x", "kick_direction_deg", "m_t"):
        assert not np.array_equal(sset.columns[name], other.columns[name]), name


@pytest.mark.parametrize("spec,on", [(True, True), (False, False), ({"value": True}, True), ({"value": False}, False)])
def test_friction_is_one_value_and_reaches_the_replay_command(spec, on):
    from tuning.optimize import simulate_command

    cfg = cfgmod.validate({"scenarios": {"friction": spec}})
    assert cfgmod.scenario_distribution(cfg).friction is on
    assert ("--friction" in simulate_command("g.json", cfg).split()) is on
    assert (cfgmod.scenario_distribution(cfg).sample(2, 0).plant.friction is not None) is on
