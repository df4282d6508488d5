"""What a controller file was tuned for: the ``tuned_for`` record (files,
tuning) and the one-line warning of ``cranejax simulate`` outside it."""

import json
import math

import numpy as np
import pytest

import cranejax
from cranejax.common.config import ConfigError
from cranejax.control import envelope, files

SWING = "docs/tuning/swing_laws"
RECORD = {"plant": {"m_t": 8.0, "J": 6.8, "friction": False},
          "envelope": {"m_c": [0.5, 3.0], "start_l": [0.3, 0.4], "target_l": [0.45, 0.55], "m_t": 8.0,
                       "friction": False, "quantization": 1.0, "noise": 0.0, "control_period": 0.005,
                       "kick_time": None}}


def _run(**kw):
    return envelope.run_factors(cranejax.scenario(**kw), 0.005)


def test_outside_names_each_departure():
    assert envelope.outside(RECORD, _run()) == []  # Exp. 1: inside
    assert envelope.outside(None, _run(m_c=9.0)) == []  # no record, no judgement
    plant = cranejax.CraneParams(friction=cranejax.PAPER_FRICTION, m_t=9.0)
    got = envelope.outside(RECORD, _run(plant=plant, m_c=3.5, start=(0, 0, 0.2, 0, 0), target=(0.5, 0.5, 0.7)))
    assert got == ["friction on (tuned without it)", "m_c 3.5 outside [0.5, 3]", "m_t 9 outside 8",
                   "start_l 0.2 outside [0.3, 0.4]", "target_l 0.7 outside [0.45, 0.55]"]
    noisy = _run(sensor_noise_std=(1e-4,) * 5)
    assert envelope.outside(RECORD, noisy) == ["sensor noise on (tuned without it)"]
    assert envelope.outside(RECORD, envelope.run_factors(cranejax.scenario(), 0.01)) == ["control_period 0.01 outside 0.005"]
    with_friction = dict(RECORD, envelope=dict(RECORD["envelope"], friction=True))
    assert envelope.outside(with_friction, _run()) == ["friction off (tuned with it)"]
    line = envelope.warning(RECORD, _run(m_c=3.5), "f.json")
    assert line == "warning: this run is outside what f.json was tuned for: m_c 3.5 outside [0.5, 3]"
    assert "\n" not in line and envelope.warning(RECORD, _run(), "f.json") is None


def test_record_round_trip_old_files_and_bad_records(tmp_path):
    c = cranejax.load_controller(f"{SWING}/swing_feedback.json")
    path = tmp_path / "c.json"
    cranejax.save_controller(c, path, tuned_for=RECORD)
    data = files.read(path)
    assert files.tuned_for(data) == {"plant": RECORD["plant"], "envelope": RECORD["envelope"]}
    back = cranejax.load_controller(path)
    assert type(back) is type(c) and float(back.k_swing[0]) == float(c.k_swing[0])
    old = files.controller_to_dict(c)  # no record: loads, and nothing to judge by
    assert files.tuned_for(old) is None and type(files.controller_from_dict(old)) is type(c)
    for bad, key in (({"plant": 3}, "tuned_for.plant"), ({"envelope": {"m_c": [1, "a"]}}, "tuned_for.envelope.m_c"),
                     ({"other": {}}, "tuned_for.other")):
        path.write_text(json.dumps(dict(old, tuned_for=bad)))
        with pytest.raises(ConfigError, match=f"c.json: {key}"):
            cranejax.load_controller(path)


@pytest.mark.parametrize("name", ["swing_feedback", "enhanced_coupling", "scheduled", "paper_law"])
def test_shipped_files_say_frictionless_nominal(name):
    rec = files.tuned_for(files.read(f"{SWING}/{name}.json"))
    env = rec["envelope"]
    assert env["friction"] is False and rec["plant"]["friction"] is False
    assert env["m_c"] == [0.5, 3.0] and env["m_t"] == 8.0 and env["J"] == 6.8 and env["noise"] == 0.0
    assert env["control_period"] == 0.005 and rec["source"].startswith("configs/tune_exp1_")


def test_tuning_records_its_distribution():
    from tuning import config as cfgmod
    from tuning.tuned_for import tuned_for_record

    cfg, _ = cfgmod.load("configs/tune_exp1_swing.toml")
    rec = tuned_for_record(cfg)
    env = rec["envelope"]
    assert env["m_c"] == [0.5, 3.0] and env["start_l"] == [0.3, 0.4] and env["target_theta_s_deg"] == [30.0, 60.0]
    assert env["friction"] is False and env["quantization"] == 1.0 and env["kick_time"] is None
    assert files.check_tuned_for(rec) == rec  # a valid record as it is
    cfg["scenarios"]["target_x"] = {"normal": [0.5, 0.05]}  # unclipped: mean ± 4σ
    cfg["scenarios"]["m_c"] = {"normal": [1.0, 0.5], "clip": [0.3, 2.0]}  # clipped: the clip
    cfg["scenarios"]["friction"] = True
    rec = tuned_for_record(cfg)
    assert rec["envelope"]["target_x"] == pytest.approx([0.3, 0.7]) and rec["envelope"]["m_c"] == [0.3, 2.0]
    assert rec["plant"]["friction"] is True


def test_simulate_warns_once_for_friction(tmp_path, capsys):
    from cranejax.cli import main

    out = tmp_path / "run"
    args = ["simulate", "--gains", f"{SWING}/swing_feedback.json", "--duration", "0.1", "--no-plots", "--out", str(out)]
    assert main(args + ["--friction"]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"warning: this run is outside what {SWING}/swing_feedback.json was tuned for: "
                   "friction on (tuned without it)"]
    acc = json.loads((out / "metrics.json").read_text())["acceptance"]
    assert acc["sway_tolerance_m"] == 0.005 and acc["window_s"] == 5.0 and acc["arrival_time_s"] == "inf"
    assert acc["passed"] is False and math.isfinite(acc["final_sway_m"])
    assert main(args) == 0  # nominal: silent
    assert capsys.readouterr().err.strip() == ""


def test_friction_levels_are_judged_against_the_tuned_plants():
    """A law that compensates friction can run away on a crane with far less
    of it (the shipped friction_swing on the fit example's true crane, 6–8 %
    of the paper's Coulomb levels: the trolley ends 10 m off), so each axis's
    f1 is compared with the record's ``plant.friction_f1`` × friction_scale.
    Mutation that fails: leaving ``_friction_levels`` out of ``outside``."""
    paper = cranejax.PAPER_FRICTION
    f1 = dict(zip(("slew", "trolley", "hoist"), map(float, paper.f1)))
    rec = {"plant": {"friction": True, "friction_f1": f1},
           "envelope": {"friction": True, "friction_scale": [0.5, 1.5]}}
    run = lambda scale: _run(plant=cranejax.CraneParams(friction=paper.replace(f1=paper.f1 * scale)))
    assert envelope.outside(rec, run(1.0)) == [] and envelope.outside(rec, run(1.4)) == []
    low = envelope.outside(rec, run(0.1))
    assert low == [f"{a} friction 0.1× the tuned plant's (tuned for 0.5–1.5×)" for a in ("slew", "trolley", "hoist")]
    fixed = {"plant": rec["plant"], "envelope": {"friction": True}}  # no friction_scale: the tuned level itself
    assert envelope.outside(fixed, run(1.2))[1] == "trolley friction 1.2× the tuned plant's (tuned for 1×)"
    assert envelope.outside({"plant": {"friction": True}, "envelope": {"friction": True}}, run(0.1)) == []
    shipped = files.tuned_for(files.read("docs/tuning/robust/friction_swing.json"))
    assert shipped["plant"]["friction_f1"] == f1


def test_an_axis_friction_range_widens_that_axis_only():
    """A record tuned with ``trolley_f1_scale`` in [0.5, 2] (e.g. drawn from a
    fit) judges the trolley's f1 against friction_scale × that range and the
    other axes against friction_scale alone.  Mutation that fails: ignoring
    ``AXIS_f1_scale`` in ``_friction_levels``."""
    paper = cranejax.PAPER_FRICTION
    f1 = dict(zip(("slew", "trolley", "hoist"), map(float, paper.f1)))
    rec = {"plant": {"friction": True, "friction_f1": f1},
           "envelope": {"friction": True, "friction_scale": 1.0, "trolley_f1_scale": [0.5, 2.0], "slew_f1_scale": 1.0}}
    run = lambda scale: _run(plant=cranejax.CraneParams(friction=paper.replace(f1=paper.f1 * scale)))
    assert envelope.outside(rec, run(np.array([1.0, 1.8, 1.0]))) == []
    assert envelope.outside(rec, run(np.array([1.0, 2.5, 1.0]))) == [
        "trolley friction 2.5× the tuned plant's (tuned for 0.5–2×)"]
    assert envelope.outside(rec, run(np.array([1.8, 1.0, 1.0]))) == [
        "slew friction 1.8× the tuned plant's (tuned for 1×)"]
