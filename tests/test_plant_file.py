"""Plant files: parsing, every bad key (one line, exit 2), the shipped files,
``simulate --plant``, and the LQR designed on the user's plant."""

import json
import math
import os

import numpy as np
import pytest
from test_cli_bad_input import assert_one_line_error, run_cli

import cranejax as cj
from cranejax.cli import main
from cranejax.common.config import ConfigError
from cranejax.plant.description import load_plant, resolve_plant

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
LAB = os.path.join(ROOT, "configs", "plants", "paper_lab.toml")
TOWER = os.path.join(ROOT, "configs", "plants", "tower_40m.toml")


def test_paper_lab_file_is_the_defaults():
    d = load_plant(LAB)
    ref = cj.CraneParams()
    for f in ("m_c", "m_t", "J", "g", "l_min", "l_max"):
        assert getattr(d.params, f) == getattr(ref, f), f
    assert d.params.friction is None
    assert d.u_max == (math.inf,) * 3 and d.sensor_resolution == (0.0,) * 5 and d.sensor_noise_std is None
    assert d.delay == 0 and not d.has_actuator_dynamics
    assert (d.control_period, d.dt) == (0.005, 0.001)
    # the features that are off are left out of the scenario
    assert set(d.scenario_kwargs()) == {"plant", "u_max", "sensor_resolution"}


def test_tower_file_values_in_si():
    d = load_plant(TOWER)
    p = d.params
    assert (float(p.m_t), float(p.J), float(p.m_c), float(p.l_min), float(p.l_max)) == (500.0, 8.0e6, 3000.0, 2.0, 45.0)
    np.testing.assert_allclose(d.sensor_resolution, (0.01 * math.pi / 180, 1e-3, 1e-3, 0.05 * math.pi / 180,
                                                     0.05 * math.pi / 180))
    np.testing.assert_array_equal(np.asarray(p.friction.f1), [1.0e4, 350.0, 900.0])
    assert d.delay == 2 and d.actuator_lag == (0.1, 0.05, 0.05) and d.control_period == 0.02
    sc = cj.scenario(start=(0, 10, 10, 0, 0), target=(0.5, 30, 30), **d.scenario_kwargs())
    assert int(sc.delay) == 2 and np.asarray(sc.rate_limit).tolist() == [2.0e5, 1.0e4, 1.0e5]


def test_written_file_reads_back(tmp_path):
    """``dumps`` (what a fit writes) and JSON both read back to the same description."""
    d = load_plant(TOWER)
    (tmp_path / "a.toml").write_text(d.dumps())
    (tmp_path / "a.json").write_text(json.dumps({k: v for k, v in d.to_dict().items()}, allow_nan=True))
    for f in ("a.toml", "a.json"):
        back = load_plant(tmp_path / f)
        assert json.dumps(back.to_dict(), allow_nan=True) == json.dumps(d.to_dict(), allow_nan=True), f


def test_inline_and_file_tables_in_configs(tmp_path):
    (tmp_path / "p.toml").write_text('[mechanics]\nm_t = 12.0\n')
    assert float(resolve_plant({"file": "p.toml"}, str(tmp_path)).params.m_t) == 12.0
    assert float(resolve_plant({"mechanics": {"J": 9.0}}).params.J) == 9.0
    with pytest.raises(ConfigError, match=r"^plant\.mechanics: give either plant\.file or the plant tables"):
        resolve_plant({"file": "p.toml", "mechanics": {"J": 9.0}}, str(tmp_path))
    with pytest.raises(ConfigError, match=r"^plant\.mechanics\.J: must be > 0"):
        resolve_plant({"mechanics": {"J": 0}})


#: (file text, the key the one-line error must name)
BAD = [
    ("[mechanics]\nm_t = -1\n", "mechanics.m_t"),
    ("[mechanics]\nJ = 0\n", "mechanics.J"),
    ("[mechanics]\nm_c = nan\n", "mechanics.m_c"),
    ("[mechanics]\ng = \"x\"\n", "mechanics.g"),
    ("[mechanics]\nmt = 1\n", "mechanics.mt"),
    ("[cable]\nl_min = 0\n", "cable.l_min"),
    ("[cable]\nl_min = 2.0\nl_max = 1.0\n", "cable.l_max"),
    ("[friction]\ntrolley = [1, 2]\n", "friction.trolley"),
    ("[friction]\nhoist = [1, -2, 3]\n", "friction.hoist[1]"),
    ("[friction]\nlift = [1, 2, 3]\n", "friction.lift"),
    ("[sensors]\nresolution = [0, 0, 0, 0]\n", "sensors.resolution"),
    ("[sensors]\nnoise_std = [0, 0, 0, 0, -1]\n", "sensors.noise_std[4]"),
    ("[sensors]\ndelay = 1.5\n", "sensors.delay"),
    ("[sensors]\ndelay = -1\n", "sensors.delay"),
    ("[actuators]\nu_max = [1, 0, 1]\n", "actuators.u_max[1]"),
    ("[actuators]\nlag = [0, -0.1, 0]\n", "actuators.lag[1]"),
    ("[actuators]\nlag = [0, 0.0001, 0]\n", "actuators.lag[1]"),
    ("[actuators]\nrate_limit = [1, inf, inf]\n", "actuators.rate_limit[0]"),
    ("control_period = 0.0045\n", "control_period"),
    ("dt = -1\n", "dt"),
    ("mass = 3\n", "mass"),
    ("[mechanics\n", "not valid TOML"),
]


@pytest.mark.parametrize("text,key", BAD, ids=[b[1] + str(i) for i, b in enumerate(BAD)])
def test_bad_plant_file_is_one_line_exit_2(tmp_path, text, key):
    f = tmp_path / "bad.toml"
    f.write_text(text)
    out = tmp_path / "out"
    rc, err = run_cli(["simulate", "--plant", str(f), "--no-plots", "--duration", "0.1", "--out", str(out)])
    assert_one_line_error(rc, err, "--plant")
    assert key in err, err
    assert not out.exists()


def test_missing_plant_file_and_flag_conflicts(tmp_path):
    rc, err = run_cli(["simulate", "--plant", str(tmp_path / "nope.toml"), "--out", str(tmp_path / "o")])
    assert_one_line_error(rc, err, "--plant")
    rc, err = run_cli(["simulate", "--plant", LAB, "--friction", "--out", str(tmp_path / "o")])
    assert_one_line_error(rc, err, "--friction")
    # the preset's lab-scale move does not fit the tower's cable: the error says what to give
    rc, err = run_cli(["simulate", "--plant", TOWER, "--out", str(tmp_path / "o")])
    assert_one_line_error(rc, err, "--start")
    # cable lengths are checked against the plant's bounds, not the lab's
    rc, err = run_cli(["simulate", "--plant", TOWER, "--target", "45", "30", "50", "--start", "0", "10", "10", "0", "0",
                       "--out", str(tmp_path / "o")])
    assert_one_line_error(rc, err, "--target")
    assert "(2, 45) m" in err


@pytest.fixture(scope="module")
def lab_runs(tmp_path_factory):
    base = tmp_path_factory.mktemp("lab")
    outs = {}
    for name, extra in (("none", []), ("file", ["--plant", LAB])):
        outs[name] = base / name
        assert main(["simulate", "--controller", "both", "--duration", "1", "--no-plots", "--out", str(outs[name])]
                    + extra) == 0
    return outs


def test_paper_lab_file_is_bit_identical_to_no_file(lab_runs):
    for f in ("trajectory.csv", "trajectory_lqr.csv"):
        assert (lab_runs["none"] / f).read_bytes() == (lab_runs["file"] / f).read_bytes(), f


def test_lqr_design_point_in_metrics(lab_runs, tmp_path):
    """The default design point is the paper's (Exp. 1 target, 1 kg, 8 kg, 6.8 kg·m²); with --target and
    --m-t the LQR is designed on those, and metrics.json says so."""
    m = json.loads((lab_runs["none"] / "metrics.json").read_text())["lqr"]["lqr_design"]
    assert m["plant"] == {"m_t_kg": 8.0, "J_kg_m2": 6.8, "m_c_nominal_kg": 1.0, "g_m_s2": 9.8}
    np.testing.assert_allclose(m["linearisation_point"]["q"], [math.pi / 4, 0.5, 0.5, 0, 0])
    assert m["Q"]["cable (e_l, l̇)"] == [10.0, 14.0] and m["R"]["slew"] == 0.01
    np.testing.assert_allclose(m["gains_k1_k10"], cj.lqr_gains(), rtol=1e-5)
    out = tmp_path / "o"
    assert main(["simulate", "--controller", "lqr", "--duration", "0.5", "--no-plots", "--m-t", "12", "--J", "9",
                 "--target", "60", "0.7", "0.8", "--out", str(out)]) == 0
    m = json.loads((out / "metrics.json").read_text())["lqr_design"]
    assert m["plant"]["m_t_kg"] == 12.0 and m["plant"]["J_kg_m2"] == 9.0
    np.testing.assert_allclose(m["linearisation_point"]["q"][:3], [math.radians(60), 0.7, 0.8])
    expect = cj.lqr_gains(cj.CraneParams(m_t=12.0, J=9.0), (math.radians(60), 0.7, 0.8))
    np.testing.assert_allclose(m["gains_k1_k10"], expect, rtol=1e-5)
    assert not np.allclose(expect, cj.lqr_gains(), rtol=1e-3)  # a different design indeed


@pytest.mark.slow
def test_tower_crane_simulates_without_failure(tmp_path):
    """The full-size crane (friction, quantised noisy sensors, 40 ms delay, lagged rate-limited drives)
    under the LQR designed on it, 60 s of a 45° / 20 m / 20 m move, float32 and float64: no failure,
    and the two precisions agree to the figures of docs/plant.md."""
    runs = {}
    for tag, extra in (("f32", []), ("f64", ["--x64"])):
        out = tmp_path / tag
        assert main(["simulate", "--plant", TOWER, "--controller", "lqr", "--start", "0", "10", "10", "0", "0",
                     "--target", "45", "30", "30", "--duration", "60", "--record-every", "0.2", "--no-plots",
                     "--out", str(out)] + extra) == 0
        m = json.loads((out / "metrics.json").read_text())
        assert m["flags"]["failed"] is False
        runs[tag] = np.loadtxt(out / "trajectory.csv", delimiter=",", skiprows=1)
    diff = np.abs(runs["f32"][:, 1:6] - runs["f64"][:, 1:6]).max(axis=0)
    print("float32 − float64, max over 60 s (θs rad, x m, l m, θ1 rad, θ2 rad):", diff)
    assert diff[1] < 0.05 and diff[2] < 0.05 and diff[3] < 2e-3


def test_tune_config_accepts_sensors_as_robustness_does():
    """[sensors] in a tune config sets the resolutions that [scenarios] quantization multiplies."""
    from tuning import config as tcfg

    cfg = tcfg.validate({"sensors": {"x_mm": 1.0}, "scenarios": {"batch_size": 2, "quantization": 2.0}})
    res = np.asarray(tcfg.scenario_distribution(cfg).sample(2, 0).sensor_resolution)
    np.testing.assert_allclose(res[:, 1], 2e-3, rtol=1e-6)  # 2 × 1 mm
    np.testing.assert_allclose(res[:, 2], 2 * 0.006e-3, rtol=1e-6)  # l: Table II's 0.006 mm kept
    with pytest.raises(ConfigError, match=r"^sensors\.x_mm: must be >= 0"):
        tcfg.validate({"sensors": {"x_mm": -1.0}})
