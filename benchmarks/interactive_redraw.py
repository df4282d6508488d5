"""Re-draw time of the interactive notebook's sliders, without a browser.

    python -m benchmarks.interactive_redraw --out DIR [--moves 30]

Executes the cells of ``notebooks/d_interactive.ipynb`` tagged ``app`` (the
jitted rollout, the figure and its callback ``redraw``), then calls
``redraw`` with ``--moves`` random slider settings after the first compile
and writes ``DIR/interactive_redraw.json``: every move's seconds (rollout of
10 s of Exp. 1 + re-drawing the figure to PNG), their median and maximum, and
the first call's (compile) time; the rollout alone, timed again after
each move with the same values; also the CPU seconds of each move
(all threads of the process), which a loaded machine disturbs less.  The target is ≤ 0.3 s per move.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import time

import numpy as np

NOTEBOOK = pathlib.Path(__file__).resolve().parents[1] / "notebooks" / "d_interactive.ipynb"

#: slider ranges of the notebook (name: (low, high))
RANGES = {"kp_theta_s": (5, 200), "kp_x": (10, 400), "kp_l": (50, 1500), "phi_theta_s": (0.1, 100),
          "phi_x": (0.1, 100), "phi_l": (0.1, 100), "m_c": (0.5, 3.0), "k_swing": (0, 100)}


def app_namespace(path=NOTEBOOK) -> dict:
    """The namespace after running the notebook's cells tagged ``app``."""
    import nbformat

    nb = nbformat.read(path, as_version=4)
    ns: dict = {"__name__": "d_interactive"}
    for cell in nb.cells:
        if cell.cell_type == "code" and "app" in cell.metadata.get("tags", []):
            exec(compile(cell.source, f"{path.name}", "exec"), ns)  # noqa: S102 -- the notebook is this repository's
    return ns


def moves(n: int, seed: int = 0) -> list[dict]:
    """``n`` random slider settings (one slider changed at a time, as a user does)."""
    rng = np.random.default_rng(seed)
    names = sorted(RANGES)
    out = []
    for _ in range(n):
        name = names[rng.integers(len(names))]
        lo, hi = RANGES[name]
        out.append({name: float(rng.uniform(lo, hi))})
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.interactive_redraw", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", required=True)
    ap.add_argument("--moves", type=int, default=30)
    a = ap.parse_args(argv)
    t0 = time.perf_counter()
    ns = app_namespace()
    setup_s = time.perf_counter() - t0
    values: dict = {}
    times, cpu, rollout = [], [], []
    for mv in moves(a.moves):
        values.update(mv)
        c0 = time.process_time()
        times.append(ns["redraw"](**values))
        cpu.append(time.process_time() - c0)
        t0 = time.perf_counter()
        ns["simulate_values"]({**ns["START"], **values})  # the rollout alone, same values
        rollout.append(time.perf_counter() - t0)
    res = {"benchmark": "interactive_redraw", "notebook": str(NOTEBOOK.name), "setup_and_compile_s": setup_s,
           "moves": a.moves, "redraw_s": times, "median_s": float(np.median(times)), "max_s": float(np.max(times)),
           "redraw_cpu_s": cpu, "median_cpu_s": float(np.median(cpu)),
           "rollout_s": rollout, "median_rollout_s": float(np.median(rollout)),
           "target_s": 0.3, "load_average": os.getloadavg(), "cpus": os.cpu_count()}
    os.makedirs(a.out, exist_ok=True)
    with open(os.path.join(a.out, "interactive_redraw.json"), "w") as fh:
        json.dump(res, fh, indent=1)
    print(
        f"median {res['median_s']:.3f} s (CPU {res['median_cpu_s']:.3f} s, rollout alone {res['median_rollout_s']:.3f} s), "
        f"max {res['max_s']:.3f} s over {a.moves} moves "
        f"(setup + compile {setup_s:.1f} s, load {res['load_average'][0]:.1f})"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
