"""Building a batch of scenarios: ``cranejax.scenarios_from_arrays`` (one
vectorised validation pass) against ``stack_scenarios`` of single
``cranejax.scenario`` calls, and a robustness scenario set's
``to_scenarios`` (the path studies and tuning take).

    python -m benchmarks.scenario_build --out out/bench [--n 1000000] [--n-stack 10000]

Writes ``scenario_build.json``: seconds to build and validate ``n`` random
Exp.-1-like scenarios from arrays (best of 3), the same for ``n_stack``
scenarios both ways, and their ratio (target: 10⁶ in ≤ 2 s).
"""

from __future__ import annotations

import argparse
import os

import numpy as np

from benchmarks.timing import time_one


def random_arrays(n: int, seed: int = 0) -> dict:
    """Keyword arrays for ``scenarios_from_arrays``: n scenarios, mass, start
    swings, targets and knock times varying."""
    rng = np.random.default_rng(seed)
    start = np.zeros((n, 5))
    start[:, 2] = 0.3
    start[:, 3:] = rng.uniform(-0.25, 0.25, (n, 2))
    target = np.column_stack([rng.uniform(0.3, 1.5, n), rng.uniform(0.3, 0.7, n), rng.uniform(0.3, 0.7, n)])
    return {"m_c": rng.uniform(0.5, 3.0, n), "start": start, "target": target,
            "kick_time": np.where(rng.random(n) < 0.3, 8.0, np.inf), "seed": np.arange(n)}


def best_of(fn, repeats: int = 3) -> float:
    """The fastest of ``repeats`` calls of ``fn`` (the first included), s."""
    return time_one(fn, repeats, first=False)["min_s"]


def measure(n: int, n_stack: int) -> dict:
    import cranejax as cj
    from cranejax.robustness import ScenarioSet, generate_columns, parse_factors

    cj.scenarios_from_arrays()  # JAX's backend starts once, outside the timings
    big = random_arrays(n)
    small = random_arrays(n_stack)

    def stacked():
        return cj.stack_scenarios([cj.scenario(**{k: v[i] for k, v in small.items()}) for i in range(n_stack)])

    t_arrays = best_of(lambda: cj.scenarios_from_arrays(**big))
    t_small = best_of(lambda: cj.scenarios_from_arrays(**small))
    t_stack = best_of(stacked, 1)
    factors = parse_factors("factors", {"m_c": {"uniform": [0.5, 3.0]}, "start_theta1_deg": {"uniform": [-15, 15]},
                                        "target_x": {"uniform": [0.3, 0.7]}, "kick_time": {"choice": [8.0, np.inf]}})
    sset = ScenarioSet(*generate_columns(factors, 0, n))
    t_set = best_of(lambda: sset.to_scenarios(np.arange(n)))
    return {"n": n, "from_arrays_s": t_arrays, "from_arrays_per_scenario_us": 1e6 * t_arrays / n,
            "robustness_to_scenarios_s": t_set, "n_stack": n_stack, "from_arrays_small_s": t_small,
            "stack_scenarios_s": t_stack, "speedup_vs_stack": t_stack / t_small,
            "target_s": 2.0, "target_met": t_arrays <= 2.0}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.scenario_build", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", required=True, help="output folder for scenario_build.json")
    ap.add_argument("--n", type=int, default=10**6, help="scenarios built from arrays (default 10⁶)")
    ap.add_argument("--n-stack", type=int, default=10**4, help="scenarios for the stack_scenarios comparison")
    a = ap.parse_args(argv)
    from cranejax.common import jsonio

    from .machine import info

    body = {"benchmark": "scenario_build", **measure(a.n, a.n_stack), "machine": info()}
    path = os.path.join(a.out, "scenario_build.json")
    jsonio.write(path, body)
    print(f"{a.n} scenarios from arrays in {body['from_arrays_s']:.3f} s; {a.n_stack}: "
          f"{body['from_arrays_small_s'] * 1e3:.1f} ms vs stack_scenarios {body['stack_scenarios_s']:.2f} s "
          f"({body['speedup_vs_stack']:.0f}x); wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
