"""``cranejax tune``: config errors name the key; the optimiser loop's guard
skips a non-finite step; a run killed with SIGKILL resumes without losing a
finished iteration and ends exactly where an uninterrupted run ends.

The loop tests run the real command in subprocesses on a tiny problem
(4 scenarios, 0.5 s horizon) sharing one persistent JAX compilation cache, so
the rollout gradient is compiled once for the module."""

import json
import os
import signal
import subprocess
import sys
import time

import jax
import numpy as np
import pytest
from helpers import shared_cache_env

import cranejax
from cranejax.cli import main
from tuning import config as cfgmod
from tuning.optimize import guarded_update, make_optimizer, read_history

#: ``cranejax tune`` with a test callback (``Tuner(on_iteration=...)``): --sleep S, --nan-at K
HOOKED = os.path.join(os.path.dirname(os.path.abspath(__file__)), "tune_hooked.py")

TINY = """
[run]
seed = 7
iterations = 6
progress = false
[scenarios]
batch_size = 4
m_c = { uniform = [0.5, 3.0] }
start_theta1_deg = { uniform = [-15.0, 15.0] }
start_theta2_deg = { uniform = [-15.0, 15.0] }
[simulation]
duration = 0.5
record_every = 0.05
[gains]
frozen = ["kl"]
[cost]
settle_time = 0.3
[optimizer]
learning_rate = 0.05
schedule = "cosine"
clip_norm = 1.0
"""


def write(tmp_path, text, name="c.toml"):
    p = tmp_path / name
    p.write_text(text)
    return str(p)


# ------------------------------------------------------------ config errors
BAD = [
    ("[run]\nitertions = 3\n", "run.itertions: unknown key"),
    ("[optimiser]\nname = 'adam'\n", "optimiser: unknown section"),
    ("[optimizer]\nlearning_rate = -1\n", "optimizer.learning_rate: must be > 0"),
    ("[optimizer]\nname = 'lbfgs'\n", "optimizer.name: must be one of"),
    ("[scenarios]\nm_c = { uniform = [3.0, 0.5] }\n", "scenarios.m_c.uniform: lower end 3.0 exceeds upper end 0.5"),
    ("[scenarios]\nm_c = 'heavy'\n", "scenarios.m_c: must be a number"),
    ("[scenarios]\ntarget_l = 1.5\n", "target_l must lie inside the cable bounds"),
    ("[scenarios]\nbatch_size = 2.5\n", "scenarios.batch_size: must be an integer"),
    ("[simulation]\ncontrol_period = 0.0055\n", "simulation.control_period"),
    ("[simulation]\nduration = 1.01\n", "simulation.duration"),
    ("[gains]\nfree = ['kp', 'kq']\n", "gains.free: unknown gain 'kq'"),
    ("[gains.upper]\nkp = [1, 2]\n", "gains.upper.kp: must be a number or a list of 3 numbers"),
    ("[gains.upper]\nkp = 10.0\n", "base gain kp[0] = 35.0 lies outside its bounds"),
    ("[cost.weights]\nswing = 1.0\n", "cost.weights.swing: unknown cost term"),
    ("[cost]\naggregate = 'median'\n", "cost.aggregate: must be one of"),
    ("[curriculum]\nstages = [{from = 5, duration = 2.0}]\n", "curriculum.stages[0].from"),
    ("[curriculum]\nstages = [{from = 0, horizon = 2.0}]\n", "curriculum.stages[0].horizon: unknown key"),
    ("[controller]\ninit_gains = 'missing.json'\n", "controller.init_gains: no such gains file"),
    ("[controller]\nestimator = 'kalman'\n", "controller.estimator: must be one of"),
    ("[controller]\nlaws = 'scheduled'\n", "controller.laws: unknown key (did you mean 'law'?)"),
    ("[controller]\nlaw = 'pid'\n", "controller.law: must be one of ['enhanced_coupling', 'friction_swing', 'proposed', "
                                     "'scheduled', 'swing_feedback']"),
    ("[controller]\nlaw = 'lqr'\n", "controller.law: must be one of"),
    ("[cost]\nfilter_radius = 2.0\n", "cost.filter_radius: removed: the controller's filter is now advanced by its "
                                      "exact zero-order-hold update"),
    ("[cost.weights]\nfilter_margin = 1000.0\n", "cost.weights.filter_margin: removed"),
    ("[gains]\nfree = ['kp', 'k_swing']\n", "gains.free: unknown gain 'k_swing' of AdaptiveController"),
    ("[gains]\nscale_floor = 0.0\n", "gains.scale_floor: must be > 0"),
    ("[controller]\nlaw = 'swing_feedback'\n[controller.params]\nk_swing = [1.0]\n",
     "controller.params.k_swing: must be a number or a list of 2 numbers"),
    ("[controller]\nlaw = 'enhanced_coupling'\n[controller.params]\nlam = ['a', 1.0]\n",
     "controller.params.lam: must be a number or a list of 2 numbers"),
    ("[controller]\nlaw = 'swing_feedback'\n[controller.params]\nkp = 1.0\n",
     "controller.params.kp: a gain; set gains in [controller.gains]"),
    ("[controller]\nlaw = 'swing_feedback'\n[gains.lower]\nk_swing = 0.0\n",
     "signed parameter k_swing[0]: give both a lower and an upper bound"),
    ("[controller]\nlaw = 'swing_feedback'\n[controller.params]\nk_swing = [2.0, 1.0]\n[gains.lower]\n"
     "k_swing = 0.0\n[gains.upper]\nk_swing = [5.0, 0.5]\n", "base value k_swing[1] = 1.0 lies outside its bounds"),
    ("[controller]\nlaw = 'scheduled'\n[gains]\nfrozen = ['schedule.foo']\n",
     "gains.frozen: parameter 'schedule.foo': unknown row 'foo' of schedule"),
    ("[controller]\nlaw = 'scheduled'\n[gains.upper]\n'schedule[2]' = [1.0, 2.0]\n",
     "gains.upper.schedule[2]: must be a number or a list of 8 numbers"),
    ("[run\n", "not valid TOML"),
]


@pytest.mark.parametrize("text,message", BAD)
def test_bad_config_is_a_usage_error_naming_the_key(tmp_path, capsys, text, message):
    path = write(tmp_path, text)
    rc = main(["tune", "--config", path, "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert rc == 2
    assert message in err, err
    assert len(err.strip().splitlines()) == 1
    assert not (tmp_path / "out" / "history.jsonl").exists()


def test_start_controller_of_each_law(tmp_path):
    """[controller] law builds that law; [controller.params] sets its other parameters; an init_gains
    controller file gives the gains and those parameters the law has, never its options."""
    import tomllib

    gains = cranejax.Gains.from_dict(dict(cfgmod.SANE_GAINS, kp=[30.0, 80.0, 390.0]))
    swing = cranejax.build_controller("swing_feedback", gains=gains, k_swing=[3.0, -1.0], estimator="integral")
    f = tmp_path / "swing.json"
    cranejax.save_controller(swing, f)
    row = [0.1 * j for j in range(8)]
    cfg = cfgmod.validate(tomllib.loads(f'[controller]\nlaw = "scheduled"\ninit_gains = "{f}"\n'
                                        f'[controller.params]\n"schedule.kv1[2]" = {row}\n"schedule[16][7]" = -2.0\n'
                                        '[controller.gains]\nkm2 = 0.5\n'))
    c = cfgmod.controller(cfg)
    assert type(c) is cranejax.ScheduledController and c.estimator == "paper"  # the config's options
    np.testing.assert_array_equal(np.asarray(c.k_swing), [3.0, -1.0])
    assert c.gains.to_dict() == dict(gains.to_dict(), km2=0.5)
    w = np.zeros((17, 8))
    w[5], w[16, 7] = row, -2.0
    np.testing.assert_array_equal(np.asarray(c.schedule), w)
    assert cfgmod.param_space(cfg).size == 156
    # the whole schedule, nested row by row; the paper's law from the swing file takes its gains only
    cfg = cfgmod.validate(tomllib.loads(f'[controller]\nlaw = "scheduled"\n[controller.params]\nschedule = {w.tolist()}\n'))
    np.testing.assert_array_equal(np.asarray(cfgmod.controller(cfg).schedule), w)
    cfg = cfgmod.validate(tomllib.loads(f'[controller]\nlaw = "paper"\ninit_gains = "{f}"\n[gains]\nfrozen = ["kl"]\n'))
    c = cfgmod.controller(cfg)
    assert type(c) is cranejax.AdaptiveController and cfg["controller"]["law"] == "proposed"
    assert c.gains.to_dict() == gains.to_dict() and cfgmod.param_space(cfg).size == 17
    legacy = tmp_path / "legacy.json"
    gains.save(legacy)  # an old flat gains file
    cfg = cfgmod.validate(tomllib.loads(f'[controller]\nlaw = "enhanced_coupling"\ninit_gains = "{legacy}"\n'
                                        '[controller.params]\n"lam.x" = -0.2\n'))
    c = cfgmod.controller(cfg)
    assert c.gains.to_dict() == gains.to_dict()
    np.testing.assert_array_equal(np.asarray(c.lam), [0.0, -0.2])
    assert c.friction_feedforward is None
    # friction feed-forward: the paper's identified friction, kept in the controller file
    cfg = cfgmod.validate(tomllib.loads('[controller]\nlaw = "swing_feedback"\nfriction_feedforward = true\n'))
    def same_friction(c):
        got, paper = (jax.tree.leaves(f) for f in (c.friction_feedforward, cranejax.PAPER_FRICTION))
        return len(got) == len(paper) and all(np.array_equal(a, b) for a, b in zip(got, paper))

    c = cfgmod.controller(cfg)
    assert same_friction(c)
    cranejax.save_controller(c, tmp_path / "ff.json")
    assert same_friction(cranejax.load_controller(tmp_path / "ff.json"))
    lqr = tmp_path / "lqr.json"
    cranejax.save_controller(cranejax.build_controller("lqr"), lqr)
    with pytest.raises(cfgmod.ConfigError, match="controller.init_gains: .*lqr.json holds a LQRController, which has no gains"):
        cfgmod.validate(tomllib.loads(f'[controller]\ninit_gains = "{lqr}"\n'))


def test_missing_config_and_file(tmp_path, capsys):
    assert main(["tune", "--out", str(tmp_path / "o")]) == 2
    assert "--config is required" in capsys.readouterr().err
    assert main(["tune", "--config", str(tmp_path / "nope.toml"), "--out", str(tmp_path / "o")]) == 2
    assert "nope.toml" in capsys.readouterr().err


def test_help(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["tune", "--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    for word in ("--config", "--out", "--resume", "history.jsonl", "best_gains.json"):
        assert word in out


def test_example_config_is_valid():
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    cfg, _ = cfgmod.load(os.path.join(root, "configs", "tune_exp1.toml"))
    assert cfg["scenarios"]["m_c"] == {"uniform": [0.5, 3.0]}
    assert cfg["scenarios"]["start_theta1_deg"] == cfg["scenarios"]["start_theta2_deg"] == {"uniform": [-15.0, 15.0]}
    assert cfg["simulation"]["control_period"] == 0.005 and not cfg["simulation"]["continuous"]
    assert cfg["evaluation"]["seed"] != cfg["run"]["seed"]


# ------------------------------------------------------------ guard (unit)
def test_guarded_update_skips_non_finite_steps():
    import jax.numpy as jnp

    opt, _ = make_optimizer(cfgmod.defaults()["optimizer"], 10)
    z = jnp.zeros(3)
    state = opt.init(z)
    for J, g, why in [(jnp.nan, jnp.ones(3), "objective"), (1.0, jnp.asarray([1.0, jnp.inf, 0.0]), "gradient")]:
        z2, s2, skipped, reason = guarded_update(opt, z, state, J, g)
        assert skipped and why in reason
        assert z2 is z and s2 is state
    z2, s2, skipped, reason = guarded_update(opt, z, state, 1.0, jnp.ones(3))
    assert not skipped and reason is None and not np.allclose(np.asarray(z2), 0.0)


# ------------------------------------------------------------ loop (subprocess)
@pytest.fixture(scope="module")
def env(tmp_path_factory):
    cache = tmp_path_factory.mktemp("jax_cache")
    return shared_cache_env(cache)


def tune(args, env, **kw):
    return subprocess.run([sys.executable, "-m", "cranejax", "tune", *args], env=env, capture_output=True,
                          text=True, timeout=900, **kw)


def uninterrupted(tmp_path_factory, env, text):
    """(config path, output folder) of a finished ``cranejax tune`` run of the config ``text``."""
    d = tmp_path_factory.mktemp("ref")
    cfg = d / "tiny.toml"
    cfg.write_text(text)
    out = d / "out"
    r = tune(["--config", str(cfg), "--out", str(out)], env)
    assert r.returncode == 0, r.stderr
    return cfg, out


@pytest.fixture(scope="module")
def reference(tmp_path_factory, env):
    return uninterrupted(tmp_path_factory, env, TINY)


def load_gains(path):
    """The controller file at ``path`` as its (strict JSON) dict: law, options, parameters."""
    return cranejax.controller_to_dict(cranejax.load_controller(path))


TINY_SWING = TINY + """
[controller]
law = "swing_feedback"
[controller.params]
k_swing = [2.0, 1.0]
"""


@pytest.fixture(scope="module")
def swing_reference(tmp_path_factory, env):
    return uninterrupted(tmp_path_factory, env, TINY_SWING)


@pytest.mark.slow
def test_run_writes_history_best_gains_and_result(reference):
    cfg, out = reference
    rows = read_history(out / "history.jsonl")
    assert [r["iteration"] for r in rows] == list(range(7)) and rows[-1]["final"]
    for r in rows[:-1]:
        assert {"cost", "terms", "n_failed", "grad_norm", "lr", "skipped", "gains"} <= set(r)
        assert r["skipped"] is False
    costs = [r["cost"] for r in rows]
    assert costs[-1] < costs[0]  # it descends
    best = cranejax.load_controller(out / "best_gains.json")  # the file `cranejax simulate --gains` replays
    result = json.loads((out / "result.json").read_text())
    assert result["best_cost"] == min(costs)
    assert result["simulate_command"] == f"cranejax simulate --gains {out / 'best_gains.json'}"  # the file says it all
    assert result["parameters"] == 17
    assert type(best) is cranejax.AdaptiveController and best.estimator == "paper"
    tuned_for = json.loads((out / "best_gains.json").read_text())["tuned_for"]  # what it was tuned on
    assert tuned_for["envelope"]["m_c"] == [0.5, 3.0] and tuned_for["plant"]["friction"] is False
    assert float(best.gains.kl) == pytest.approx(0.01)  # frozen


@pytest.mark.slow
def test_every_written_json_is_strict(reference, strict_json):
    """config.json, history.jsonl, best/final gains and result.json hold no NaN/Infinity."""
    _, out = reference
    files = sorted(out.glob("*.json")) + sorted(out.glob("*.jsonl"))
    assert {"config.json", "history.jsonl", "best_gains.json", "final_gains.json", "result.json"} <= {f.name for f in files}
    for f in files:
        strict_json(f)


@pytest.mark.slow
def test_existing_out_without_resume_is_refused(reference, capsys):
    cfg, out = reference
    assert main(["tune", "--config", str(cfg), "--out", str(out)]) == 2
    assert "--resume" in capsys.readouterr().err


@pytest.mark.slow
@pytest.mark.parametrize("run", ["reference", "swing_reference"])
def test_kill_and_resume_loses_nothing_and_matches_uninterrupted(run, request, env, tmp_path):
    cfg, ref_out = request.getfixturevalue(run)
    out = tmp_path / "killed"
    proc = subprocess.Popen([sys.executable, HOOKED, "--sleep", "1.5", "--config", str(cfg), "--out", str(out)],
                            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 600
    try:
        while time.time() < deadline and len(read_history(out / "history.jsonl")) < 2:
            time.sleep(0.05)
            assert proc.poll() is None, "the run ended before it could be killed"
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    before = read_history(out / "history.jsonl")
    assert 2 <= len(before) < 6 and proc.returncode == -signal.SIGKILL
    assert not (out / "result.json").exists()

    r = tune(["--out", str(out), "--resume"], env)  # no --config: the stored one is used
    assert r.returncode == 0, r.stderr
    after = read_history(out / "history.jsonl")
    ref = read_history(ref_out / "history.jsonl")
    assert [a["iteration"] for a in after] == list(range(7))
    timing = ("time_s", "elapsed_s")
    strip = lambda r: {k: v for k, v in r.items() if k not in timing}
    # finished (checkpointed) iterations are kept exactly as they were; the last line seen before
    # the kill may belong to an iteration killed before its checkpoint: it is redone identically
    # (timings aside)
    for a, b in zip(before[:-1], after):
        assert a == b
    assert strip(before[-1]) == strip(after[len(before) - 1])
    for a, b in zip(after, ref):  # and the whole run equals the uninterrupted one
        assert a["cost"] == b["cost"] and a["gains"] == b["gains"] and a.get("params") == b.get("params")
    assert load_gains(out / "final_gains.json") == load_gains(ref_out / "final_gains.json")
    assert load_gains(out / "best_gains.json") == load_gains(ref_out / "best_gains.json")
    if run == "swing_reference":
        assert load_gains(out / "best_gains.json")["law"] == "swing_feedback"
        assert after[0]["params"]["k_swing"] == [2.0, 1.0] and after[-1]["params"]["k_swing"] != [2.0, 1.0]


@pytest.mark.slow
def test_non_finite_step_is_skipped_and_reported(reference, env, tmp_path):
    cfg, _ = reference
    out = tmp_path / "nan"
    r = subprocess.run([sys.executable, HOOKED, "--nan-at", "2", "--config", str(cfg), "--out", str(out)], env=env,
                       capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr
    rows = read_history(out / "history.jsonl")
    assert rows[2]["skipped"] is True and "non-finite gradient" in rows[2]["reason"]
    assert rows[3]["gains"] == rows[2]["gains"]  # the bad step was not applied
    assert all(not r["skipped"] for i, r in enumerate(rows[:-1]) if i != 2)
    assert json.loads((out / "result.json").read_text())["skipped"] == 1
    assert "1 skipped step" in r.stdout
