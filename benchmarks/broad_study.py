"""Wall time of a robustness study with the default settings (every usable
core as a JAX device) against one device in one process, and against
several processes joined on 127.0.0.1; each run a fresh ``cranejax
robustness`` command (compile included, as a user sees it), one after the
other on an otherwise idle machine if possible.

    python -m benchmarks.broad_study --out out/bench [--samples-per-cell N] [--modes default one processes]

``--samples-per-cell`` runs a fraction of ``configs/robustness_broad.toml``
(256 per cell there: 1024 scenarios × 3 controllers × 30 s).  Writes
``broad_study.json``: per mode the wall time, the device and process
counts, the load average before and after; the speed-ups over ``one``; and
how far each mode's ``metrics.csv`` is from ``one``'s (largest relative
difference of a finite metric, cells that differ, success flags that
differ).
"""

from __future__ import annotations

import argparse
import csv
import math
import os
import re
import shutil
import socket
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CONFIG = os.path.join(ROOT, "configs", "robustness_broad.toml")


def study_config(path: str, samples_per_cell: int | None, folder: str) -> str:
    """A copy of the config in ``folder`` with its relative file paths made
    absolute and, if given, ``study.samples_per_cell`` replaced."""
    text = open(path).read()
    here = os.path.dirname(os.path.abspath(path))
    text = re.sub(r'^(\s*gains\s*=\s*")([^"]+\.json)(")', lambda m: m.group(1) + os.path.join(here, m.group(2))
                  + m.group(3), text, flags=re.M)
    if samples_per_cell is not None:
        text, n = re.subn(r"^samples_per_cell\s*=\s*\d+", f"samples_per_cell = {samples_per_cell}", text, flags=re.M)
        if n != 1:
            raise SystemExit(f"{path}: no 'samples_per_cell = N' line to replace")
    out = os.path.join(folder, "study.toml")
    with open(out, "w") as fh:
        fh.write(text)
    return out


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def run_mode(mode: str, config: str, out: str, processes: int, timeout_s: float) -> dict:
    """One study run; returns its wall time and settings."""
    env = dict(os.environ, PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""))
    env.pop("XLA_FLAGS", None)
    env.pop("JAX_NUM_CPU_DEVICES", None)
    base = [sys.executable, "-m", "cranejax", "robustness", "--config", config, "--out", out, "--quiet",
            "--no-figures"]
    if mode == "one":
        cmds = [base + ["--devices", "1"]]
    elif mode == "default":
        cmds = [base]
    else:
        port = _port()
        cmds = [base + ["--coordinator", f"127.0.0.1:{port}", "--num-processes", str(processes),
                        "--process-id", str(i)] for i in range(processes)]
    load0 = os.getloadavg()
    cpu0 = os.times()
    t0 = time.perf_counter()
    procs = [subprocess.Popen(c, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True) for c in cmds]
    try:
        errs = [p.communicate(timeout=timeout_s)[1] for p in procs]
    finally:
        for p in procs:
            if p.poll() is None:
                os.kill(p.pid, 9)
                p.wait()
    wall = time.perf_counter() - t0
    cpu1 = os.times()
    cpu = (cpu1.children_user - cpu0.children_user) + (cpu1.children_system - cpu0.children_system)
    for p, e in zip(procs, errs):
        if p.returncode != 0:
            raise SystemExit(f"{mode}: exit {p.returncode}\n{e[-3000:]}")
    return {"wall_s": wall, "cpu_s": cpu, "cpu_per_wall": cpu / wall, "processes": len(cmds),
            "command": " ".join(cmds[0][1:]),
            "loadavg_before": list(load0), "loadavg_after": list(os.getloadavg())}


def _rows(path):
    with open(path) as fh:
        return list(csv.DictReader(fh))


def compare(ref: str, other: str) -> dict:
    """How far ``other``'s metrics.csv is from ``ref``'s."""
    a, b = _rows(ref), _rows(other)
    assert len(a) == len(b)
    worst, worst_at, differ, success = 0.0, None, 0, 0
    for ra, rb in zip(a, b):
        success += ra["success"] != rb["success"]
        for k, x in ra.items():
            y = rb[k]
            if x == y:
                continue
            differ += 1
            try:
                fx, fy = float(x), float(y)
            except ValueError:
                continue
            if math.isfinite(fx) and math.isfinite(fy):
                rel = abs(fx - fy) / max(abs(fx), abs(fy), 1e-12)
                if rel > worst:
                    worst, worst_at = rel, f"{ra['controller']} scenario {ra['scenario']} {k}: {x} vs {y}"
    return {"cells": sum(len(r) for r in a), "cells_differing": differ, "max_rel_diff": worst,
            "max_rel_diff_at": worst_at, "success_flags_differing": success}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.broad_study", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", required=True, help="output folder for broad_study.json")
    ap.add_argument("--config", default=CONFIG, help="study config (default configs/robustness_broad.toml)")
    ap.add_argument("--samples-per-cell", type=int, help="run this fraction of the study (broad: 256 = all)")
    ap.add_argument("--modes", nargs="+", default=["one", "default", "processes"],
                    choices=["one", "default", "processes"])
    ap.add_argument("--processes", type=int, default=2, help="processes of the 'processes' mode (default 2)")
    ap.add_argument("--timeout", type=float, default=3600, help="seconds per run before it is killed")
    a = ap.parse_args(argv)
    from cranejax.common import jsonio
    from cranejax.common.devices import usable_cores

    work = tempfile.mkdtemp(prefix="cranejax-broad-")
    try:
        config = study_config(a.config, a.samples_per_cell, work)
        runs = {}
        for mode in a.modes:
            runs[mode] = run_mode(mode, config, os.path.join(work, mode), a.processes, a.timeout)
            print(f"{mode}: {runs[mode]['wall_s']:.1f} s", flush=True)
        if "one" in runs:
            for mode in runs:
                runs[mode]["speedup_vs_one"] = runs["one"]["wall_s"] / runs[mode]["wall_s"]
                if mode != "one":
                    runs[mode]["vs_one"] = compare(os.path.join(work, "one", "metrics.csv"),
                                                   os.path.join(work, mode, "metrics.csv"))
        body = {"benchmark": "broad_study", "config": os.path.relpath(a.config, ROOT),
                "samples_per_cell": a.samples_per_cell, "usable_cores": usable_cores(), "runs": runs,
                "target_speedup_default": 1.6}
        import cranejax

        from .machine import info

        cranejax.use_all_cores()  # the machine record shows the default devices
        body["machine"] = info()
    finally:
        shutil.rmtree(work, ignore_errors=True)
    path = os.path.join(a.out, "broad_study.json")
    jsonio.write(path, body)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
