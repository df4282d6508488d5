"""Start-up cost of the command line, cold and warm, against an older revision.

    python -m benchmarks.startup --out FILE.json [--cases help,simulate,...] [--baseline-rev REV] [--repeats N]

Each case is one command, run as a fresh process (``python -m cranejax ...``
or ``python -m studies.main_job``) from this tree ("new") and from a
``git worktree`` of ``--baseline-rev`` (default ``ef98168``, the code before
the compilation cache and the lazy imports; ``--baseline-rev none`` skips
it; ``--baseline-rev HEAD`` compares with this very code run with the cache
off, the like-for-like baseline of a case whose command changed since
``ef98168``, such as the main job).  Per repeat and case the runs alternate::

    baseline, new cold (an empty cache folder), baseline, new warm (the folder the cold run filled)

The baseline has no cache (its two runs are both cold; JAX's own cache
variables are removed from its environment).  Recorded per run: wall seconds
and CPU seconds (user + system of the child process, ``resource.getrusage``).

Cases (``--cases``, comma-separated; default all but ``broad`` and ``main_job``,
which take minutes each):

  help              cranejax --help
  simulate          cranejax simulate --experiment 1 (with the two figures)
  simulate_noplots  cranejax simulate --experiment 1 --no-plots
  quick             cranejax robustness --config configs/robustness_quick.toml (figures on)
  broad             cranejax robustness --config configs/robustness_broad.toml
  tune              cranejax tune --config configs/tune_exp1.toml until its first iteration is
                    written to history.jsonl (then the process is killed; time to that point)
  main_job          python -m studies.main_job

The JSON holds every run, the medians per (case, tree, cold/warm), the
ratios new/baseline, and the machine's load average before and after.
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import signal
import subprocess
import sys
import tempfile
import time

from . import write_json
from .machine import info as machine_info

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DEFAULT_BASELINE = "ef98168"

CASES = {
    "help": ["-m", "cranejax", "--help"],
    "simulate": ["-m", "cranejax", "simulate", "--experiment", "1", "--out", "{out}"],
    "simulate_noplots": ["-m", "cranejax", "simulate", "--experiment", "1", "--no-plots", "--out", "{out}"],
    "quick": ["-m", "cranejax", "robustness", "--config", "configs/robustness_quick.toml", "--quiet", "--out", "{out}"],
    "broad": ["-m", "cranejax", "robustness", "--config", "configs/robustness_broad.toml", "--quiet", "--out", "{out}"],
    "tune": ["-m", "cranejax", "tune", "--config", "configs/tune_exp1.toml", "--no-progress", "--out", "{out}"],
    "main_job": ["-m", "studies.main_job", "--out", "{out}"],
}
DEFAULT_CASES = ("help", "simulate", "simulate_noplots", "quick", "tune")
#: cases whose time ends at a file's first line (the process is then killed)
UNTIL_FIRST_LINE = {"tune": "history.jsonl"}


def baseline_tree(rev: str, parent: str) -> str:
    """Check out ``rev`` into ``parent/tree`` (``git worktree add --detach``)."""
    path = os.path.join(parent, "tree")
    res = subprocess.run(["git", "-C", ROOT, "worktree", "add", "--detach", path, rev], check=False,
                         capture_output=True, text=True)
    if res.returncode != 0:
        why = (res.stderr.strip().splitlines() or ["git worktree add failed"])[-1]
        sys.exit(f"startup.py: error: --baseline-rev {rev}: not a revision of this repository ({why})")
    return path


def _env(tree: str, cache: str | None) -> dict:
    env = {k: v for k, v in os.environ.items()
           if not k.startswith(("CRANEJAX_CACHE", "JAX_COMPILATION_CACHE", "JAX_PERSISTENT_CACHE"))}
    env["PYTHONPATH"] = tree
    env["MPLBACKEND"] = "Agg"
    if cache is None:
        env["CRANEJAX_CACHE"] = "0"
    else:
        env["CRANEJAX_CACHE_DIR"] = cache
    return env


def _has_line(path: str) -> bool:
    try:
        with open(path) as fh:
            return fh.readline().endswith("\n")
    except FileNotFoundError:
        return False


def run_case(case: str, tree: str, cache: str | None, scratch: str) -> dict:
    """One run of ``case`` from ``tree`` (cache folder ``cache``, None: off):
    {wall_s, cpu_s, returncode}."""
    out = tempfile.mkdtemp(prefix=f"{case}_", dir=scratch)
    shutil.rmtree(out)  # the commands make it
    args = CASES[case]
    if not os.path.isdir(os.path.join(tree, "studies")):  # a tree from before the studies left tuning/
        args = [a.replace("studies.", "tuning.") for a in args]
    argv = [sys.executable, *(a.format(out=out) for a in args)]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.Popen(argv, cwd=tree, env=_env(tree, cache), stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    if case in UNTIL_FIRST_LINE:
        path = os.path.join(out, UNTIL_FIRST_LINE[case])
        while proc.poll() is None:
            if _has_line(path):
                break
            time.sleep(0.05)
        wall = time.perf_counter() - t0
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        _, err = proc.communicate()
        code = 0 if os.path.isfile(path) else proc.returncode
    else:
        _, err = proc.communicate()
        wall = time.perf_counter() - t0
        code = proc.returncode
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    shutil.rmtree(out, ignore_errors=True)
    if code != 0:
        print(f"  {case} failed in {tree} (exit {code}): {err.strip().splitlines()[-1:] or ''}", file=sys.stderr)
    return {"wall_s": wall, "cpu_s": cpu, "returncode": code}


def _median(xs):
    xs = sorted(xs)
    n = len(xs)
    return None if n == 0 else (xs[n // 2] if n % 2 else 0.5 * (xs[n // 2 - 1] + xs[n // 2]))


def summarise(runs: list) -> dict:
    """Medians per (case, tree, state) and the ratios new/baseline (baseline:
    all its runs, which are all cold)."""
    out = {}
    for case in dict.fromkeys(r["case"] for r in runs):
        mine = [r for r in runs if r["case"] == case and r["returncode"] == 0]
        med = {}
        for tree, state in (("baseline", "nocache"), ("new", "cold"), ("new", "warm")):
            sel = [r for r in mine if r["tree"] == tree and r["state"] == state]
            med[f"{tree}_{state}"] = {k: _median([r[k] for r in sel]) for k in ("wall_s", "cpu_s")} | {"n": len(sel)}
        base = med["baseline_nocache"]
        ratios = {}
        for state in ("cold", "warm"):
            for k in ("wall_s", "cpu_s"):
                b, n = base[k], med[f"new_{state}"][k]
                ratios[f"{state}_{k.removesuffix('_s')}"] = None if not b or n is None else n / b
        out[case] = {"medians": med, "ratio_new_over_baseline": ratios}
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.startup", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", required=True, metavar="FILE.json")
    ap.add_argument("--cases", default=",".join(DEFAULT_CASES),
                    help=f"comma-separated, of {', '.join(CASES)} (default {','.join(DEFAULT_CASES)})")
    ap.add_argument("--baseline-rev", default=DEFAULT_BASELINE, metavar="REV",
                    help=f"older revision to compare with (default {DEFAULT_BASELINE}; 'none': skip)")
    ap.add_argument("--repeats", type=int, default=1, metavar="N", help="cold/warm pairs per case (default 1)")
    args = ap.parse_args(argv)
    cases = [c.strip() for c in args.cases.split(",") if c.strip()]
    bad = [c for c in cases if c not in CASES]
    if bad or not cases:
        ap.error(f"--cases: unknown {bad}; choose from {', '.join(CASES)}")
    if args.repeats < 1:
        ap.error(f"--repeats must be >= 1, got {args.repeats}")
    scratch = tempfile.mkdtemp(prefix="startup_bench_")
    base = None if args.baseline_rev.lower() == "none" else baseline_tree(args.baseline_rev, scratch)
    load0 = os.getloadavg()
    runs = []

    def save():  # after every case, so that an interrupted run keeps what it measured
        body = {"benchmark": "startup", "command": "python -m benchmarks.startup " + " ".join(argv or sys.argv[1:]),
                "baseline_rev": args.baseline_rev, "machine": machine_info(),
                "load_avg_before": load0, "load_avg_after": os.getloadavg(),
                "summary": summarise(runs), "runs": runs}
        write_json(args.out, body)
        return body

    try:
        for case in cases:
            for rep in range(args.repeats):
                cache = os.path.join(scratch, f"cache_{case}_{rep}")
                order = [("baseline", None, "nocache"), ("new", cache, "cold"),
                         ("baseline", None, "nocache"), ("new", cache, "warm")]
                for tree, folder, state in order:
                    if tree == "baseline" and base is None:
                        continue
                    r = run_case(case, base if tree == "baseline" else ROOT, folder, scratch)
                    r.update(case=case, tree=tree, state=state, repeat=rep, load_avg_1min=os.getloadavg()[0])
                    runs.append(r)
                    print(f"{case:17s} {tree:8s} {state:7s} wall {r['wall_s']:7.2f} s  cpu {r['cpu_s']:7.2f} s"
                          f"{'' if r['returncode'] == 0 else '  FAILED'}", flush=True)
                shutil.rmtree(cache, ignore_errors=True)
            save()
    finally:
        if base is not None:
            subprocess.run(["git", "-C", ROOT, "worktree", "remove", "--force", base], check=False,
                           capture_output=True, text=True)
        shutil.rmtree(scratch, ignore_errors=True)
    body = save()
    for case, s in body["summary"].items():
        r = s["ratio_new_over_baseline"]
        print(f"{case:17s} new/baseline cpu: cold {r['cold_cpu']}, warm {r['warm_cpu']}; "
              f"wall: cold {r['cold_wall']}, warm {r['warm_wall']}")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
