"""``[plant]`` in a tune config: the plant file is the nominal crane of the
training and held-out scenarios (masses, g, cable bounds, friction,
saturation, sensors, delay, lags), of the laws (g, bounds) and of the LQR
baseline; its dt and control period are [simulation]'s unless named there;
the run writes it beside the controller files for the replay command."""

from __future__ import annotations

import os

import numpy as np
import pytest

from cranejax.common import jsonio
from cranejax.common.config import ConfigError
from cranejax.plant.description import load_plant
from tuning import config as cfgmod
from tuning import evaluate
from tuning.optimize import Tuner, simulate_command

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TOWER = os.path.join(ROOT, "configs", "plants", "tower_40m.toml")

MOVES = """
[scenarios]
batch_size = 4
start_l = 10.0
start_x = 10.0
target_theta_s_deg = 30.0
target_x = 20.0
target_l = 20.0
"""


def _write(tmp_path, text, name="tune.toml"):
    path = tmp_path / name
    path.write_text(text)
    return str(path)


@pytest.fixture
def tower_cfg(tmp_path):
    cfg, _ = cfgmod.load(_write(tmp_path, f'[plant]\nfile = "{TOWER}"\n' + MOVES + "m_c = { uniform = [1000.0, 4000.0] }\n"))
    return cfg


def test_the_plant_file_sets_the_scenarios_and_the_times(tower_cfg):
    d = load_plant(TOWER)
    assert (tower_cfg["simulation"]["dt"], tower_cfg["simulation"]["control_period"]) == (0.004, 0.02)
    sc = cfgmod.scenario_distribution(tower_cfg).sample(4, 0)
    np.testing.assert_array_equal(np.asarray(sc.plant.l_max), 45.0)
    np.testing.assert_array_equal(np.asarray(sc.plant.g), 9.81)
    np.testing.assert_array_equal(np.asarray(sc.plant.m_t), 500.0)
    np.testing.assert_array_equal(np.asarray(sc.plant.J), 8.0e6)
    m = np.asarray(sc.plant.m_c)
    assert m.min() >= 1000.0 and m.max() <= 4000.0 and m.max() - m.min() > 100.0  # the named range, not the file's 3 t
    np.testing.assert_array_equal(np.asarray(sc.plant.friction.f1)[0], [1.0e4, 350.0, 900.0])  # its own, not the paper's
    np.testing.assert_array_equal(np.asarray(sc.delay), [2, 2, 2, 2])
    np.testing.assert_array_equal(np.asarray(sc.actuator_lag)[0], d.actuator_lag)
    np.testing.assert_array_equal(np.asarray(sc.rate_limit)[0], d.rate_limit)
    np.testing.assert_allclose(np.asarray(sc.sensor_resolution)[0], d.sensor_resolution)
    np.testing.assert_allclose(np.asarray(sc.sensor_noise_std)[0], d.sensor_noise_std)
    np.testing.assert_array_equal(np.asarray(sc.u_max)[0], d.u_max)
    ctrl = cfgmod.controller(tower_cfg)
    assert (float(ctrl.l_min), float(ctrl.l_max), float(ctrl.g)) == (2.0, 45.0, 9.81)


def test_named_factors_and_times_win(tmp_path):
    text = (f'[plant]\nfile = "{TOWER}"\n[simulation]\ncontrol_period = 0.04\n' + MOVES
            + "actuator_lag_s = 0.2\ndelay_periods = 0\nfriction_scale = 0.5\n")
    cfg, _ = cfgmod.load(_write(tmp_path, text))
    assert (cfg["simulation"]["dt"], cfg["simulation"]["control_period"]) == (0.004, 0.04)
    sc = cfgmod.scenario_distribution(cfg).sample(2, 0)
    assert sc.delay is None
    np.testing.assert_array_equal(np.asarray(sc.actuator_lag), np.full((2, 3), 0.2))  # one τ for all axes
    np.testing.assert_array_equal(np.asarray(sc.plant.friction.f1)[0], [5.0e3, 175.0, 450.0])


def test_an_inline_plant_equals_the_file_and_survives_config_json(tmp_path, tower_cfg):
    d = load_plant(TOWER)
    inline = "[plant]\n" + d.dumps().replace("\n[", "\n[plant.")
    cfg, _ = cfgmod.load(_write(tmp_path, inline + MOVES + "m_c = { uniform = [1000.0, 4000.0] }\n", "inline.toml"))
    assert cfg["plant"] == tower_cfg["plant"]
    jsonio.write(str(tmp_path / "c.json"), cfg)
    again = jsonio.load(str(tmp_path / "c.json"))
    assert cfgmod.plant(again).to_dict() == d.to_dict()


@pytest.mark.parametrize("text,message", [
    ('[plant]\nfile = "nowhere.toml"\n', "plant.file"),
    (f'[plant]\nfile = "{TOWER}"\n[scenarios]\nstart_l = 50.0\n',
     "scenarios.start_l: start_l must lie inside the cable bounds (2, 45) m"),
    ('[plant]\nname = "no friction"\n[scenarios]\nfriction = true\n',
     "factors.friction: true, but the plant file has no [friction]"),
    (f'[plant]\nfile = "{TOWER}"\nmechanics = {{ m_t = 1.0 }}\n', "plant.mechanics: give either plant.file or the plant tables"),
])
def test_bad_plants_name_the_key(tmp_path, text, message):
    with pytest.raises(ConfigError) as e:
        cfg, _ = cfgmod.load(_write(tmp_path, text))
        cfgmod.scenario_distribution(cfg).sample(2, 0)
    assert message in str(e.value)


def test_the_run_writes_the_plant_and_replays_with_it(tmp_path, tower_cfg):
    out = tmp_path / "run"
    Tuner(tower_cfg, str(out))  # prepares the folder; nothing is compiled
    assert load_plant(str(out / "plant.toml")).to_dict() == load_plant(TOWER).to_dict()
    cmd = simulate_command(str(out / "best_gains.json"), tower_cfg)
    assert cmd.endswith(f"--gains {out / 'best_gains.json'} --plant {out / 'plant.toml'}") and "--friction" not in cmd


def test_the_baselines_are_built_for_the_plant(tower_cfg):
    base = evaluate.baseline_controllers(tower_cfg)
    assert list(base) == ["paper gains", "LQR (3000 kg nominal)"]
    assert float(base["paper gains"].l_max) == 45.0


# ---------------------------------------------------------------- robustness studies
STUDY = f"""
[study]
samples_per_cell = 3
[plant]
file = "{TOWER}"
[factors]
m_c = {{ uniform = [1000.0, 4000.0] }}
start_l = 10.0
start_x = 10.0
target_theta_s_deg = 30.0
target_x = 20.0
target_l = {{ uniform = [15.0, 25.0] }}
"""


def test_a_study_on_the_plant_file():
    import cranejax.robustness as rb

    cfg = rb.load_config(STUDY)
    assert cfg.dt == 0.004 and cfg.factors["control_period"].args == (0.02,)
    sset = rb.make_scenario_set(cfg)
    np.testing.assert_array_equal(sset.columns["m_t"], 500.0)
    np.testing.assert_array_equal(sset.columns["delay_periods"], 2.0)
    sc = sset.to_scenarios(np.arange(3))
    np.testing.assert_array_equal(np.asarray(sc.plant.l_max), 45.0)
    np.testing.assert_array_equal(np.asarray(sc.plant.friction.f1)[0], [1.0e4, 350.0, 900.0])
    np.testing.assert_array_equal(np.asarray(sc.actuator_lag)[0], load_plant(TOWER).actuator_lag)
    lqr = rb.build_controller(cfg.controllers["lqr"], cfg, friction=True)
    adaptive = rb.build_controller(cfg.controllers["proposed"], cfg, friction=True)
    assert float(adaptive.l_max) == 45.0 and float(adaptive.g) == 9.81
    # designed at the plant's nominal 3 t cargo about the middle of the targets (l_d = 20 m)
    design = load_plant(TOWER).params.replace(friction=None)
    ref = __import__("cranejax").build_controller("lqr", design_target=(np.radians(30.0), 20.0, 20.0), params=design)
    np.testing.assert_allclose(np.asarray(lqr.k), np.asarray(ref.k), rtol=1e-12)
    assert float(lqr.m_nominal) == 3000.0 and float(lqr.g) == 9.81


def test_a_study_refuses_lengths_outside_the_plants_cable_and_tracks_its_content(tmp_path):
    import cranejax.robustness as rb

    with pytest.raises(ConfigError, match=r"factors.start_l: start_l must lie inside the cable bounds \(2, 45\) m"):
        rb.load_config(STUDY.replace("start_l = 10.0", "start_l = 0.5"))
    with pytest.raises(ConfigError, match=r"controllers.lqr.design_target: l_d must lie in \(2, 45\) m"):
        rb.load_config(STUDY + '[controllers]\nlqr = { type = "lqr", design_target = [30.0, 20.0, 0.5] }\n')
    plant = tmp_path / "p.toml"
    plant.write_text(open(TOWER).read())
    a = rb.load_config(STUDY.replace(TOWER, str(plant))).fingerprint()
    plant.write_text(open(TOWER).read().replace("m_t = 500.0", "m_t = 600.0"))
    assert rb.load_config(STUDY.replace(TOWER, str(plant))).fingerprint() != a  # a resume would not mix the two
