"""Self-describing controller files (``cranejax.save_controller`` /
``load_controller``): exact float64 round trips for every law, old gains
files as the paper's law, strict one-line errors, and replay by
``cranejax simulate --gains FILE`` and a robustness study's ``gains = FILE``."""

import csv
import json

import jax
import numpy as np
import pytest
from helpers import assert_same_tree

import cranejax as cj
from cranejax import robustness as rb
from cranejax.cli import main
from cranejax.common.config import ConfigError
from cranejax.robustness.cli import simulate_command
from tuning.config import SANE_GAINS

RNG = np.random.default_rng(11)
#: A tuned-like starting point (tuning.config.SANE_GAINS) on which the swing laws stay finite.
SANE = cj.Gains.from_dict(SANE_GAINS)
FRICTION = cj.Friction(f1=RNG.uniform(1, 40, 3), f2=RNG.uniform(1, 9000, 3), f3=RNG.uniform(0, 90, 3))
ODD = dict(g=9.81 + 1e-13, l_min=0.02 + 1e-15, l_max=0.97, mcp0=1 / 3)  # not short decimals: exactness shows

CONTROLLERS = {
    "proposed": cj.AdaptiveController(gains=SANE.replace(kp=RNG.uniform(1, 100, 3)), estimator="integral",
                                      filter_init="plant", **ODD),
    "swing_feedback": cj.SwingFeedbackController(gains=SANE, k_swing=RNG.normal(size=2) * np.pi,
                                                 friction_feedforward=FRICTION, **ODD),
    "enhanced_coupling": cj.EnhancedCouplingController(gains=SANE, lam=-RNG.uniform(0, 1, 2) / 7,
                                                       friction_feedforward=cj.PAPER_FRICTION, estimator="integral"),
    "scheduled": cj.ScheduledController(gains=SANE, k_swing=(2.0, 1.0 / 3), schedule=RNG.normal(size=(17, 8)) / 9,
                                        l_center=0.4 + 1e-9, m_scale=np.pi, filter_init="plant", **ODD),
    "friction_swing": cj.FrictionSwingController(gains=SANE, k_swing=RNG.normal(size=2) * 7,
                                                 f_c=RNG.uniform(1, 90, 3), eps=RNG.uniform(1e-3, 3e-2, 3),
                                                 k_i=RNG.uniform(1, 50, 2), i_limit=RNG.uniform(5, 60, 2),
                                                 dither=(0.1 + 1e-12, -60.0 / 7, 20.0 / 3), estimator="integral", **ODD),
    "lqr": cj.LQRController(k=RNG.normal(size=10) * 30, m_nominal=1.2345678901234567, g=9.8),
}


def assert_same_controller(a, b):
    """Same class, same static options, every leaf bit-identical in value and dtype."""
    assert type(a) is type(b)
    assert_same_tree(a, b)
    assert all(np.asarray(x).dtype == np.float64 for x in jax.tree.leaves(a))


@pytest.mark.parametrize("law", sorted(CONTROLLERS))
def test_round_trip_is_exact_in_float64(law, tmp_path, strict_json):
    ctrl = CONTROLLERS[law]
    path = tmp_path / "c.json"
    cj.save_controller(ctrl, path)
    data = strict_json(path)  # strict JSON, self-describing
    assert data["format"] == "cranejax.controller/1" and data["law"] == law
    assert set(data["params"]) == set(type(ctrl).PARAMS)
    back = cj.load_controller(path)
    assert_same_controller(back, ctrl)
    assert_same_controller(cj.controller_from_dict(json.loads(json.dumps(cj.controller_to_dict(ctrl)))), ctrl)
    # the file is the one described in the docs: options beside params
    if law != "lqr":
        assert data["options"]["estimator"] == ctrl.estimator and data["options"]["mcp0"] == ctrl.mcp0


def test_friction_option_is_false_or_the_model(tmp_path):
    assert cj.controller_to_dict(cj.AdaptiveController())["options"]["friction_feedforward"] is False
    ff = cj.controller_to_dict(CONTROLLERS["swing_feedback"])["options"]["friction_feedforward"]
    assert ff == {k: np.asarray(getattr(FRICTION, k)).tolist() for k in ("f1", "f2", "f3")}


def test_missing_entries_take_the_laws_defaults():
    c = cj.controller_from_dict({"format": "cranejax.controller/1", "law": "swing_feedback",
                                 "params": {"k_swing": [1.5, -2.0], "gains": {"kp": [1, 2, 3]}}})
    assert type(c) is cj.SwingFeedbackController and c.estimator == "paper" and c.friction_feedforward is None
    np.testing.assert_array_equal(c.k_swing, [1.5, -2.0])
    np.testing.assert_array_equal(c.gains.kp, [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(c.gains.kv1, cj.PAPER_GAINS.kv1)


def test_old_gains_file_loads_as_the_papers_law(tmp_path):
    path = tmp_path / "old.json"
    SANE.save(path)  # the format Gains.save and the tuner wrote
    c = cj.load_controller(path)
    assert_same_controller(c, cj.AdaptiveController(gains=SANE))
    path.write_text('{"phi": [30, 40, 30]}')  # missing fields: the paper's
    c = cj.load_controller(path)
    assert type(c) is cj.AdaptiveController
    np.testing.assert_array_equal(c.gains.phi, [30.0, 40.0, 30.0])
    np.testing.assert_array_equal(c.gains.kp, cj.PAPER_GAINS.kp)


def test_build_controller_refuses_a_controller_file_as_gains(tmp_path):
    cj.save_controller(SWING, tmp_path / "best.json")
    with pytest.raises(ConfigError, match=r"^gains: .*best.json is a controller file \(law 'swing_feedback'"):
        cj.build_controller("swing_feedback", gains=str(tmp_path / "best.json"))
    SANE.save(tmp_path / "old.json")  # an old gains file is still a gains path
    assert_same_controller(cj.build_controller("proposed", gains=str(tmp_path / "old.json")),
                           cj.AdaptiveController(gains=SANE))


def test_a_controller_of_no_registered_law_cannot_be_saved():
    from cranejax.common.pytree import pytree_dataclass

    @pytree_dataclass
    class Mine(cj.AdaptiveController):
        pass

    with pytest.raises(ConfigError, match="Mine is not the class of a registered law"):
        cj.controller_to_dict(Mine())


F = '"format": "cranejax.controller/1"'
BAD = [
    ('{' + F + ', "law": "swing_feedback", "params": {"k_swing": "a"}}',
     'best.json: params.k_swing must be a list of 2 numbers, got "a"'),
    ('{' + F + ', "law": "swing_feedback", "params": {"k_swing": [1, 2, 3]}}',
     "best.json: params.k_swing must be a list of 2 numbers, got [1, 2, 3]"),
    ('{' + F + ', "law": "swing_feedback", "params": {"k_swing": [1, NaN]}}',
     "best.json: params.k_swing[1] must be a finite number, got NaN"),
    ('{' + F + ', "law": "swing_feedback", "params": {"k_swing": [1, true]}}',
     "best.json: params.k_swing[1] must be a finite number, got true"),
    ('{' + F + ', "law": "enhanced_coupling", "params": {"lam": [1, "2"]}}',
     'best.json: params.lam[1] must be a finite number, got "2"'),
    ('{' + F + ', "law": "scheduled", "params": {"schedule": [[0, 0]]}}',
     "best.json: params.schedule must be a list of 17 lists of 8 numbers, got [[0, 0]]"),
    ('{' + F + ', "law": "scheduled", "params": {"schedule": ' + json.dumps([[0.125] * 8] * 16) + '}}',
     "best.json: params.schedule must be a list of 17 lists of 8 numbers, got [[0.125, 0.125,"),
    ('{' + F + ', "law": "scheduled", "params": {"schedule": ' + json.dumps([[0] * 8] * 16 + [[0] * 7]) + '}}',
     "best.json: params.schedule[16] must be a list of 8 numbers"),
    ('{' + F + ', "law": "swing_feedback", "params": {"lam": [0, 0]}}',
     "best.json: params.lam: unknown key; allowed: gains, k_swing"),
    ('{' + F + ', "law": "proposed", "params": {"gains": {"kp": [1, 2, -3]}}}',
     "best.json: params.gains: kp[2] must be a positive number, got -3"),
    ('{' + F + ', "law": "proposed", "params": {"gains": [1]}}',
     "best.json: params.gains must be an object of Gains fields, got [1]"),
    ('{' + F + ', "law": "proposed", "options": {"estimator": "kalman"}}',
     "best.json: AdaptiveController.estimator must be one of"),
    ('{' + F + ', "law": "proposed", "options": {"estimator": 1}}',
     "best.json: options.estimator must be a string, got 1"),
    ('{' + F + ', "law": "proposed", "options": {"mcp0": Infinity}}',
     "best.json: options.mcp0 must be a finite number, got Infinity"),
    ('{' + F + ', "law": "proposed", "options": {"friction_feedforward": true}}',
     "best.json: options.friction_feedforward must be false or an object of Friction fields"),
    ('{' + F + ', "law": "proposed", "options": {"friction_feedforward": {"f1": [1, 1, 1], "f2": [1, 1, 1]}}}',
     "best.json: options.friction_feedforward.f3: missing"),
    ('{' + F + ', "law": "proposed", "options": {"friction_feedforward": {"f1": [1, 1, -1], "f2": [1, 1, 1], '
     '"f3": [0, 0, 0]}}}', "best.json: options.friction_feedforward: Friction.f1 must be >= 0"),
    ('{' + F + ', "law": "proposed", "options": {"gravity": 9.8}}',
     "best.json: options.gravity: unknown key; allowed: g, l_min, l_max, mcp0, friction_feedforward"),
    ('{' + F + ', "law": "proposed", "options": []}', "best.json: options must be an object, got []"),
    ('{' + F + ', "law": "pid"}', "best.json: law: must be one of ['enhanced_coupling', 'friction_swing', 'lqr', 'proposed'"),
    ('{' + F + '}', "best.json: law: must be one of"),
    ('{"format": "cranejax.controller/2", "law": "proposed"}',
     'best.json: format: unsupported "cranejax.controller/2"; expected "cranejax.controller/1"'),
    ('{"law": "proposed"}', 'best.json: format: missing; expected "cranejax.controller/1"'),
    ('{' + F + ', "law": "proposed", "extra": 1}', "best.json: extra: unknown key; allowed: format, law"),
    ('{"kp": [1, 2]}', "best.json: kp must be a list of 3 positive numbers"),  # an old gains file
    ('{"kp": [1, 2, 3', "best.json: not valid JSON"),
]


@pytest.mark.parametrize("text,message", BAD)
def test_bad_files_give_one_line_naming_file_and_key(text, message, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "best.json").write_text(text)
    with pytest.raises(ConfigError) as err:
        cj.load_controller("best.json")
    msg = str(err.value)
    assert msg.startswith(message), msg
    assert "\n" not in msg and len(msg) < 300  # a wrong 17 x 8 schedule is not echoed whole


# ------------------------------------------------------------------ replay
SWING = cj.SwingFeedbackController(gains=SANE, k_swing=(2.0, 1.0), estimator="integral", filter_init="plant",
                                   mcp0=0.25)


def _read_csv(path):
    with open(path) as fh:
        rows = list(csv.reader(fh))
    return rows[0], np.array(rows[1:], dtype=float)


def test_simulate_gains_replays_the_file_exactly(tmp_path, strict_json):
    """``cranejax simulate --gains FILE`` with no other controller flag runs the
    file's law and options: the same trajectory as ``cj.simulate`` of that
    controller, to the 17 digits the CSV holds."""
    path = tmp_path / "best.json"
    cj.save_controller(SWING, path)
    out = tmp_path / "run"
    args = ["simulate", "--gains", str(path), "--x64", "--duration", "1.5", "--mass", "2.5",
            "--start", "0", "0", "0.3", "10", "-12", "--no-plots", "--out", str(out)]
    assert main(args) == 0
    exp = cj.experiments.get_experiment("1")
    sc = cj.experiments.make_scenario(exp, "proposed", m_c=2.5,
                                      start=(0, 0, 0.3, 10 * cj.RAD_PER_DEG, -12 * cj.RAD_PER_DEG))
    traj = cj.simulate(SWING, sc, duration=1.5, dtype=np.float64)
    header, data = _read_csv(out / "trajectory.csv")
    np.testing.assert_array_equal(data[:, 1:6], np.asarray(traj.q))
    np.testing.assert_array_equal(data[:, 11:14], np.asarray(traj.u))
    np.testing.assert_array_equal(data[:, 14], np.asarray(traj.m_hat))
    # and it differs from the paper's law with the same gains (the swing terms act)
    paper = cj.simulate(cj.AdaptiveController(gains=SANE, estimator="integral", filter_init="plant", mcp0=0.25),
                        sc, duration=1.5, dtype=np.float64)
    assert np.abs(np.asarray(paper.u) - data[:, 11:14]).max() > 1e-3
    settings = strict_json(out / "metrics.json")["settings"]
    assert settings["controller"] == "swing_feedback" and settings["estimator"] == "integral"
    assert settings["controller_file"] == str(path)


@pytest.mark.parametrize("flags,named", [
    (["--estimator", "integral"], "--estimator"),
    (["--estimator", "paper"], "--estimator"),  # even when it agrees: the file is the controller
    (["--filter-init", "plant"], "--filter-init"),
    (["--mcp0", "0"], "--mcp0"),
    (["--friction-feedforward"], "--friction-feedforward"),
    (["--controller", "proposed"], "--controller"),
    (["--controller", "both"], "--controller"),
])
def test_simulate_refuses_a_flag_the_file_fixes(flags, named, tmp_path, capsys):
    path = tmp_path / "best.json"
    cj.save_controller(SWING, path)
    out = tmp_path / "run"
    assert main(["simulate", "--gains", str(path), *flags, "--duration", "0.02", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and err.startswith(f"cranejax simulate: error: {named}: not allowed with --gains "
                                              f"{path}"), err
    assert not out.exists()


def test_simulate_old_gains_file_still_takes_the_flags(tmp_path):
    path = tmp_path / "old.json"
    SANE.save(path)
    out = tmp_path / "run"
    assert main(["simulate", "--gains", str(path), "--estimator", "integral", "--filter-init", "plant",
                 "--duration", "0.05", "--no-plots", "--x64", "--out", str(out)]) == 0
    sc = cj.experiments.make_scenario(cj.experiments.get_experiment("1"))
    traj = cj.simulate(cj.AdaptiveController(gains=SANE, estimator="integral", filter_init="plant"), sc,
                       duration=0.05, dtype=np.float64)
    _, data = _read_csv(out / "trajectory.csv")
    np.testing.assert_array_equal(data[:, 11:14], np.asarray(traj.u))


# ------------------------------------------------------------------ robustness
def test_robustness_gains_file_replays_the_law(tmp_path):
    cj.save_controller(SWING, tmp_path / "best.json")
    SANE.save(tmp_path / "old.json")
    cfg = rb.parse_config({"controllers": {"tuned": {"gains": "best.json"},
                                           "typed": {"type": "swing_feedback", "gains": "best.json"},
                                           "old": {"type": "proposed", "gains": "old.json", "estimator": "integral"}}},
                          base_dir=str(tmp_path))
    for name in ("tuned", "typed"):
        spec = cfg.controllers[name]
        assert spec.type == "swing_feedback" and spec.from_file
        for friction in (False, True):  # the file fixes the friction feed-forward too
            assert_same_controller(rb.build_controller(spec, cfg, friction=friction), SWING)
    assert_same_controller(rb.build_controller(cfg.controllers["old"], cfg, friction=False),
                           cj.AdaptiveController(gains=SANE, estimator="integral"))
    # the reproducing command is --gains FILE with no controller flags
    sset = rb.make_scenario_set(cfg)
    argv, why = simulate_command(cfg, sset, 0, "tuned")
    assert not why and "--controller" not in argv and argv[argv.index("--gains") + 1] == str(tmp_path / "best.json")


@pytest.mark.parametrize("entry,key", [
    ({"gains": "best.json", "estimator": "paper"}, "controllers.c.estimator: fixed by the controller file best.json"),
    ({"gains": "best.json", "friction_feedforward": "auto"}, "controllers.c.friction_feedforward: fixed by"),
    ({"gains": "best.json", "type": "proposed"}, "controllers.c.type: 'proposed' conflicts with the controller file"),
    ({"gains": "bad.json"}, "controllers.c.gains: "),
    ({"type": "swing_feedback", "k_swing": [1, "a"]}, 'controllers.c.k_swing[1] must be a finite number, got "a"'),
    ({"type": "scheduled", "schedule": [[0.0]]}, "controllers.c.schedule must be a list of 17 lists of 8 numbers"),
    ({"type": "enhanced_coupling", "k_swing": [1, 1]}, "controllers.c.k_swing: unknown key"),
])
def test_robustness_conflicting_or_bad_entries_name_the_key(entry, key, tmp_path):
    cj.save_controller(SWING, tmp_path / "best.json")
    (tmp_path / "bad.json").write_text('{"format": "cranejax.controller/1", "law": "swing_feedback", '
                                       '"params": {"k_swing": "a"}}')
    with pytest.raises(ConfigError) as err:
        rb.parse_config({"controllers": {"c": entry}}, base_dir=str(tmp_path))
    assert str(err.value).startswith(key), str(err.value)


def test_robustness_inline_swing_law_builds_through_the_registry(tmp_path):
    cfg = rb.parse_config({"controllers": {"s": {"type": "swing_feedback", "k_swing": [2.0, 1.0],
                                                 "friction_feedforward": "auto", "estimator": "integral"}}})
    on = rb.build_controller(cfg.controllers["s"], cfg, friction=True)
    off = rb.build_controller(cfg.controllers["s"], cfg, friction=False)
    assert type(on) is cj.SwingFeedbackController and on.friction_feedforward is cj.PAPER_FRICTION
    assert off.friction_feedforward is None
    np.testing.assert_array_equal(off.k_swing, [2.0, 1.0])
