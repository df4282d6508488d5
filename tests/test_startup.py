"""Start-up: lazy imports, the persistent compilation cache.

Everything here runs in subprocesses: what a fresh ``cranejax`` process
imports, and whether a second process loads (not compiles) its programs."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
HEAVY = ("jax", "matplotlib", "scipy", "cma", "optax")
#: the variables through which tests/conftest.py gives every process the session's compilation cache
SESSION_CACHE = ("CRANEJAX_CACHE", "CRANEJAX_CACHE_DIR", "JAX_COMPILATION_CACHE_DIR",
                 "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "CRANEJAX_TEST_CACHE_DIR")


def _python(code_or_args, env=None, **kw):
    base = dict(os.environ, PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""))
    for name in SESSION_CACHE:  # the test session's shared cache (tests/conftest.py): these tests measure their own
        base.pop(name, None)
    base.update(env or {})
    args = ["-c", code_or_args] if isinstance(code_or_args, str) else code_or_args
    return subprocess.run([sys.executable, *args], check=False, env=base, capture_output=True, text=True, cwd=ROOT, **kw)


LAZY = r"""
import json, sys
from cranejax.cli import main
out = {}
for argv in (["--help"], ["simulate", "--help"], ["robustness", "--help"], ["tune", "--help"],
             ["simulate", "--experiment", "9"], ["robustness", "--batch-size", "x"], ["bogus"]):
    try:
        code = main(argv)
    except SystemExit as exc:
        code = exc.code
    out[" ".join(argv)] = [code, [m for m in HEAVY if m in sys.modules]]
import cranejax, cranejax.robustness, tuning
out["import"] = [0, [m for m in HEAVY if m in sys.modules]]
print(json.dumps(out))
"""


def test_help_and_parser_errors_import_no_jax():
    """--help of every command, argparse errors and the bare package
    imports load none of jax, matplotlib, scipy, cma, optax."""
    r = _python(f"HEAVY = {HEAVY!r}\n" + LAZY)
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout.strip().splitlines()[-1])
    for case, (code, heavy) in res.items():
        assert heavy == [], f"{case!r} imported {heavy}"
        assert code == (2 if case in ("simulate --experiment 9", "robustness --batch-size x", "bogus") else 0), case


def test_help_names_the_cache():
    r = _python(["-m", "cranejax", "--help"])
    assert r.returncode == 0 and "CRANEJAX_CACHE=0" in " ".join(r.stdout.split()), r.stdout


def test_public_names_resolve_lazily():
    """Every name of ``__all__`` resolves, ``dir`` lists them, and names
    outside the facade raise AttributeError."""
    code = """
import sys, cranejax as cj, cranejax.robustness as rb, tuning
assert "jax" not in sys.modules
for pkg in (cj, rb, tuning):
    missing = [n for n in pkg.__all__ if n not in dir(pkg)]
    assert not missing, missing
    for n in pkg.__all__:
        getattr(pkg, n)
from cranejax import simulate, metrics, experiments, PAPER_GAINS
assert metrics.__name__ == "cranejax.analysis.metrics" and experiments.__name__ == "cranejax.experiments"
assert simulate is cj.sim.rollout.simulate
try:
    cj.no_such_name
except AttributeError as exc:
    assert "no_such_name" in str(exc)
else:
    raise AssertionError("no AttributeError")
print("ok")
"""
    r = _python(code)
    assert r.returncode == 0 and r.stdout.strip() == "ok", r.stderr


def test_enable_cache_before_jax_sets_jax_settings(tmp_path):
    """Before JAX starts, enable_cache only sets JAX's variables (no JAX
    import); JAX then reads them.  CRANEJAX_CACHE=0 turns it off."""
    code = f"""
import sys
from cranejax.common import cache
folder = cache.enable_cache()
assert "jax" not in sys.modules
import jax
assert jax.config.jax_compilation_cache_dir == folder == {str(tmp_path / 'c')!r}, (folder, jax.config.jax_compilation_cache_dir)
assert jax.config.jax_persistent_cache_min_compile_time_secs == 0
print("ok")
"""
    r = _python(code, env={"CRANEJAX_CACHE_DIR": str(tmp_path / "c")})
    assert r.returncode == 0 and r.stdout.strip() == "ok", r.stderr
    r = _python("from cranejax.common import cache; print(cache.enable_cache())", env={"CRANEJAX_CACHE": "0"})
    assert r.stdout.strip() == "None", r.stderr
    r = _python("from cranejax.common import cache; print(cache.cache_dir())",
                env={"XDG_CACHE_HOME": str(tmp_path / "xdg"), "CRANEJAX_CACHE_DIR": ""})
    assert r.stdout.strip() == str(tmp_path / "xdg" / "cranejax"), r.stderr


def test_bad_cache_cap_is_a_one_line_error(tmp_path):
    r = _python(["-m", "cranejax", "simulate", "--out", str(tmp_path / "o")],
                env={"CRANEJAX_CACHE_DIR": str(tmp_path / "c"), "CRANEJAX_CACHE_MAX_MB": "-3"})
    assert r.returncode == 2 and "CRANEJAX_CACHE_MAX_MB" in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert not (tmp_path / "o").exists()


COMMAND_MAINS = [("tuning.cli", "evaluate_main", ["--config", "{missing}", "--out", "{out}"]),
                 ("tuning.cli", "report_main", ["--run", "a={missing}", "--out", "{out}"]),
                 ("studies.main_job", "main", ["--out", "{out}", "--iterations", "-1"]),
                 ("studies.horizon_study", "main", ["--config", "{missing}", "--out", "{out}/h.json"]),
                 ("studies.linear_bound", "main", ["--out", "{out}/l.json"]),
                 ("studies.swing_bound", "main", ["--out", "{out}/s.json"]),
                 ("studies.integral_bound", "main", ["--controller", "{missing}", "--out", "{out}/i.json"]),
                 ("studies.dither_study", "main", ["check"])]


@pytest.mark.parametrize("module, name, argv", COMMAND_MAINS, ids=[m + "." + n for m, n, _ in COMMAND_MAINS])
def test_every_command_line_starts_the_cache(tmp_path, monkeypatch, module, name, argv):
    """Every command line, not only ``cranejax ...``, turns the compilation cache on before its work
    (``python -m tuning.evaluate`` did not, and the main job compiled its held-out evaluations afresh
    every time: 24 s warm instead of 51 s).  The work itself is stopped at the cache (a recorded call,
    then an exception), so the test costs no simulation."""
    import importlib

    from cranejax.common import cache

    class Started(Exception):
        pass

    calls = []

    def record(prog, error=None):
        calls.append(prog)
        raise Started

    monkeypatch.setattr(cache, "start", record)
    fn = getattr(importlib.import_module(module), name)
    args = [a.format(missing=str(tmp_path / "missing"), out=str(tmp_path / "o")) for a in argv]
    with pytest.raises(Started):
        fn(args)
    assert len(calls) == 1 and calls[0].startswith("python -m "), calls


def test_a_bad_cache_cap_in_a_script_is_a_one_line_error(tmp_path, monkeypatch, capsys):
    """``python -m studies.main_job`` (the README's main command) refuses a bad cap as the commands do:
    exit code 2, the variable named, nothing written."""
    from studies import main_job

    monkeypatch.setenv("CRANEJAX_CACHE_MAX_MB", "-3")
    monkeypatch.delenv("CRANEJAX_CACHE", raising=False)
    with pytest.raises(SystemExit) as exc:
        main_job.main(["--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert exc.value.code == 2 and "CRANEJAX_CACHE_MAX_MB" in err.splitlines()[-1], err
    assert not (tmp_path / "o").exists()


def test_prune_keeps_the_recent_entries(tmp_path):
    from cranejax.common import cache

    for i in range(8):
        p = tmp_path / f"k{i}-cache"
        p.write_bytes(b"x" * 1000)
        os.utime(p, (1000 + i, 1000 + i))
    assert cache.prune(str(tmp_path), 10_000) == 0
    assert cache.prune(str(tmp_path), 4000) == 5  # 8000 bytes down to <= 3000
    assert cache.entries(str(tmp_path)) == ["k5-cache", "k6-cache", "k7-cache"]


@pytest.mark.slow
def test_second_process_loads_every_program_bit_identical(tmp_path):
    """Three processes of ``cranejax simulate``: without the cache, with an
    empty cache (compiles, writes entries and stored programs), with the
    filled cache (loads every program, the rollouts and the metrics as stored
    programs without tracing: no compilation, no new entry, no warning or
    error line, e.g. a rejected entry as in JAX issue #38445).  The three
    outputs are the same bytes."""
    from cranejax.common import cache

    folder = str(tmp_path / "cache")
    runs = {}
    entries = {}
    for label, env in (("off", {"CRANEJAX_CACHE": "0"}), ("cold", {"CRANEJAX_CACHE_DIR": folder}),
                       ("warm", {"CRANEJAX_CACHE_DIR": folder})):
        entries[label] = cache.entries(folder)
        out = tmp_path / label
        r = _python([os.path.join(ROOT, "tests", "compile_events.py"), str(tmp_path / f"{label}.json"), "simulate",
                     "--experiment", "3b", "--controller", "both", "--duration", "9", "--no-plots",
                     "--out", str(out)], env=env)
        assert r.returncode == 0, r.stderr
        runs[label] = json.loads((tmp_path / f"{label}.json").read_text())
        assert runs[label]["log"] == [], f"{label}: {runs[label]['log']}"
    off, cold, warm = runs["off"], runs["cold"], runs["warm"]
    # cold: the process compiles (a later identical program may load what its first copy wrote)
    assert off["hits"] == 0 and cold["hits"] < cold["programs"] == off["programs"] > 0, (off, cold)
    assert off["stored"] == off["loaded"] == cold["loaded"] == 0 and cold["stored"] == 3, (off, cold)  # 2 rollouts, metrics
    assert entries["cold"] == [] and len(cache.entries(folder)) > 0
    assert warm["loaded"] == 3 and warm["stored"] == 0, warm
    assert warm["programs"] + warm["loaded"] == cold["programs"] and warm["hits"] == warm["programs"], warm  # nothing compiled
    assert not any("rollout" in name for name in warm["names"]), warm  # not traced
    assert entries["warm"] == cache.entries(folder)  # nothing new written
    for name in ("trajectory.csv", "trajectory_lqr.csv"):
        data = {k: (tmp_path / k / name).read_bytes() for k in runs}
        assert data["off"] == data["cold"] == data["warm"], name
    # metrics.json records the command line, whose --out names each run's own folder: all else is the same
    metrics = {}
    for k in runs:
        m = json.loads((tmp_path / k / "metrics.json").read_text())
        assert str(tmp_path / k) in m["settings"].pop("command_line")
        metrics[k] = m
    assert metrics["off"] == metrics["cold"] == metrics["warm"]


STUDY = """
[study]
name = "programs"
seed = 0
samples_per_cell = 3

[simulation]
duration = 0.5

[controllers.paper]
type = "proposed"

[controllers.damped]
type = "proposed"
gains = "{gains}"

[controllers.lqr]
type = "lqr"

[factors]
m_c = {{ grid = [0.8, 1.2] }}
start_theta1_deg = {{ uniform = [-5, 5] }}
{extra}
"""


def _rollout_programs(tmp_path, devices, extra=""):
    """Rollout programs a small study (paper, damped, LQR) builds in a
    fresh process without the cache (``tests/compile_events.py``)."""
    cfg = tmp_path / "study.toml"
    cfg.write_text(STUDY.format(gains=os.path.join(ROOT, "docs", "damped_gains.json"), extra=extra))
    r = _python([os.path.join(ROOT, "tests", "compile_events.py"), str(tmp_path / "n.json"), "robustness",
                 "--config", str(cfg), "--quiet", "--no-figures", "--devices", str(devices), "--out", str(tmp_path / "out")],
                env={"CRANEJAX_CACHE": "0"})
    assert r.returncode == 0, r.stderr
    names = json.loads((tmp_path / "n.json").read_text())["names"]
    return sum(n for name, n in names.items() if "rollout" in name), names


@pytest.mark.slow
@pytest.mark.parametrize("devices", [1, 2])
def test_controllers_of_one_structure_share_a_program(tmp_path, devices):
    """The paper's and the damped gains (one law, other numbers) run in one
    compiled rollout; the LQR in a second: 2 rollout programs for 3
    controllers, on one device and on two (batches then run side by side,
    one device each; a program is compiled per device that runs it, so a
    worker does not take the last batch of another worker's program)."""
    n, names = _rollout_programs(tmp_path, devices)
    assert n == 2, names


@pytest.mark.slow
@pytest.mark.parametrize("devices", [1, 2])
def test_with_share_programs_the_laws_share_one_program(tmp_path, devices):
    """``run.share_programs = true``: the adaptive law (two gain sets) and the
    LQR in one compiled rollout (a ``LawSwitch``), on one device and on two
    (the second worker does not compile it again for one of three batches)."""
    n, names = _rollout_programs(tmp_path, devices, extra="\n[run]\nshare_programs = true\n")
    assert n == 1, names
