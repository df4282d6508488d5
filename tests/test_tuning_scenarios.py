"""Scenario distributions (tuning.scenarios): ranges, reproducibility, validation."""


import numpy as np
import pytest

import cranejax
from cranejax.common.units import DEG_PER_RAD, RAD_PER_DEG
from tuning.scenarios import ScenarioDistribution, describe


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
    assert describe(b)["n"] == 200


def test_reproducible_and_seed_dependent():
    d = ScenarioDistribution()
    a, b, c = d.sample(8, 3), d.sample(8, 3), d.sample(8, 4)
    np.testing.assert_array_equal(np.asarray(a.plant.m_c), np.asarray(b.plant.m_c))
    assert not np.allclose(np.asarray(a.plant.m_c), np.asarray(c.plant.m_c))


def test_options():
    d = ScenarioDistribution(mass=(0.5, 3.0), mass_sampling="log", kick_probability=1.0, kick_time=(7, 9),
                             kick_rate=0.4, friction=True, target_slew_deg=(30, 60), u_max=(50.0, 50.0, 60.0),
                             sensor_noise_std=(1e-4,) * 5)
    b = d.sample(16, 1)
    kt = np.asarray(b.kick_time)
    assert np.all((7 <= kt) & (kt <= 9))
    np.testing.assert_allclose(np.abs(np.asarray(b.kick_dq)[:, 3:]), 0.4)
    assert b.plant.friction is not None and np.shape(b.plant.friction.f1) == (16, 3)
    th = np.asarray(b.target)[:, 0] * DEG_PER_RAD
    assert np.all((30 <= th) & (th <= 60))
    assert np.shape(b.sensor_noise_std) == (16, 5)


@pytest.mark.parametrize("kw,msg", [
    (dict(mass=(-1, 2)), "mass"), (dict(mass=(3, 1)), "exceeds"), (dict(swing_deg=95), "swing_deg"),
    (dict(target_l=1.2), "target_l"), (dict(mass_sampling="normal"), "mass_sampling"),
    (dict(kick_probability=2), "kick_probability"), (dict(u_max=(1, 2)), "u_max"),
])
def test_validation(kw, msg):
    with pytest.raises(ValueError, match=msg):
        ScenarioDistribution(**kw)
