"""``TimeSettings``: the one record_every rule, the one whole-multiple check,
errors naming the user's flag or key, the memory budget, and its use by
``simulate``, the robustness and tuning configs and ``cranejax simulate``."""

import subprocess
import sys

import numpy as np
import pytest
from helpers import run_main

import cranejax as cj
from cranejax import TimeSettings
from cranejax.common.config import ConfigError

FLAGS = {"dt": "--dt", "control_period": "--control-period", "continuous": "--continuous",
         "duration": "--duration", "record_every": "--record-every"}


# ---------------------------------------------------------------- default rule
@pytest.mark.parametrize("kw,expected", [
    ({}, 0.01),  # 0.01 = 2 × 5 ms
    (dict(control_period=0.002), 0.01),  # 5 × 2 ms
    (dict(control_period=0.003), 0.003),  # 0.01 is no multiple of 3 ms: the period
    (dict(control_period=0.02, duration=30.0), 0.02),  # a period longer than 0.01 s
    (dict(continuous=True, dt=0.002), 0.01),  # continuous: multiple of dt
    (dict(continuous=True, dt=0.003, duration=3.0), 0.003),
    (dict(record_every=0.05), 0.05),  # given: kept
])
def test_record_every_default_rule(kw, expected):
    assert TimeSettings(**kw).record_every == expected


def test_fields_steps_and_samples():
    t = TimeSettings()
    assert (t.dt, t.control_period, t.continuous, t.duration, t.record_every) == (1e-3, 5e-3, False, 30.0, 0.01)
    assert t.steps() == (5, 2, 3000) and t.n_samples == 3001 and t.period == 5e-3
    c = TimeSettings(continuous=True, duration=2.0, record_every=0.004)
    assert c.steps() == (1, 4, 500) and c.period == 1e-3
    assert TimeSettings(duration=1).duration == 1.0 and isinstance(TimeSettings(duration=1).duration, float)


def test_replace_revalidates_and_none_reapplies_the_rule():
    t = TimeSettings(control_period=0.002)
    assert t.replace(duration=2.0).duration == 2.0
    assert t.replace(control_period=0.003, record_every=None).record_every == 0.003
    with pytest.raises(ConfigError, match="record_every: 0.01 s must be a whole multiple of control_period = 0.003 s"):
        t.replace(control_period=0.003)  # the resolved 0.01 s is kept, and checked
    named = TimeSettings(names=FLAGS)
    with pytest.raises(ConfigError, match="^--duration: 1.005 s"):
        named.replace(duration=1.005)  # names kept


def test_as_kwargs_are_simulate_keywords():
    t = TimeSettings(duration=2.0, control_period=0.002, record_every=0.02)
    assert t.as_kwargs() == dict(dt=1e-3, control_period=0.002, continuous=False, duration=2.0, record_every=0.02)


# --------------------------------------------------------------------- errors
@pytest.mark.parametrize("kw,message", [
    (dict(record_every=0.003), "--record-every: 0.003 s must be a whole multiple of --control-period = 0.005 s"),
    (dict(control_period=0.0045), "--control-period: 0.0045 s must be a whole multiple of --dt = 0.001 s"),
    (dict(duration=1.003), "--duration: 1.003 s must be a whole multiple of --record-every = 0.01 s "
                           "(the default recording interval)"),
    (dict(duration=1.003, record_every=0.01), "--duration: 1.003 s must be a whole multiple of --record-every = 0.01 s"),
    (dict(continuous=True, record_every=0.0015), "--record-every: 0.0015 s must be a whole multiple of --dt = 0.001 s "
                                                 "(continuous control)"),
    (dict(record_every=0.001), "--record-every: 0.001 s must be a whole multiple of --control-period = 0.005 s"),
    (dict(dt=-1.0), "--dt: must be a finite number > 0 s, got -1.0"),
    (dict(duration=float("nan")), "--duration: must be a finite number > 0 s, got nan"),
    (dict(duration=float("inf")), "--duration: must be a finite number > 0 s, got inf"),
    (dict(control_period=0.0), "--control-period: must be a finite number > 0 s, got 0.0"),
    (dict(record_every="0.01"), "--record-every: must be a finite number > 0 s, got '0.01'"),
    (dict(duration=True), "--duration: must be a finite number > 0 s, got True"),
    (dict(continuous="yes"), "--continuous: must be true or false, got 'yes'"),
])
def test_errors_name_the_users_flag(kw, message):
    with pytest.raises(ConfigError) as info:
        TimeSettings(names=FLAGS, **kw)
    assert str(info.value) == message
    assert isinstance(info.value, ValueError)


def test_unnamed_fields_use_their_own_names_and_continuous_ignores_the_period():
    with pytest.raises(ConfigError, match=r"^control_period: 0.0045 s must be a whole multiple of dt = 0.001 s$"):
        TimeSettings(control_period=0.0045)
    with pytest.raises(ConfigError, match=r"^simulation.duration: 1.003 s .* of record_every = 0.01 s"):
        TimeSettings(duration=1.003, names={"duration": "simulation.duration"})
    assert TimeSettings(continuous=True, control_period=0).continuous  # period unused: not checked
    with pytest.raises(TypeError, match="TimeSettings.names: unknown field"):
        TimeSettings(names={"horizon": "--horizon"})


# --------------------------------------------------------------------- memory
def test_recorded_bytes_counts_every_recorded_float():
    t = TimeSettings(duration=1.0)  # 101 samples
    assert t.recorded_bytes() == 101 * (5 + 5 + 3 + 1 + 8) * 4
    assert t.recorded_bytes(batch=3, dtype="float64", state_floats=1) == 3 * 101 * 15 * 8
    assert t.check_memory(batch=2) == 2 * 101 * 22 * 4


def test_key_names_name_every_field():
    assert TimeSettings.key_names("--") == FLAGS
    names = TimeSettings.key_names("simulation.", duration="evaluation.duration")
    assert names == {"dt": "simulation.dt", "control_period": "simulation.control_period",
                     "continuous": "simulation.continuous", "duration": "evaluation.duration",
                     "record_every": "simulation.record_every"}


def test_check_memory_refuses_with_the_flags_named():
    t = TimeSettings(duration=1e9, names=FLAGS)
    with pytest.raises(ConfigError) as info:
        t.check_memory()
    msg = str(info.value)
    assert msg.startswith("--duration/--record-every: the recorded trajectory would take 8 TiB "
                          "(100000000001 samples × 1 scenario(s)), over the 4 GiB budget")
    assert msg.endswith("shorten --duration or raise --record-every")
    small = TimeSettings(duration=10.0)
    with pytest.raises(ConfigError, match=r"1001 samples × 10 scenario\(s\)\), over the 10 KiB budget"):
        small.check_memory(batch=10, budget_bytes=10 * 1024)
    assert small.check_memory(batch=10, budget_bytes=1001 * 10 * 22 * 4) == 1001 * 10 * 22 * 4  # at the budget: ok


# ------------------------------------------------------------------ simulate
def test_simulate_accepts_time_settings_like_the_keywords():
    ctrl, sc = cj.AdaptiveController(), cj.scenario()
    a = cj.simulate(ctrl, sc, time=TimeSettings(duration=0.06, control_period=0.002, record_every=0.02))
    b = cj.simulate(ctrl, sc, duration=0.06, control_period=0.002, record_every=0.02)
    np.testing.assert_array_equal(a.t, [0.0, 0.02, 0.04, 0.06])
    np.testing.assert_array_equal(np.asarray(a.q), np.asarray(b.q))
    with pytest.raises(ValueError, match="either as time=TimeSettings"):
        cj.simulate(ctrl, sc, duration=0.06, time=TimeSettings(duration=0.06))


# ------------------------------------------------------------ config users
def test_robustness_config_uses_the_rule_and_names_its_keys():
    from cranejax.robustness import parse_config

    cfg = parse_config({"simulation": {"duration": 3.0}, "factors": {"control_period": {"grid": [0.0, 0.003]}}})
    assert cfg.record_every_for(0.003) == 0.003 and cfg.record_every_for(0.0) == 0.01
    assert cfg.time_settings(0.0).continuous and cfg.time_settings(0.003).steps() == (3, 1, 1000)
    cases = [
        ({"simulation": {"record_every": 0.003}},
         "simulation.record_every: 0.003 s must be a whole multiple of factors.control_period = 0.005 s"),
        ({"factors": {"control_period": {"grid": [0.005, 0.0045]}}},
         "factors.control_period: 0.0045 s must be a whole multiple of simulation.dt = 0.001 s"),
        ({"simulation": {"duration": 1e9}}, "simulation.duration/simulation.record_every: the recorded trajectory"),
        ({"simulation": {"duration": 1e5}, "run": {"batch_size": 256}}, "10000001 samples × 256 scenario(s)"),
    ]
    for raw, message in cases:
        with pytest.raises(ConfigError) as info:
            parse_config(raw)
        assert message in str(info.value)


def test_tuning_config_uses_the_rule_and_names_its_keys():
    from tuning import config as cfgmod

    cfg = cfgmod.validate({"simulation": {"control_period": 0.003, "record_every": 0.003, "duration": 3.0},
                           "evaluation": {"n": 2, "duration": 6.0}})
    assert cfgmod.time_settings(cfg).steps() == (3, 1, 1000)
    from tuning.evaluate import evaluation_objective

    assert evaluation_objective(cfg).record_every == 0.003  # 0.01 is no multiple of 3 ms
    cases = [
        ({"simulation": {"record_every": 0.003}},
         "simulation.record_every: 0.003 s must be a whole multiple of simulation.control_period = 0.005 s"),
        ({"curriculum": {"stages": [{"from": 0, "duration": 1.01}]}},
         "curriculum.stages[0].duration: 1.01 s must be a whole multiple of simulation.record_every = 0.05 s"),
        ({"simulation": {"duration": 1e6, "record_every": 0.005}},
         "simulation.duration/simulation.record_every: the recorded trajectory would take"),
        ({"evaluation": {"n": 4, "duration": 30.005}},
         "evaluation.duration: 30.005 s must be a whole multiple of simulation.record_every = 0.01 s"),
    ]
    for raw, message in cases:
        with pytest.raises(ConfigError) as info:
            cfgmod.validate(raw)
        assert message in str(info.value)


# ------------------------------------------------------------------------ CLI
@pytest.mark.parametrize("args,message", [
    (["--duration", "1e9"], "cranejax simulate: error: --duration/--record-every: the recorded trajectory would take "
                            "8 TiB (100000000001 samples × 1 scenario(s)), over the 4 GiB budget; shorten --duration "
                            "or raise --record-every"),
    (["--record-every", "0.003"], "cranejax simulate: error: --record-every: 0.003 s must be a whole multiple of "
                                  "--control-period = 0.005 s"),
    (["--continuous", "--record-every", "0.0015"], "--record-every: 0.0015 s must be a whole multiple of --dt = 0.001 s"),
    (["--dt", "0"], "cranejax simulate: error: --dt: must be a finite number > 0 s, got 0.0"),
])
def test_cli_time_errors_exit_2_with_one_line(tmp_path, args, message):
    out = tmp_path / "out"
    argv = ["simulate", "--no-plots", "--out", str(out)] + args
    if args[0] == "--duration":  # one through a real `python -m cranejax` process, the rest in process (no start-up)
        proc = subprocess.run([sys.executable, "-m", "cranejax", *argv], capture_output=True, text=True, timeout=300)
        rc, stderr = proc.returncode, proc.stderr
    else:
        rc, stderr = run_main(argv)
    assert rc == 2, stderr
    assert message in stderr
    assert len(stderr.strip().splitlines()) == 1 and "Traceback" not in stderr
    assert not out.exists()  # refused before anything was written
