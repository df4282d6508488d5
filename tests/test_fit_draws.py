"""Plants drawn from a fit's result (``plant_from_fit``, cranejax.sim.fit_draws)
and the per-axis friction factors (``AXIS_fK_scale``) they fill: the draws
have the fit file's mean and covariance, reach the simulated plant, are
stored resolved in a tuning config, recorded in ``tuned_for``, and bad
input is a one-line error naming the key."""

import json
import os

import numpy as np
import pytest

from cranejax import robustness as rb
from cranejax.common import jsonio
from cranejax.common.config import ConfigError
from cranejax.plant.params import PAPER_FRICTION
from tuning import config as cfgmod
from tuning.scenarios import ScenarioDistribution
from tuning.tuned_for import tuned_for_record

# a fit's result, written by hand: m_t, J, the trolley's f1 and f3, and a cargo mass per log (not drawn)
NAMES = ["m_t", "J", "m_c[0]", "trolley_f1", "trolley_f3"]
VALUE = [9.0, 7.0, 1.3, 30.0, 80.0]
SE = np.array([0.5, 0.3, 0.01, 2.0, 6.0])
CORR = np.array([[1.0, 0.2, 0.0, 0.8, 0.0],
                 [0.2, 1.0, 0.0, 0.0, 0.0],
                 [0.0, 0.0, 1.0, 0.0, 0.0],
                 [0.8, 0.0, 0.0, 1.0, -0.5],
                 [0.0, 0.0, 0.0, -0.5, 1.0]])
COV = CORR * np.outer(SE, SE)
LO = [1.0, 1.0, 0.05, 1e-9, 1e-9]
HI = [20.0, 20.0, 20.0, 200.0, 200.0]


def write_fit(folder, cov=COV, names=NAMES):
    body = {"parameters": [{"name": n, "unit": "", "value": v, "se": float(s), "lo": lo, "hi": hi}
                           for n, v, s, lo, hi in zip(names, VALUE, SE, LO, HI)],
            "covariance": {"names": names, "matrix": np.asarray(cov).tolist(), "note": "by hand"}}
    path = os.path.join(folder, "fit.json")
    with open(path, "w") as fh:
        json.dump(body, fh)
    return path


def test_draws_have_the_fits_mean_and_covariance(tmp_path):
    path = write_fit(tmp_path)
    d = ScenarioDistribution(plant_from_fit=path, friction=True)
    c = d.scenario_set(40_000, 5).columns
    # the trolley's drawn coefficients, in N and N·s²/m², back from the scale columns (paper's friction: no plant)
    f1 = c["trolley_f1_scale"] * PAPER_FRICTION.f1[1]
    f3 = c["trolley_f3_scale"] * PAPER_FRICTION.f3[1]
    x = np.stack([c["m_t"], c["J"], f1, f3], axis=1)
    keep = [0, 1, 3, 4]
    n = len(x)
    assert np.all(np.abs(x.mean(0) - np.asarray(VALUE)[keep]) < 4 * SE[keep] / np.sqrt(n))
    np.testing.assert_allclose(np.std(x, axis=0), SE[keep], rtol=0.02)
    np.testing.assert_allclose(np.corrcoef(x.T), CORR[np.ix_(keep, keep)], atol=0.02)
    # the cargo stays the m_c factor (tuning's default, uniform 0.5–3 kg), and the other axes keep their friction
    assert c["m_c"].min() >= 0.5 and c["m_c"].max() <= 3.0 and np.std(c["m_c"]) > 0.5
    for name in ("slew_f1_scale", "hoist_f1_scale", "trolley_f2_scale", "slew_f3_scale"):
        np.testing.assert_array_equal(c[name], 1.0)
    # the other factors draw what they drew without the fit
    plain = ScenarioDistribution(friction=True).scenario_set(40_000, 5).columns
    np.testing.assert_array_equal(plain["m_c"], c["m_c"])
    np.testing.assert_array_equal(plain["start_theta1_deg"], c["start_theta1_deg"])


def test_a_wide_draw_stays_inside_the_fits_bounds(tmp_path):
    path = write_fit(tmp_path)
    d = ScenarioDistribution(plant_from_fit={"file": path, "se_scale": 20.0}, friction=True)
    c = d.scenario_set(5000, 1).columns
    assert c["m_t"].min() == 1.0 and c["m_t"].max() == 20.0  # clipped at [lo, hi], and often
    assert c["trolley_f1_scale"].min() * PAPER_FRICTION.f1[1] == pytest.approx(1e-9)
    assert 3.0 < np.std(c["m_t"]) < 10.0


def test_the_draws_reach_the_simulated_plant(tmp_path):
    path = write_fit(tmp_path)
    d = ScenarioDistribution(plant_from_fit=path, friction=True, friction_scale=2.0)
    s = d.scenario_set(6, 0)
    fr = s.to_scenarios(np.arange(6)).plant.friction
    f1 = np.asarray(fr.f1)
    np.testing.assert_allclose(f1[:, 1], 2.0 * s.columns["trolley_f1_scale"] * 35.77)  # × friction_scale on top
    np.testing.assert_allclose(f1[:, [0, 2]], np.tile(2.0 * PAPER_FRICTION.f1[[0, 2]], (6, 1)))
    np.testing.assert_allclose(np.asarray(fr.f2), np.tile(PAPER_FRICTION.f2, (6, 1)))  # friction_scale keeps f2
    np.testing.assert_allclose(np.asarray(fr.f3)[:, 1], 2.0 * s.columns["trolley_f3_scale"] * 90.0)
    one, _ = s.scenario(3)  # a single run builds the same plant
    np.testing.assert_allclose(np.asarray(one.plant.friction.f1), f1[3])
    np.testing.assert_allclose(float(one.plant.m_t), s.columns["m_t"][3])


def test_per_axis_friction_factors_without_a_fit():
    d = ScenarioDistribution(friction=True, trolley_f1_scale={"uniform": [0.5, 1.5]}, hoist_f2_scale=0.25)
    s = d.scenario_set(64, 2)
    fr = s.to_scenarios(np.arange(64)).plant.friction
    k = s.columns["trolley_f1_scale"]
    assert 0.5 <= k.min() and k.max() <= 1.5 and np.std(k) > 0.2
    np.testing.assert_allclose(np.asarray(fr.f1)[:, 1], 35.77 * k)
    np.testing.assert_allclose(np.asarray(fr.f1)[:, 0], 34.11)
    np.testing.assert_allclose(np.asarray(fr.f2)[:, 2], 2000.0 * 0.25)
    np.testing.assert_allclose(np.asarray(fr.f2)[:, 1], 8000.11)


def _tune_raw(fit="fit.json", **scen):
    return {"run": {"iterations": 1}, "scenarios": {"batch_size": 4, "friction": True, "plant_from_fit": fit, **scen},
            "simulation": {"duration": 1.0}}


def test_a_tuning_config_stores_the_draws_and_records_their_range(tmp_path):
    write_fit(tmp_path)
    cfg = cfgmod.validate(_tune_raw(), str(tmp_path))
    stored = cfg["scenarios"]["plant_from_fit"]
    assert stored["file"] == str(tmp_path / "fit.json") and stored["names"] == ["m_t", "J", "trolley_f1", "trolley_f3"]
    os.remove(tmp_path / "fit.json")  # a stored config (config.json on --resume) needs no fit file
    again = jsonio.loads(jsonio.dumps(cfg))
    a = cfgmod.scenario_distribution(cfg).scenario_set(16, 7).columns
    b = cfgmod.scenario_distribution(again).scenario_set(16, 7).columns
    np.testing.assert_array_equal(a["m_t"], b["m_t"])
    env = tuned_for_record(cfg)["envelope"]
    np.testing.assert_allclose(env["m_t"], [9.0 - 4 * 0.5, 9.0 + 4 * 0.5])
    np.testing.assert_allclose(env["trolley_f1_scale"], [(30.0 - 8.0) / 35.77, (30.0 + 8.0) / 35.77])
    assert env["slew_f1_scale"] == 1.0


def test_a_robustness_study_draws_from_a_fit(tmp_path):
    path = write_fit(tmp_path)
    cfg = rb.load_config({"study": {"samples_per_cell": 300}, "simulation": {"duration": 1.0},
                          "factors": {"friction": True, "plant_from_fit": path}})
    c = rb.make_scenario_set(cfg).columns
    assert abs(np.mean(c["m_t"]) - 9.0) < 0.15 and abs(np.std(c["m_t"]) - 0.5) < 0.1
    assert np.corrcoef(c["m_t"], c["trolley_f1_scale"])[0, 1] > 0.7


@pytest.mark.parametrize("scen,msg", [
    ({"plant_from_fit": "nowhere.json"}, "scenarios.plant_from_fit: no such file"),
    ({"m_t": 9.0}, "scenarios.m_t: also drawn by scenarios.plant_from_fit"),
    ({"friction": False}, "scenarios.plant_from_fit: the fit has friction coefficients, but scenarios.friction is false"),
    ({"plant_from_fit": {"file": "fit.json", "se_scale": -1}}, "scenarios.plant_from_fit.se_scale"),
    ({"plant_from_fit": {"file": "fit.json", "sigma": 2}}, "scenarios.plant_from_fit.sigma"),
    ({"plant_from_fit": 3}, "scenarios.plant_from_fit: must be the path of a cranejax fit's fit.json"),
    ({"plant_from_fit": "bad.json"}, "scenarios.plant_from_fit: "),
])
def test_bad_plant_from_fit_names_the_key(tmp_path, scen, msg):
    write_fit(tmp_path)
    (tmp_path / "bad.json").write_text("{not json")
    with pytest.raises(ConfigError, match=msg.replace(".", r"\.").replace("(", r"\(")):
        cfgmod.validate(_tune_raw(**scen), str(tmp_path))


def test_a_fit_without_crane_parameters_is_refused(tmp_path):
    path = write_fit(tmp_path, cov=np.eye(1) * 1e-4, names=["m_c[0]"])
    with pytest.raises(ConfigError, match="fitted none of"):
        ScenarioDistribution(plant_from_fit=path, friction=True)


def test_a_study_fingerprint_covers_the_fits_numbers(tmp_path):
    """--resume refuses a study whose fit.json changed under the same path (the draws would change).
    Mutation that fails: leaving ``fit`` out of ``StudyConfig.fingerprint``."""
    path = write_fit(tmp_path)
    spec = {"study": {"samples_per_cell": 4}, "simulation": {"duration": 1.0},
            "factors": {"friction": True, "plant_from_fit": path}}
    before = rb.load_config(spec).fingerprint()
    assert rb.load_config(spec).fingerprint() == before
    write_fit(tmp_path, cov=COV * 4.0)
    assert rb.load_config(spec).fingerprint() != before
