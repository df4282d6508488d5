"""A robustness run killed with SIGKILL mid-way resumes without losing or
rewriting any finished batch, and ends with the same results as a run that
was never interrupted."""

from __future__ import annotations

import glob
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from helpers import shared_cache_env

CONFIG = """
[study]
name = "resume"
seed = 7
samples_per_cell = 3

[simulation]
duration = 1.0

[run]
batch_size = 4

[controllers.lqr]
type = "lqr"

[factors]
m_c = { grid = [0.8, 1.2] }
start_theta1_deg = { uniform = [-8.0, 8.0] }
control_period = { grid = [0.005, 0.01] }   # two groups: the second compiles while we kill
"""

N_BATCHES = 4  # 2 groups × 6 scenarios / batch 4 → 2 batches each


def _cli(config, out, *extra):
    # a persistent compilation cache shared by the three processes saves their compile time
    cache = os.path.join(os.path.dirname(config), "jax_cache")
    env = shared_cache_env(cache)
    return [sys.executable, "-m", "cranejax", "robustness", "--config", config, "--out", out,
            "--quiet", "--no-figures", *extra], env


def _batches(out):
    return sorted(glob.glob(os.path.join(out, "batches", "*", "*.npz")))


@pytest.mark.slow
def test_resume_after_sigkill_loses_nothing(tmp_path):
    config = str(tmp_path / "resume.toml")
    (tmp_path / "resume.toml").write_text(CONFIG)
    a, b = str(tmp_path / "a"), str(tmp_path / "b")

    cmd, env = _cli(config, a)
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.time() + 300
    while not _batches(a):
        assert proc.poll() is None, proc.stderr.read().decode()
        assert time.time() < deadline, "no batch finished in time"
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    proc.stderr.close()
    assert proc.returncode == -signal.SIGKILL
    written = {f: (open(f, "rb").read(), os.stat(f).st_mtime_ns) for f in _batches(a)}
    assert 0 < len(written) < N_BATCHES, f"kill did not land mid-way: {len(written)} batches"
    assert not os.path.exists(os.path.join(a, "metrics.csv"))
    for f in written:  # every file present is a complete batch
        with np.load(f, allow_pickle=False) as z:
            assert len(z["index"]) > 0

    # resuming continues and rewrites nothing that was finished
    cmd, env = _cli(config, a, "--resume")
    res = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    assert len(_batches(a)) == N_BATCHES
    for f, (data, mtime) in written.items():
        assert open(f, "rb").read() == data and os.stat(f).st_mtime_ns == mtime

    # an uninterrupted run gives the same results
    cmd, env = _cli(config, b)
    res = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    for name in ("metrics.csv", "summary.json", "scenarios.csv", "plan.json"):
        assert open(os.path.join(a, name), "rb").read() == open(os.path.join(b, name), "rb").read(), name
    for fa, fb in zip(_batches(a), _batches(b)):
        assert os.path.relpath(fa, a) == os.path.relpath(fb, b)
        with np.load(fa, allow_pickle=False) as za, np.load(fb, allow_pickle=False) as zb:
            assert sorted(za.files) == sorted(zb.files)
            for k in za.files:
                np.testing.assert_array_equal(za[k], zb[k])
