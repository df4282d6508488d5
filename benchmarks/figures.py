"""CPU time of the two figures of ``cranejax simulate`` (time series and
cargo path), the drawing code of this tree against that of an older commit,
on the same trajectories, in one run.

    python -m benchmarks.figures --out out/figures.json [--baseline-rev ef98168] [--cli 3]

The trajectories: Exp. 1, 30 s, the proposed law (paper gains: fails at
2.55 s) and the LQR, simulated once and saved.  Each case is then timed

- cold: a fresh Python process per sample that imports matplotlib, loads
  the saved trajectories and draws both figures once (what one
  ``cranejax simulate`` pays: font and math-text caches empty), reported as
  the CPU time of the drawing and of ``import matplotlib.pyplot``;
- warm: in this process, the two variants alternated ``--repeat`` times;
- cli (``--cli N``, N fresh processes per tree, alternated): the figures as
  ``cranejax simulate --experiment 1`` really pays them, in the command's
  own process after its simulation (JAX loaded): CPU seconds
  (``time.process_time``) inside ``cranejax.plots.plot_time_series`` and
  ``plot_cargo_path_3d``, the first call's lazy ``import matplotlib.pyplot``
  included, from this tree and from a ``git worktree`` of the baseline
  revision (removed afterwards).

The baseline's ``cranejax/plots.py`` is read with ``git show REV:...`` and
loaded as a module of its own (it needs only NumPy and matplotlib); the
current one is ``cranejax.plots``.  Reports medians and the ratio
current/baseline.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
import types

import numpy as np

from benchmarks import write_json

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
BASELINE_REV = "ef98168"  # the last commit before the figure work of issue 23 / 19 item 4

_COLD = r"""
import sys, time, json, types, importlib.util
import numpy as np
t0 = time.process_time()
import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot
t_import = time.process_time() - t0
spec = importlib.util.spec_from_file_location("plots_under_test", sys.argv[1])
mod = importlib.util.module_from_spec(spec)
sys.modules["plots_under_test"] = mod
spec.loader.exec_module(mod)
d = np.load(sys.argv[2])
runs = {}
for name in ("proposed", "lqr"):
    runs[name] = types.SimpleNamespace(**{k: d[f"{name}.{k}"] for k in ("t", "q", "u", "m_hat", "target", "failed",
                                                                         "fail_time", "fail_reason")})
t0 = time.process_time()
mod.plot_time_series(runs, sys.argv[3] + "/ts.png", "title")
mod.plot_cargo_path_3d(runs, sys.argv[3] + "/path.png", "title")
print(json.dumps({"draw_cpu_s": time.process_time() - t0, "import_cpu_s": t_import}))
"""


_CLI = r"""
import json, sys, time
import cranejax.plots as P
spent = {}
def timed(name, fn):
    def wrapper(*a, **k):
        t0 = time.process_time()
        try:
            return fn(*a, **k)
        finally:
            spent[name] = spent.get(name, 0.0) + time.process_time() - t0
    return wrapper
P.plot_time_series = timed("time_series", P.plot_time_series)
P.plot_cargo_path_3d = timed("cargo_path_3d", P.plot_cargo_path_3d)
from cranejax.cli import main
code = main(["simulate", "--experiment", "1", "--out", sys.argv[1]])
print(json.dumps({"code": code, "figures_cpu_s": sum(spent.values()), **spent,
                  "process_cpu_s": time.process_time()}))
"""


def cli_runs(rev: str, n: int, scratch: str) -> dict:
    """``n`` fresh ``cranejax simulate --experiment 1`` processes per tree
    (this one, a worktree of ``rev``), alternated; each run's record of
    ``_CLI``.  The compilation cache is off (the figures do not depend on it)."""
    from benchmarks.startup import _env, baseline_tree

    trees = {"baseline": baseline_tree(rev, scratch), "current": ROOT}
    out = {k: [] for k in trees}
    try:
        for i in range(n):
            for k, tree in trees.items():
                env = _env(tree, None)
                r = subprocess.run([sys.executable, "-c", _CLI, os.path.join(scratch, f"cli_{k}_{i}")], cwd=tree,
                                   env=env, capture_output=True, text=True, check=True)
                out[k].append(json.loads(r.stdout.strip().splitlines()[-1]))
    finally:
        subprocess.run(["git", "-C", ROOT, "worktree", "remove", "--force", trees["baseline"]], check=False,
                       capture_output=True)
    return out


def load_module(path, name):
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    return mod


def baseline_source(rev: str, dest: str) -> str:
    """Write the baseline's plots.py to ``dest`` (its one package import, the
    units constant, inlined) and return the path."""
    src = subprocess.run(["git", "-C", ROOT, "show", f"{rev}:cranejax/plots.py"], capture_output=True, text=True,
                         check=True).stdout
    src = src.replace("from .common.units import DEG_PER_RAD", "DEG_PER_RAD = 180.0 / 3.141592653589793")
    path = os.path.join(dest, "plots_baseline.py")
    with open(path, "w") as fh:
        fh.write(src)
    return path


def current_source(dest: str) -> str:
    """This tree's plots.py, standalone the same way (and its lazy import of
    FAIL_REASONS replaced by the saved text)."""
    with open(os.path.join(ROOT, "cranejax", "plots.py")) as fh:
        src = fh.read()
    src = src.replace("from .common.units import DEG_PER_RAD", "DEG_PER_RAD = 180.0 / 3.141592653589793")
    src = src.replace("from .sim.rollout import FAIL_REASONS  # a Trajectory: JAX is loaded already",
                      "FAIL_REASONS = ('', 'non-finite state', 'cable length out of (l_min, l_max)', "
                      "'swing angle reached ±90°')")
    path = os.path.join(dest, "plots_current.py")
    with open(path, "w") as fh:
        fh.write(src)
    return path


def trajectories(path, duration):
    import cranejax as cj

    arrays = {}
    for name in ("proposed", "lqr"):
        ctrl, sc, _ = cj.experiments.get("1", name)
        tr = cj.simulate(ctrl, sc, duration=duration)
        for k in ("t", "q", "u", "m_hat", "target", "failed", "fail_time", "fail_reason"):
            arrays[f"{name}.{k}"] = np.asarray(getattr(tr, k))
    np.savez(path, **arrays)
    d = np.load(path)
    return {name: types.SimpleNamespace(**{k: d[f"{name}.{k}"] for k in ("t", "q", "u", "m_hat", "target", "failed",
                                                                         "fail_time", "fail_reason")})
            for name in ("proposed", "lqr")}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.figures", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", required=True, help="JSON file to write")
    ap.add_argument("--baseline-rev", default=BASELINE_REV, help=f"git revision of the baseline (default {BASELINE_REV})")
    ap.add_argument("--repeat", type=int, default=5, help="warm repetitions of each variant (default 5)")
    ap.add_argument("--cold", type=int, default=3, help="fresh processes per variant (default 3)")
    ap.add_argument("--duration", type=float, default=30.0, help="simulated seconds (default 30)")
    ap.add_argument("--cli", type=int, default=0, metavar="N",
                    help="also N fresh 'cranejax simulate --experiment 1' processes per tree, the figures' CPU "
                         "timed inside them (default 0: skip)")
    a = ap.parse_args(argv)
    from benchmarks.machine import info as machine_info

    load_before = os.getloadavg()
    with tempfile.TemporaryDirectory() as tmp:
        runs = trajectories(os.path.join(tmp, "runs.npz"), a.duration)
        paths = {"baseline": baseline_source(a.baseline_rev, tmp), "current": current_source(tmp)}
        cold = {k: [] for k in paths}
        for _ in range(a.cold):  # alternated
            for k, p in paths.items():
                r = subprocess.run([sys.executable, "-c", _COLD, p, os.path.join(tmp, "runs.npz"), tmp],
                                   capture_output=True, text=True, check=True)
                cold[k].append(json.loads(r.stdout.strip().splitlines()[-1]))
        import matplotlib

        matplotlib.use("Agg")
        mods = {k: load_module(p, f"plots_{k}") for k, p in paths.items()}
        warm = {k: [] for k in paths}
        for _ in range(a.repeat):
            for k, mod in mods.items():
                t0 = time.process_time()
                mod.plot_time_series(runs, os.path.join(tmp, f"{k}_ts.png"), "title")
                mod.plot_cargo_path_3d(runs, os.path.join(tmp, f"{k}_path.png"), "title")
                warm[k].append(time.process_time() - t0)
        sizes = {k: {f: os.path.getsize(os.path.join(tmp, f"{k}_{f}.png")) for f in ("ts", "path")} for k in paths}
        cli = cli_runs(a.baseline_rev, a.cli, tmp) if a.cli else None
    med = lambda xs: statistics.median(xs)  # noqa: E731
    res = {
        "what": "CPU seconds to draw and write the two figures of cranejax simulate (Exp. 1, both laws)",
        "samples_per_run": int(len(runs["proposed"].t)), "baseline_rev": a.baseline_rev,
        "cold_draw_cpu_s": {k: [c["draw_cpu_s"] for c in v] for k, v in cold.items()},
        "cold_import_matplotlib_cpu_s": {k: [c["import_cpu_s"] for c in v] for k, v in cold.items()},
        "warm_cpu_s": warm, "png_bytes": sizes,
        "median": {"cold": {k: med([c["draw_cpu_s"] for c in v]) for k, v in cold.items()},
                   "warm": {k: med(v) for k, v in warm.items()}},
    }
    res["median"]["cold_with_import"] = {
        k: med([c["draw_cpu_s"] + c["import_cpu_s"] for c in v]) for k, v in cold.items()}
    modes = ["cold", "warm", "cold_with_import"]
    if cli is not None:
        res["cli_runs"] = cli
        res["median"]["cli"] = {k: med([c["figures_cpu_s"] for c in v]) for k, v in cli.items()}
        modes.append("cli")
    res["ratio_current_over_baseline"] = {m: res["median"][m]["current"] / res["median"][m]["baseline"]
                                          for m in modes}
    res["loadavg_before_after"] = [list(load_before), list(os.getloadavg())]
    res["machine"] = machine_info()
    write_json(a.out, res)
    print(json.dumps({"median": res["median"], "ratio": res["ratio_current_over_baseline"]}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
