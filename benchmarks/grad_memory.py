"""Peak memory and time of the tuning gradient versus a forward evaluation.

For each size (B scenarios × T seconds; 1 ms RK4, 5 ms sampled control, the
Exp. 1 robust distribution and the cost of configs/tune_exp1.toml at its
start gains, costs sampled every 50 ms) two fresh subprocesses run

  forward:  J = objective(z)                     (jitted)
  gradient: (J, ∇J) = value_and_grad(objective)(z) (jitted)

and report compile time, run time (best of --repeat runs after compiling) and
the process's peak resident memory (``ru_maxrss``: everything, the Python
interpreter, JAX, XLA's compiler and the buffers included).  The ratio
gradient/forward is of run times.

    python -m benchmarks.grad_memory --out out/grad_memory.json
    python -m benchmarks.grad_memory --sizes 64x5 1024x30 --out out/gm.json

Writes a JSON list of records and prints a table.  Uses the public API only
(cranejax and tuning).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

from benchmarks import write_json
from benchmarks.timing import time_one

DEFAULT_SIZES = ("64x5", "256x5", "1024x5", "1024x30")
HERE = os.path.dirname(os.path.abspath(__file__))
CONFIG = os.path.join(os.path.dirname(HERE), "configs", "tune_exp1.toml")


def child(mode: str, B: int, duration: float, repeat: int, config: str) -> dict:
    import resource

    import jax
    import jax.numpy as jnp

    from tuning import config as cfgmod

    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    cfg, _ = cfgmod.load(config)
    space = cfgmod.param_space(cfg)
    obj = cfgmod.build_objective(cfg, duration=duration)
    batch = cfgmod.scenario_distribution(cfg).sample(B, 0)
    z = jnp.asarray(space.start(), jnp.float32)

    def J(z):
        return obj.evaluate(space.to_controller(z), batch)[0]

    fn = jax.jit(J) if mode == "forward" else jax.jit(jax.value_and_grad(J))
    t0 = time.perf_counter()
    compiled = fn.lower(z).compile()
    compile_s = time.perf_counter() - t0
    last = {}
    times = time_one(lambda: last.update(out=jax.block_until_ready(compiled(z))), repeat, first=False)["times_s"]
    out = last["out"]
    value = float(out if mode == "forward" else out[0])
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    return {"mode": mode, "batch": B, "duration_s": duration, "steps": int(round(duration / 1e-3)),
            "compile_s": compile_s, "run_s": min(times), "run_s_all": times, "objective": value,
            "peak_rss_mib": rss, "rss_after_imports_mib": rss0}


def run_child(mode, B, duration, repeat, config, timeout):
    cmd = [sys.executable, "-m", "benchmarks.grad_memory", "--child", mode, str(B), str(duration),
           "--repeat", str(repeat), "--config", config]
    t0 = time.perf_counter()
    try:
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, cwd=os.path.dirname(HERE))
    except subprocess.TimeoutExpired:
        return {"mode": mode, "batch": B, "duration_s": duration, "error": f"timed out after {timeout} s"}
    if r.returncode != 0:
        return {"mode": mode, "batch": B, "duration_s": duration, "error": r.stderr.strip().splitlines()[-1:]}
    rec = json.loads(r.stdout.strip().splitlines()[-1])
    rec["wall_s"] = time.perf_counter() - t0
    return rec


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--sizes", nargs="+", default=list(DEFAULT_SIZES), metavar="BxT",
                   help="batch x horizon (s) pairs, default " + " ".join(DEFAULT_SIZES))
    p.add_argument("--repeat", type=int, default=2, help="timed runs after compiling (best is reported)")
    p.add_argument("--config", default=CONFIG, help="tuning config giving distribution, costs and start gains")
    p.add_argument("--timeout", type=float, default=1800, help="per-subprocess limit, s")
    p.add_argument("--out", default="out/grad_memory.json", help="JSON output path")
    p.add_argument("--child", nargs=3, metavar=("MODE", "B", "T"), help=argparse.SUPPRESS)
    a = p.parse_args(argv)
    if a.child:
        mode, B, T = a.child
        print(json.dumps(child(mode, int(B), float(T), a.repeat, a.config)))
        return 0
    records = []
    for size in a.sizes:
        B, T = size.lower().split("x")
        pair = {}
        for mode in ("forward", "gradient"):
            rec = run_child(mode, int(B), float(T), a.repeat, a.config, a.timeout)
            pair[mode] = rec
            records.append(rec)
            print(json.dumps(rec), flush=True)
        if "error" not in pair["forward"] and "error" not in pair["gradient"]:
            records.append({"mode": "ratio", "batch": int(B), "duration_s": float(T),
                            "grad_over_forward_time": pair["gradient"]["run_s"] / pair["forward"]["run_s"],
                            "grad_peak_rss_mib": pair["gradient"]["peak_rss_mib"],
                            "forward_peak_rss_mib": pair["forward"]["peak_rss_mib"]})
    meta = {"machine": {"cpus": os.cpu_count(), "loadavg_at_end": os.getloadavg()}, "records": records}
    write_json(a.out, meta)
    print(f"{'B':>6} {'T s':>6} {'fwd s':>8} {'grad s':>8} {'ratio':>6} {'fwd MiB':>8} {'grad MiB':>9}")
    for r in records:
        if r["mode"] == "ratio":
            f = next(
                x for x in records if x["mode"] == "forward" and x["batch"] == r["batch"] and x["duration_s"] == r["duration_s"]
            )
            g = next(
                x for x in records if x["mode"] == "gradient" and x["batch"] == r["batch"] and x["duration_s"] == r["duration_s"]
            )
            print(f"{r['batch']:>6} {r['duration_s']:>6g} {f['run_s']:>8.2f} {g['run_s']:>8.2f} "
                  f"{r['grad_over_forward_time']:>6.2f} {f['peak_rss_mib']:>8.0f} {g['peak_rss_mib']:>9.0f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
