"""Running bigger: the CPU device count from the usable cores, and studies and
tuning runs split over 2 local processes (``jax.distributed``, coordinator on
127.0.0.1) that equal one process; a killed process, relaunched with
``--resume``, loses no finished batch.

Every subprocess wait is bounded; stragglers are killed by their own pids."""

from __future__ import annotations

import glob
import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import textwrap
import time

import numpy as np
import pytest
from helpers import shared_cache_env

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TIMEOUT = 600  # s, for any one subprocess

STUDY = """
study = { name = "two", seed = 11, samples_per_cell = 4 }
simulation = { duration = 1.0 }
run = { batch_size = 4 }
controllers = { lqr = { type = "lqr" }, damped = { type = "proposed", gains = "{gains}" } }
factors = { m_c = { grid = [0.7, 1.4] }, start_theta1_deg = { uniform = [-8.0, 8.0] }, control_period = { grid = [0.005, 0.01] } }
"""  # 16 scenarios × 2 controllers in 8 batches of 4

TUNE = """
run = { seed = 3, iterations = {iterations}, progress = false }
scenarios = { batch_size = 8 }
simulation = { duration = 0.5, record_every = 0.05 }
gains = { frozen = ["kl"] }
cost = { settle_time = 0.3 }
optimizer = { learning_rate = 0.05, schedule = "constant", clip_norm = 1.0 }
"""  # the distribution: tuning's defaults (mass 0.5–3 kg, swings ±15°)


@pytest.fixture(scope="module")
def env(tmp_path_factory):
    cache = tmp_path_factory.mktemp("jax_cache")  # shared by every process of the module
    return shared_cache_env(cache, PYTHONPATH=ROOT)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def cranejax(*args):
    return [sys.executable, "-m", "cranejax", *args]


def run_processes(args, env, n=2, timeout=TIMEOUT, on_start=None):
    """``cranejax ARGS`` as ``n`` processes joined on 127.0.0.1; returns their
    (returncode, stderr) once all ended, killing every one still alive at
    the deadline (or whatever ``on_start(procs)`` leaves running).  No
    process may print gloo's "[Gloo] Rank r is connected" lines
    (``devices._drop_gloo_lines``)."""
    port = free_port()
    procs = [subprocess.Popen(cranejax(*args, "--coordinator", f"127.0.0.1:{port}", "--num-processes", str(n),
                                       "--process-id", str(i)), env=env, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for i in range(n)]
    try:
        if on_start is not None:
            on_start(procs)
        deadline = time.time() + timeout
        errs, outs = [], []
        for p in procs:
            out, err = p.communicate(timeout=max(1.0, deadline - time.time()))
            errs.append(err)
            outs.append(out)
        assert not [o for o in outs + errs if "[Gloo]" in o], outs
        return [(p.returncode, e) for p, e in zip(procs, errs)]
    finally:
        for p in procs:
            if p.poll() is None:
                os.kill(p.pid, signal.SIGKILL)
                p.wait(timeout=30)


def run_one(args, env, timeout=TIMEOUT):
    r = subprocess.run(cranejax(*args), env=env, capture_output=True, text=True, timeout=timeout)
    assert r.returncode == 0, r.stderr[-3000:]
    return r


# ----------------------------------------------------------------- devices
DEVICES = textwrap.dedent("""
    import sys, warnings
    import cranejax
    from cranejax.common import devices
    n = cranejax.use_all_cores(*(int(a) for a in sys.argv[1:]))
    import jax
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        again = cranejax.use_all_cores(len(jax.devices()) + 1)  # too late: warns, changes nothing
    print(n, len(jax.devices()), again, devices.usable_cores(), len(w), w[0].category.__name__ if w else "")
""")


def devices_in_subprocess(env, *args, xla_flags=None):
    e = dict(env)
    e.pop("XLA_FLAGS", None)  # only the flags given here: the device count they set or leave to cranejax
    if xla_flags is not None:
        e["XLA_FLAGS"] = xla_flags
    r = subprocess.run([sys.executable, "-c", DEVICES, *map(str, args)], env=e, capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr[-3000:]
    return [int(x) if x.isdigit() else x for x in r.stdout.split()]


def test_device_count_follows_cores_flags_and_argument(env):
    cores = len(os.sched_getaffinity(0))
    n, have, again, usable, warned, kind = devices_in_subprocess(env)
    assert (n, have, again, usable) == (cores, cores, cores, cores) and warned == 1 and kind == "RuntimeWarning"
    assert devices_in_subprocess(env, xla_flags="--xla_force_host_platform_device_count=3")[:2] == [3, 3]
    assert devices_in_subprocess(env, 1, xla_flags="--xla_force_host_platform_device_count=3")[:2] == [1, 1]


def test_importing_cranejax_does_not_start_jax(env):
    code = ("import cranejax, tuning.optimize, cranejax.robustness\n"
            "from cranejax.cli import build_parser; build_parser()\n"
            "from cranejax.common.devices import backend_started; print(backend_started())")
    r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert r.stdout.strip() == "False", r.stderr[-2000:]


@pytest.mark.parametrize("args,message", [
    (["--devices", "0"], "--devices must be >= 1, got 0"),
    (["--coordinator", "127.0.0.1:1234"], "--coordinator, --num-processes and --process-id go together"),
    (["--coordinator", "nohost", "--num-processes", "2", "--process-id", "0"], "--coordinator must be HOST:PORT"),
    (["--coordinator", "h:1", "--num-processes", "2", "--process-id", "2"], "--process-id must lie in 0..1"),
])
def test_bad_scale_flags_are_usage_errors(tmp_path, capsys, args, message):
    from cranejax.cli import main

    assert main(["robustness", "--config", str(tmp_path / "x.toml"), *args]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1


# -------------------------------------------------------------- robustness
def _study_config(d):
    """``d/two.toml``: the two-device study config ``STUDY`` with the damped gains."""
    cfg = d / "two.toml"
    cfg.write_text(STUDY.replace("{gains}", os.path.join(ROOT, "docs", "damped_gains.json")))
    return cfg


@pytest.fixture(scope="module")
def study(tmp_path_factory, env):
    d = tmp_path_factory.mktemp("study")
    cfg = _study_config(d)
    one = d / "one"
    run_one(["robustness", "--config", str(cfg), "--out", str(one), "--quiet", "--no-figures", "--devices", "1"], env)
    return cfg, one


def _metrics(out):
    with open(os.path.join(out, "metrics.csv")) as fh:
        rows = [line.rstrip("\n").split(",") for line in fh]
    return rows[0], rows[1:]


def assert_same_study(a, b, rtol=1e-4):
    """Every metrics.csv cell equal (numbers to ``rtol``), summaries alike."""
    head_a, rows_a = _metrics(a)
    head_b, rows_b = _metrics(b)
    assert head_a == head_b and len(rows_a) == len(rows_b) > 0
    for ra, rb in zip(rows_a, rows_b):
        for h, x, y in zip(head_a, ra, rb):
            try:
                fx, fy = float(x), float(y)
            except ValueError:
                assert x == y, h
                continue
            assert (np.isnan(fx) and np.isnan(fy)) or fx == pytest.approx(fy, rel=rtol, abs=1e-9), (h, x, y)
    sa = json.load(open(os.path.join(a, "summary.json")))
    sb = json.load(open(os.path.join(b, "summary.json")))
    assert {c: r["n_success"] for c, r in sa["results"].items()} == {c: r["n_success"] for c, r in sb["results"].items()}


@pytest.mark.slow  # 45-94 s under -n 2 on the loaded 2-core machine (2026-12-21): out of the quick subset
def test_two_process_study_equals_one_process(study, env, tmp_path):
    cfg, one = study
    two = tmp_path / "two"
    res = run_processes(["robustness", "--config", str(cfg), "--out", str(two), "--quiet", "--no-figures"], env)
    assert [rc for rc, _ in res] == [0, 0], res[0][1][-3000:] + res[1][1][-3000:]
    assert_same_study(one, two)
    assert not glob.glob(str(two / "batches" / "*" / "*.claim"))  # claims cleared once assembled


@pytest.mark.slow  # 45-94 s under -n 2 on the loaded 2-core machine (2026-12-21): out of the quick subset
def test_batches_side_by_side_on_two_devices_equal_one_device(study, env, tmp_path):
    """Two devices in one process run whole batches side by side (a thread
    each): the same bytes as one device."""
    cfg, one = study
    two = tmp_path / "devices2"
    run_one(["robustness", "--config", str(cfg), "--out", str(two), "--quiet", "--no-figures", "--devices", "2"], env)
    assert open(two / "metrics.csv", "rb").read() == open(one / "metrics.csv", "rb").read()


def _batches(out):
    return sorted(glob.glob(os.path.join(out, "batches", "*", "*.npz")))


@pytest.mark.slow
def test_sigkilled_process_resumes_without_losing_a_batch(study, env, tmp_path):
    """Process 1 is SIGKILLed while it runs a batch it claimed, once a batch
    is finished (process 0 is killed too, as when a job is cancelled); all
    relaunched with --resume: every finished batch file stays as it was, the
    stale claim does not block, and the result equals one process."""
    cfg, one = study
    out = tmp_path / "killed"
    args = ["robustness", "--config", str(cfg), "--out", str(out), "--quiet", "--no-figures"]

    def kill_process_1_mid_batch(procs):
        deadline = time.time() + TIMEOUT
        while True:
            claims = {c[:-len(".claim")]: open(c).read() for c in glob.glob(str(out / "batches" / "*" / "*.claim"))}
            running = [f for f, text in claims.items() if text.startswith("process 1 ") and not os.path.exists(f)]
            if running and _batches(out):
                break
            assert all(p.poll() is None for p in procs), "a process ended before the kill"
            assert time.time() < deadline, "no batch finished in time"
            time.sleep(0.005)
        os.kill(procs[1].pid, signal.SIGKILL)
        os.kill(procs[0].pid, signal.SIGKILL)

    res = run_processes(args, env, on_start=kill_process_1_mid_batch)
    assert [rc for rc, _ in res] == [-signal.SIGKILL] * 2
    written = {f: (open(f, "rb").read(), os.stat(f).st_mtime_ns) for f in _batches(out)}
    assert 0 < len(written) < 8, f"kill did not land mid-way: {len(written)} of 8 batches"
    assert not os.path.exists(out / "metrics.csv")
    assert glob.glob(str(out / "batches" / "*" / "*.claim"))  # the killed processes' claims

    res = run_processes(args + ["--resume"], env)
    assert [rc for rc, _ in res] == [0, 0], res[0][1][-3000:] + res[1][1][-3000:]
    assert len(_batches(out)) == 8
    for f, (data, mtime) in written.items():  # nothing finished was lost or rewritten
        assert open(f, "rb").read() == data and os.stat(f).st_mtime_ns == mtime, f
    assert_same_study(one, out)


@pytest.fixture(scope="module")
def started_study(tmp_path_factory):
    """The study of ``study`` started and stopped before its first batch (``run_study(stop_after=0)``, in
    this process): its folder holds the plan, config and scenarios, no batch, and nothing was compiled
    (the whole run of ``study`` is 14 s, of the slow tests only)."""
    from cranejax import robustness as rb

    d = tmp_path_factory.mktemp("started")
    cfg = _study_config(d)
    out = d / "started"
    assert rb.run_study(rb.load_config(str(cfg)), str(out), progress=False, figures=False,
                        config_text=cfg.read_text(), stop_after=0) is None
    assert os.path.exists(out / "plan.json") and not _batches(out)
    return cfg, out


def test_other_process_reports_a_refused_start(started_study, env, tmp_path):
    """Process 0 refuses an --out that holds a study (no --resume); process 1
    does not hang: it stops with a one-line error too."""
    cfg, one = started_study
    res = run_processes(["robustness", "--config", str(cfg), "--out", str(one), "--quiet"], env, timeout=180)
    assert [rc for rc, _ in res] == [2, 2]
    assert "add --resume" in res[0][1]
    assert "process 0 of 2 failed in its study setup" in res[1][1]


# ------------------------------------------------------------------ tuning
@pytest.mark.slow
def test_two_process_tuning_equals_one_process_and_resumes(env, tmp_path):
    """6 iterations in 1 process against 2 processes that run 3 iterations,
    stop, and resume to 6: the same best cost to 1e-4 relative; process 0
    alone wrote the folder."""
    six = tmp_path / "six.toml"
    six.write_text(TUNE.replace("{iterations}", "6"))
    three = tmp_path / "three.toml"
    three.write_text(TUNE.replace("{iterations}", "3"))
    run_one(["tune", "--config", str(six), "--out", str(tmp_path / "one")], env)
    out = tmp_path / "two"
    for extra in (["--config", str(three)], ["--config", str(six), "--resume"]):
        res = run_processes(["tune", "--out", str(out), *extra], env)
        assert [rc for rc, _ in res] == [0, 0], res[0][1][-3000:] + res[1][1][-3000:]
    r1 = json.load(open(tmp_path / "one" / "result.json"))
    r2 = json.load(open(out / "result.json"))
    assert r2["iterations_done"] == 6 and r2["best_iteration"] == r1["best_iteration"]
    assert r2["best_cost"] == pytest.approx(r1["best_cost"], rel=1e-4)
    hist = [json.loads(line) for line in open(out / "history.jsonl")]
    assert [h["iteration"] for h in hist] == list(range(7))  # one writer: no line twice
    assert not glob.glob(os.path.join(tempfile.gettempdir(), "cranejax-tune-p1-*"))  # scratch removed


@pytest.mark.slow
@pytest.mark.parametrize("lost", [1, 0])
def test_a_lost_process_stops_the_tuning_run_at_once_with_one_line(env, tmp_path, lost):
    """A process of a two-process tune is SIGKILLed after its third
    iteration (process 1, then process 0, the writer): the survivor stops
    within 30 s (not at JAX's heartbeat timeout, then an abort) with exit
    code 3, its last stderr line names the lost process and the resume
    command, and every finished iteration stays in the run's folder."""
    cfg = tmp_path / "long.toml"
    cfg.write_text(TUNE.replace("{iterations}", "400"))
    out = tmp_path / "run"
    killed = {}
    (tmp_path / "tmp").mkdir()  # a SIGKILLed process 1 cannot remove its scratch folder: keep it out of /tmp
    env = dict(env, TMPDIR=str(tmp_path / "tmp"))

    def kill_after_three_iterations(procs):
        deadline = time.time() + TIMEOUT
        while not (os.path.exists(out / "history.jsonl") and len(open(out / "history.jsonl").readlines()) >= 3):
            assert all(p.poll() is None for p in procs) and time.time() < deadline, "no 3 iterations in time"
            time.sleep(0.05)
        os.kill(procs[lost].pid, signal.SIGKILL)
        killed["at"], killed["lines"] = time.time(), len(open(out / "history.jsonl").readlines())
        procs[1 - lost].wait(timeout=30)  # raises TimeoutExpired past the bound
        killed["after"] = time.time() - killed["at"]

    res = run_processes(["tune", "--config", str(cfg), "--out", str(out)], env, on_start=kill_after_three_iterations)
    rc, err = res[1 - lost]
    assert rc == 3, err[-3000:]
    last = err.strip().splitlines()[-1]
    assert last.startswith("cranejax tune: error: ") and f"process {lost} of 2 stopped" in last, last
    assert f"cranejax tune --out {out} --resume" in last, last
    hist = [json.loads(line) for line in open(out / "history.jsonl")]
    assert len(hist) >= killed["lines"] >= 3 and [h["iteration"] for h in hist] == list(range(len(hist)))
    assert killed["after"] < 30 and os.path.exists(out / "checkpoint.npz")
