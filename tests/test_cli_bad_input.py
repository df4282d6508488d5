"""No bad input escapes the three CLIs (``cranejax simulate``, ``robustness``,
``tune``): each answers with exactly one line on stderr naming the flag or
key, exit code 2, no traceback, and every file that was there before is
byte-identical after (nothing created either).

(a) ``CASES`` below is the record of the bad inputs tried by hand, as a
    hostile user would: NaN, inf, negative, huge, strings and empty values
    for flags; missing files, folders given as files and files as folders;
    config files that are binary, not UTF-8, empty or not TOML; keys with
    the wrong types; output paths that are empty, an existing file, under a
    file or unwritable; existing outputs without ``--resume``.  More config
    keys with wrong types are covered per key in ``test_robustness.py`` and
    ``test_tuning_cli.py``; time settings and gains files with their own tests.
(b) ``test_random_input_*``: hypothesis draws random flag values and random
    config edits (deleted keys, values replaced by random types, optional and
    unknown keys added) for all three CLIs, runs them in process and asserts
    exit 0 or exit 2 with one line, never a traceback, and the workspace's
    files untouched.  To stay fast it stops each run where the expensive part
    would start: ``cranejax.simulate`` and ``tuning.optimize.Tuner.run`` are
    replaced by a function raising ``Started`` (so everything before them —
    parsing, checks, config, controllers, output folders — runs for real).
    ``test_random_simulate_flags_real_runs`` (slow) runs simulate for real.
(c) Ctrl-C: one line telling how to resume, exit 130, and the resume works.
"""

from __future__ import annotations

import contextlib
import copy
import json
import os
import shlex
import tempfile

import pytest
from helpers import run_main
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

import cranejax
import tuning.optimize

# ------------------------------------------------------------ workspace
STUDY = {"study": {"name": "fuzz", "seed": 1, "samples_per_cell": 1},
         "simulation": {"duration": 0.1},
         "controllers": {"p": {"type": "proposed"}},
         "factors": {"m_c": {"grid": [1.0, 2.0]}, "start_theta1_deg": 3.0},
         "run": {"batch_size": 2}}
TUNE = {"run": {"seed": 1, "iterations": 2, "progress": False},
        "scenarios": {"batch_size": 2, "m_c": {"uniform": [0.8, 1.5]}},
        "simulation": {"duration": 0.2, "record_every": 0.05},
        "cost": {"settle_time": 0.1}}


def toml_value(v) -> str:
    """A TOML literal for v (tables inline): enough TOML for the tests."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return {"nan": "nan", "inf": "inf", "-inf": "-inf"}.get(repr(v), repr(v))
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    return "{" + ", ".join(f"{json.dumps(k)} = {toml_value(x)}" for k, x in v.items()) + "}"


def dump_toml(cfg: dict) -> str:
    top = [f"{json.dumps(k)} = {toml_value(v)}" for k, v in cfg.items() if not isinstance(v, dict)]
    tables = [f"[{json.dumps(k)}]\n" + "".join(f"{json.dumps(kk)} = {toml_value(vv)}\n" for kk, vv in v.items())
              for k, v in cfg.items() if isinstance(v, dict)]
    return "\n".join(top) + "\n" + "\n".join(tables)


def make_workspace(root) -> None:
    """The files the bad inputs point at (paths relative to ``root``)."""
    files = {
        "file.txt": b"precious\n",
        "dir/keep.txt": b"keep me\n",
        "bin.toml": b"\xff\xfe\x00\x81 not text",
        "text.toml": b"this is not TOML\n",
        "empty.json": b"",
        "list.json": b"[1, 2, 3]",
        "taken.json": b'{"mine": true}\n',
        "gains_bad.json": b'{"kp": "abc"}',
        "ctrl.json": b'{"format": "cranejax.controller/1", "law": "swing_feedback"}',
        "ctrl_bad.json": b'{"format": "cranejax.controller/1", "law": "swing_feedback", "params": {"k_swing": "a"}}',
        "study.toml": dump_toml(STUDY).encode(),
        "nofactors.toml": dump_toml({k: v for k, v in STUDY.items() if k != "factors"}).encode(),
        "slash.toml": dump_toml(dict(STUDY, study={"name": "a/b"})).encode(),
        "tune.toml": dump_toml(TUNE).encode(),
        "study_done/plan.json": b"{}\n",
        "study_done/metrics.csv": b"scenario\n0\n",
        "foreign/metrics.csv": b"not a study of ours\n",
        "run_done/history.jsonl": b'{"iteration": 0}\n',
        "run_done/config.json": b"{}\n",
        "run_bad/config.json": b"{not json",
        "run_list/config.json": b"[1]",
    }
    for name, data in files.items():
        path = os.path.join(root, name)
        os.makedirs(os.path.dirname(path), exist_ok=True)
        with open(path, "wb") as fh:
            fh.write(data)


def snapshot(root) -> dict:
    out = {}
    for d, dirs, files in os.walk(root):
        for n in dirs:
            out[os.path.relpath(os.path.join(d, n), root)] = None
        for n in files:
            with open(os.path.join(d, n), "rb") as fh:
                out[os.path.relpath(os.path.join(d, n), root)] = fh.read()
    return out


class Started(Exception):
    """Raised in place of the expensive part of a run (see the docstring)."""


def _started(*args, **kwargs):
    raise Started


def run_cli(argv):
    """(exit code or "started", stderr) of ``cranejax ARGV`` run in process;
    any other exception propagates (a traceback is a test failure)."""
    return run_main(argv, stop=Started)


def assert_one_line_error(rc, err, *names):
    lines = [line for line in err.splitlines() if line.strip()]
    assert rc == 2, (rc, err)
    assert len(lines) == 1 and "Traceback" not in err, err
    for name in names:  # "record_every" and "--record-every" both name the option
        assert name.lstrip("-").replace("_", "-") in lines[0].replace("_", "-"), (name, lines[0])


# ------------------------------------------------------------ (a) the table
UNWRITABLE = "/proc/cranejax-test/out"  # mkdir fails there, also for root
S = ["simulate", "--no-plots", "--duration", "0.02"]
R = ["robustness", "--quiet", "--no-figures"]

CASES = [
    # --- simulate: output folder
    (S + ["--out", ""], "--out"),
    (S + ["--out", "file.txt"], "--out"),
    (S + ["--out", "file.txt/sub"], "--out"),
    (S + ["--out", "dir/keep.txt/deeper/x"], "--out"),
    pytest.param(S + ["--out", UNWRITABLE], "--out",
                 marks=pytest.mark.skipif(not os.path.isdir("/proc"), reason="needs /proc")),
    # --- simulate: numbers
    (["simulate", "--duration", "nan"], "--duration"),
    (["simulate", "--duration", "inf"], "--duration"),
    (["simulate", "--duration", "-1"], "--duration"),
    (["simulate", "--duration", "0"], "--duration"),
    (["simulate", "--duration", "abc"], "--duration"),
    (["simulate", "--duration", ""], "--duration"),
    (["simulate", "--dt", "0"], "--dt"),
    (["simulate", "--dt", "-inf"], "--dt"),
    (S + ["--control-period", "0.0055"], "control-period"),
    (S + ["--record-every", "0.003"], "record-every"),
    (S + ["--control-period", "1e-320"], "control-period"),  # 0.01 s / period overflowed (found by (b))
    (["simulate", "--mass", "-1"], "--mass"),
    (["simulate", "--mass", "nan"], "--mass"),
    (S + ["--mass", "1e39"], "--mass"),
    (S + ["--target", "1e300", "0", "0.5"], "--target"),
    (["simulate", "--target", "0", "0", "2"], "--target"),
    (["simulate", "--start", "0", "0", "0.5", "95", "0"], "--start"),
    (["simulate", "--start", "0", "0", "0.5", "0"], "--start"),
    (["simulate", "--kick", "nan", "0", "0"], "--kick"),
    (["simulate", "--u-max", "0", "1", "1"], "--u-max"),
    (["simulate", "--sensor-resolution", "-1", "0", "0", "0", "0"], "--sensor-resolution"),
    (["simulate", "--mcp0", "nan"], "--mcp0"),
    (["simulate", "--m-t", "0"], "--m-t"),
    (["simulate", "--J", "inf"], "--J"),
    (["simulate", "--experiment", "9"], "--experiment"),
    (["simulate", "--estimator", "kalman"], "--estimator"),
    (["simulate", "--no-such-flag"], "--no-such-flag"),
    # --- simulate: gains files
    (S + ["--gains", "dir"], "--gains"),
    (S + ["--gains", "missing.json"], "--gains"),
    (S + ["--gains", "empty.json"], "--gains"),
    (S + ["--gains", "list.json"], "--gains"),
    (S + ["--gains", "gains_bad.json"], "--gains"),
    (S + ["--gains", "bin.toml"], "--gains"),
    (S + ["--controller", "lqr", "--gains", "taken.json"], "--gains"),
    (S + ["--gains", "ctrl_bad.json"], "--gains"),  # a controller file with a bad parameter
    (S + ["--gains", "ctrl.json", "--estimator", "paper"], "--estimator"),  # a flag the file fixes
    (S + ["--gains", "ctrl.json", "--controller", "lqr"], "--controller"),
    # --- simulate: replays
    (["simulate", "--replay", "missing.json"], "--replay"),
    (["simulate", "--replay", "dir"], "--replay"),
    (["simulate", "--replay", "list.json"], "--replay"),
    (["simulate", "--replay", "taken.json"], "--replay"),
    (["simulate", "--replay", "bin.toml"], "--replay"),
    (["simulate", "--replay", ""], "--replay"),
    (["simulate", "--replay", "taken.json", "--mass", "2"], "--mass"),
    # --- plot
    (["plot", "dir"], "DIR"),
    (["plot", "missing"], "DIR"),
    (["plot", "file.txt"], "DIR"),
    (["plot", "study_done"], "DIR"),
    (["plot", "dir", "--out", "file.txt"], "--out"),
    # --- robustness: config
    (R, "--config"),
    (R + ["--config", ""], "--config"),
    (R + ["--config", "missing.toml", "--dry-run"], "--config"),
    (R + ["--config", "dir", "--dry-run"], "--config"),
    (R + ["--config", "text.toml", "--dry-run"], "text.toml"),
    (R + ["--config", "bin.toml", "--dry-run"], "--config"),
    (R + ["--config", "slash.toml"], "study.name"),
    # --- robustness: output folder and files
    (R + ["--config", "study.toml", "--out", ""], "--out"),
    (R + ["--config", "study.toml", "--out", "file.txt"], "--out"),
    (R + ["--config", "study.toml", "--out", "file.txt/sub"], "--out"),
    pytest.param(R + ["--config", "study.toml", "--out", UNWRITABLE], "--out",
                 marks=pytest.mark.skipif(not os.path.isdir("/proc"), reason="needs /proc")),
    (R + ["--config", "study.toml", "--out", "study_done"], "--resume"),
    (R + ["--config", "study.toml", "--out", "foreign"], "--out"),
    (R + ["--config", "study.toml", "--out", "foreign", "--resume"], "--out"),
    (R + ["--config", "study.toml", "--out", "study_done", "--resume"], "--resume"),
    (R + ["--config", "study.toml", "--export-scenarios", "taken.json"], "--export-scenarios"),
    (R + ["--config", "study.toml", "--export-scenarios", "dir"], "--export-scenarios"),
    (R + ["--config", "study.toml", "--export-scenarios", ""], "--export-scenarios"),
    (R + ["--config", "study.toml", "--export-scenarios", "nowhere/s.json"], "--export-scenarios"),
    (R + ["--config", "study.toml", "--export-scenarios", "file.txt/s.json"], "--export-scenarios"),
    (R + ["--config", "study.toml", "--export-scenarios", "s.txt"], "--export-scenarios"),
    # --- robustness: other flags
    (R + ["--config", "nofactors.toml", "--scenarios", "missing.npz", "--dry-run"], "--scenarios"),
    (R + ["--config", "nofactors.toml", "--scenarios", "dir", "--dry-run"], "--scenarios"),
    (R + ["--config", "nofactors.toml", "--scenarios", "taken.json", "--dry-run"], "--scenarios"),
    (R + ["--config", "nofactors.toml", "--scenarios", "list.json", "--dry-run"], "--scenarios"),
    (R + ["--config", "nofactors.toml", "--scenarios", "empty.json", "--dry-run"], "--scenarios"),
    (R + ["--config", "nofactors.toml", "--scenarios", "", "--dry-run"], "--scenarios"),
    (R + ["--config", "study.toml", "--scenarios", "taken.json", "--dry-run"], "--scenarios"),
    (R + ["--config", "study.toml", "--batch-size", "0", "--dry-run"], "--batch-size"),
    (R + ["--config", "study.toml", "--batch-size", "1e9", "--dry-run"], "--batch-size"),
    (R + ["--config", "study.toml", "--show", "-1"], "--show"),
    (R + ["--config", "study.toml", "--show", "1000000"], "--show"),
    (R + ["--config", "study.toml", "--show", "abc"], "--show"),
    # --- tune
    (["tune", "--config", "tune.toml"], "--out"),
    (["tune", "--config", "tune.toml", "--out", ""], "--out"),
    (["tune", "--config", "tune.toml", "--out", "file.txt"], "--out"),
    (["tune", "--config", "tune.toml", "--out", "file.txt/sub"], "--out"),
    pytest.param(["tune", "--config", "tune.toml", "--out", UNWRITABLE], "--out",
                 marks=pytest.mark.skipif(not os.path.isdir("/proc"), reason="needs /proc")),
    (["tune", "--config", "tune.toml", "--out", "run_done"], "--resume"),
    (["tune", "--out", "dir", "--resume"], "--config"),
    (["tune", "--out", "run_bad", "--resume"], "--resume"),
    (["tune", "--out", "run_list", "--resume"], "--resume"),
    (["tune", "--config", "missing.toml", "--out", "o"], "--config"),
    (["tune", "--config", "dir", "--out", "o"], "--config"),
    (["tune", "--config", "text.toml", "--out", "o"], "TOML"),
    (["tune", "--config", "bin.toml", "--out", "o"], "--config"),
]


@pytest.mark.parametrize("argv, name", CASES)
def test_bad_input_one_line_exit_2_nothing_touched(tmp_path, monkeypatch, argv, name):
    make_workspace(tmp_path)
    monkeypatch.chdir(tmp_path)
    before = snapshot(tmp_path)
    rc, err = run_cli(argv)
    assert_one_line_error(rc, err, name)
    assert snapshot(tmp_path) == before


def test_valid_workspace_inputs_run(tmp_path, monkeypatch):
    """The workspace's good files are good: the refusals above are about the
    flag under test, not a broken fixture."""
    make_workspace(tmp_path)
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(tuning.optimize.Tuner, "run", _started)
    assert run_cli(["robustness", "--config", "study.toml", "--dry-run"])[0] == 0
    assert run_cli(["robustness", "--config", "study.toml", "--export-scenarios", "dir/s.json"])[0] == 0
    assert run_cli(["robustness", "--config", "nofactors.toml", "--scenarios", "dir/s.json", "--dry-run"])[0] == 0
    assert run_cli(["tune", "--config", "tune.toml", "--out", "dir"])[0] == "started"  # other files may stay
    assert (tmp_path / "dir" / "keep.txt").read_bytes() == b"keep me\n"


# ------------------------------------------------------------ (b) hypothesis
TEXT = st.text(st.characters(blacklist_categories=("Cs",), blacklist_characters="\x00"), max_size=8)
NUMBER = st.one_of(st.floats(allow_nan=True, allow_infinity=True).map(repr), st.integers(-10**6, 10**6).map(str),
                   st.sampled_from(["", "abc", "nan", "-inf", "1e999", "1e-320", "0", "-0.0", "5", "0.5"]), TEXT)
PATH = st.one_of(st.sampled_from(["", "file.txt", "file.txt/sub", "dir", "dir/keep.txt", "missing.json", "new/out",
                                  "bin.toml", "text.toml", "taken.json", "list.json", "empty.json", "study_done",
                                  "foreign", "run_done", "run_bad", UNWRITABLE]), TEXT)


def choice(*good):
    return st.one_of(st.sampled_from(good), TEXT)


SIMULATE_FLAGS = {  # flag: strategy of its value(s) (None: a switch)
    "--experiment": choice("1", "2", "3a", "3b"), "--controller": choice("proposed", "lqr", "both"),
    "--gains": PATH, "--mass": NUMBER, "--target": st.lists(NUMBER, min_size=3, max_size=3),
    "--start": st.lists(NUMBER, min_size=5, max_size=5), "--duration": NUMBER, "--dt": NUMBER,
    "--control-period": NUMBER, "--continuous": None, "--record-every": NUMBER, "--friction": None,
    "--kick": st.lists(NUMBER, min_size=3, max_size=3), "--u-max": st.lists(NUMBER, min_size=3, max_size=3),
    "--sensor-resolution": st.lists(NUMBER, min_size=5, max_size=5), "--m-t": NUMBER, "--J": NUMBER,
    "--friction-feedforward": None, "--estimator": choice("paper", "integral"),
    "--filter-init": choice("paper", "plant"), "--mcp0": NUMBER, "--x64": None, "--out": PATH,
}
ROBUSTNESS_FLAGS = {"--out": PATH, "--resume": None, "--batch-size": NUMBER, "--scenarios": PATH,
                    "--export-scenarios": PATH, "--show": NUMBER, "--dry-run": None, "--list-factors": None}
TUNE_FLAGS = {"--out": PATH, "--resume": None, "--no-progress": None}

LEAF = st.one_of(st.booleans(), st.integers(-3, 40), st.floats(allow_nan=True, allow_infinity=True), TEXT,
                 st.sampled_from(["paper", "auto", "lqr", "proposed", "float64", "cosine", "kp", "m_c"]))
# integers stay small: scenario counts beyond memory are the config's size limit
LIST = st.lists(st.one_of(LEAF, st.lists(LEAF, max_size=2)), max_size=3)
VALUE = st.one_of(LEAF, LIST, st.dictionaries(st.sampled_from(["grid", "uniform", "value", "type", "from", "x"]),
                                              st.one_of(LEAF, LIST), max_size=2))
ROBUSTNESS_OPTIONAL = ["study.scenario_file", "simulation.dt", "simulation.dtype", "simulation.record_every",
                       "factors.friction", "factors.kick_time", "factors.kick_speed_deg_s", "factors.control_period",
                       "factors.quantization", "factors.noise", "factors.u_max_F_l", "controllers.p.gains",
                       "controllers.p.estimator", "controllers.q.type", "run.max_memory_mb",
                       "metrics.residual_after", "criteria.max_final_error_x_m", "figures.cdf", "figures.heatmap"]
TUNE_OPTIONAL = [
    "scenarios.start_theta1_deg",
    "scenarios.kick_speed_deg_s",
    "scenarios.friction",
    "scenarios.mass",
    "simulation.continuous",
    "simulation.control_period",
    "simulation.dtype",
    "controller.estimator",
    "controller.init_gains",
    "controller.gains",
    "gains.free",
    "gains.frozen",
    "gains.upper",
    "cost.aggregate",
    "cost.weights",
    "optimizer.learning_rate",
    "optimizer.schedule",
    "curriculum.stages",
    "evaluation.n",
]


def _paths(cfg, prefix=()):
    for k, v in cfg.items():
        yield prefix + (k,)
        if isinstance(v, dict):
            yield from _paths(v, prefix + (k,))


def edit_config(data, base: dict, optional: list[str]) -> dict:
    """base with 1-3 random edits: delete a key, replace a value by one of a
    random type, set an optional key, or add an unknown one."""
    cfg = copy.deepcopy(base)
    for _ in range(data.draw(st.integers(1, 3), label="edits")):
        op = data.draw(st.sampled_from(["delete", "replace", "optional", "unknown"]), label="op")
        paths = sorted(_paths(cfg))
        if op == "optional":
            path = tuple(data.draw(st.sampled_from(optional), label="key").split("."))
        elif paths:
            path = data.draw(st.sampled_from(paths), label="key")
            if op == "unknown":
                path = path[:-1] + (data.draw(st.sampled_from(["typo", "m_cc", "durration", "seed2"])),)
        else:
            continue
        node = cfg
        for k in path[:-1]:
            if not isinstance(node.get(k), dict):
                node[k] = {}
            node = node[k]
        if op == "delete":
            node.pop(path[-1], None)
        else:
            node[path[-1]] = data.draw(VALUE, label="value")
    return cfg


def draw_flags(data, flags: dict) -> list[str]:
    argv = []
    for flag in data.draw(st.lists(st.sampled_from(sorted(flags)), max_size=4, unique=True), label="flags"):
        strat = flags[flag]
        value = [] if strat is None else data.draw(strat, label=flag)
        argv += [flag] + (value if isinstance(value, list) else [value])
    return argv


def check_random_run(argv, config=None):
    """Run argv in a fresh workspace (``c.toml`` = config); exit 0, started,
    or one error line; the workspace's files unchanged."""
    with tempfile.TemporaryDirectory() as root, contextlib.chdir(root):
        make_workspace(root)
        if config is not None:
            with open("c.toml", "w") as fh:
                fh.write(dump_toml(config))
        before = snapshot(root)
        rc, err = run_cli(argv)
        event(f"{argv[0]}: {rc}")  # see --hypothesis-show-statistics
        assert "Traceback" not in err, err
        if rc not in (0, "started"):
            assert_one_line_error(rc, err)
        after = snapshot(root)
        assert {k: after.get(k) for k in before} == before, "a file that was there changed"
        if rc == 2:
            assert after == before, "a refused run left files behind"


FUZZ = dict(max_examples=int(os.environ.get("CRANEJAX_FUZZ_EXAMPLES", "40")), deadline=None,
            derandomize="CRANEJAX_FUZZ_EXAMPLES" not in os.environ, database=None,
            suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])


@pytest.fixture
def stop_before_running(monkeypatch):
    monkeypatch.setattr(cranejax, "simulate", _started)
    monkeypatch.setattr(tuning.optimize.Tuner, "run", _started)


@settings(**FUZZ)
@given(data=st.data())
def test_random_input_simulate(stop_before_running, data):
    check_random_run(["simulate", "--no-plots"] + draw_flags(data, SIMULATE_FLAGS))


@settings(**FUZZ)
@given(data=st.data())
def test_random_input_robustness(stop_before_running, data):
    config = edit_config(data, STUDY, ROBUSTNESS_OPTIONAL) if data.draw(st.booleans(), label="edit") else STUDY
    mode = data.draw(st.sampled_from([["--dry-run"], ["--show", "0"], ["--export-scenarios", "new.json"], []]))
    check_random_run(["robustness", "--quiet", "--no-figures", "--config", "c.toml"] + mode
                     + draw_flags(data, ROBUSTNESS_FLAGS), config)


@settings(**FUZZ)
@given(data=st.data())
def test_random_input_tune(stop_before_running, data):
    config = edit_config(data, TUNE, TUNE_OPTIONAL) if data.draw(st.booleans(), label="edit") else TUNE
    check_random_run(["tune", "--config", "c.toml", "--out", "run"] + draw_flags(data, TUNE_FLAGS), config)


SMALL_TIME = st.sampled_from(["nan", "-1", "0", "abc", "1e300", "0.0055", "0.003", "0.02", "0.0025"])


@pytest.mark.slow
@settings(**dict(FUZZ, max_examples=FUZZ["max_examples"] // 2))
@given(data=st.data())
def test_random_simulate_flags_real_runs(data):
    """Real simulations (tiny: time flags from a small set, duration 0.02 s
    unless drawn), so errors raised inside ``cranejax.simulate`` and in the
    writing of the outputs are covered too."""
    flags = dict(SIMULATE_FLAGS, **{f: SMALL_TIME for f in ("--dt", "--control-period", "--record-every")},
                 **{"--duration": st.sampled_from(["nan", "-1", "0", "0.02", "0.015", "1e-9"])})
    check_random_run(["simulate", "--no-plots", "--duration", "0.02"] + draw_flags(data, flags))


# ------------------------------------------------------------ (c) Ctrl-C
def test_ctrl_c_in_robustness_prints_how_to_resume(tmp_path, monkeypatch):
    make_workspace(tmp_path)
    monkeypatch.chdir(tmp_path)
    real = cranejax.simulate
    calls = []

    def interrupted_after_one_batch(*args, **kwargs):
        calls.append(1)
        if len(calls) > 1:
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(cranejax, "simulate", interrupted_after_one_batch)
    rc, err = run_cli(R + ["--config", "study.toml", "--out", "my study", "--batch-size", "1"])
    lines = [line for line in err.splitlines() if line.strip()]
    assert rc == 130 and len(lines) == 1, err
    hint = lines[0].split("continue with: ")[1]
    assert hint == "cranejax robustness --config study.toml --out 'my study' --resume"
    resumed = []

    def counted(*args, **kwargs):
        resumed.append(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(cranejax, "simulate", counted)
    rc, err = run_cli(shlex.split(hint)[1:] + ["--quiet", "--no-figures"])
    assert rc == 0, err
    assert len(resumed) == 1  # only the unfinished batch ran
    with open(tmp_path / "my study" / "metrics.csv") as fh:
        assert len(fh.read().strip().splitlines()) == 1 + 2  # header + both scenarios


def test_ctrl_c_in_tune_prints_how_to_resume(tmp_path, monkeypatch):
    make_workspace(tmp_path)
    monkeypatch.chdir(tmp_path)

    def interrupted(self):
        raise KeyboardInterrupt

    monkeypatch.setattr(tuning.optimize.Tuner, "run", interrupted)
    rc, err = run_cli(["tune", "--config", "tune.toml", "--out", "run"])
    lines = [line for line in err.splitlines() if line.strip()]
    assert rc == 130 and lines == ["cranejax tune: interrupted; continue with: cranejax tune --out run --resume"]


def test_ctrl_c_before_anything_to_resume_says_only_interrupted(tmp_path, monkeypatch):
    make_workspace(tmp_path)
    monkeypatch.chdir(tmp_path)

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(cranejax, "simulate", interrupted)
    rc, err = run_cli(S + ["--out", "o"])
    assert rc == 130 and err.strip() == "cranejax simulate: interrupted"


@pytest.mark.parametrize("exc", [ValueError("internal"), TypeError("internal"), KeyError("internal"),
                                 json.JSONDecodeError("internal", "", 0)])
def test_a_bug_keeps_its_traceback(tmp_path, monkeypatch, exc):
    """The guard does not swallow genuine bugs: a plain ValueError, a
    TypeError, a KeyError or a JSON error of the project's own files from
    inside a command propagates (and the user sees its traceback)."""
    make_workspace(tmp_path)
    monkeypatch.chdir(tmp_path)

    def broken(*args, **kwargs):
        raise exc

    monkeypatch.setattr(cranejax.experiments, "get_experiment", broken)
    with pytest.raises(type(exc)):
        run_cli(S + ["--out", "o"])
