"""Cost of friction: a friction rollout against a frictionless one, same process.

Both rollouts are ``cranejax.simulate`` of the same batch (the hand-damped
gains ``cranejax.DAMPED_GAINS``, so that the frictionless loop stays
finite), differing only in ``CraneParams.friction`` (None or
``PAPER_FRICTION``).  ``--scenarios same``: B copies of Exp. 1's move;
``varied``: B seeded moves (cargo 0.5–3 kg, start length 0.3–0.6 m, targets
slew ±1.2 rad, trolley 0.1–0.7 m, length 0.3–0.65 m), as in a robustness
study, where the rows pass friction knees at different steps.  The two are compiled first, then timed interleaved
(frictionless, friction, frictionless, …) so that the shared machine's noise
hits both alike; the JSON holds every timing, the medians, the spread
(min/max) and the ratio of medians, for sampled (5 ms hold) and continuous
control.  Target (issue 10): ratio ≤ 3 at B = 1024.

    python -m benchmarks.friction_cost --batch 1024 --duration 1 --repeats 7 --scenarios varied --out DIR/friction_cost.json
"""

from __future__ import annotations

import argparse
import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)

from benchmarks import write_json  # noqa: E402  (after the path set-up above)
from benchmarks.timing import time_alternating  # noqa: E402


def scenarios(batch, friction, kind="same"):
    """The benchmark's batch (``--scenarios``, module docstring)."""
    import numpy as np

    import cranejax as cj

    if kind == "same":
        return cj.stack_scenarios([cj.scenario(plant=cj.CraneParams(friction=friction))] * batch)
    r = np.random.default_rng(0)
    out = []
    for _ in range(batch):
        mass, l0 = float(r.uniform(0.5, 3.0)), float(r.uniform(0.3, 0.6))
        target = (float(r.uniform(-1.2, 1.2)), float(r.uniform(0.1, 0.7)), float(r.uniform(0.3, 0.65)))
        out.append(cj.scenario(plant=cj.CraneParams(m_c=mass, friction=friction), start=(0, 0, l0, 0, 0), target=target))
    return cj.stack_scenarios(out)


def measure(batch=1024, duration=1.0, repeats=7, modes=("sampled", "continuous"), kind="same"):
    """Timings (s) of friction and frictionless rollouts per mode; see module docstring."""
    import jax

    import cranejax as cj

    ctrl = cj.AdaptiveController(gains=cj.DAMPED_GAINS)
    out = {"batch": batch, "scenarios": kind, "duration_s": duration, "repeats": repeats, "backend": jax.default_backend(),
           "devices": jax.device_count(), "modes": {}}
    for mode in modes:
        runs = {}
        for name, fr in (("frictionless", None), ("friction", cj.PAPER_FRICTION)):
            runs[name] = lambda sc=scenarios(batch, fr, kind): jax.block_until_ready(
                cj.simulate(ctrl, sc, duration=duration, continuous=mode == "continuous", record_every=0.1).q)
        t = time_alternating(runs, repeats)
        times, med = {k: v["times_s"] for k, v in t.items()}, {k: v["median_s"] for k, v in t.items()}
        steps = batch * round(duration / 1e-3)
        out["modes"][mode] = {
            "first_call_s": {k: v["first_s"] for k, v in t.items()},
            "times_s": times,
            "median_s": med,
            "min_s": {k: v["min_s"] for k, v in t.items()},
            "max_s": {k: v["max_s"] for k, v in t.items()},
            "steps_per_s_median": {k: steps / v for k, v in med.items()},
            "ratio_of_medians": med["friction"] / med["frictionless"],
            "ratio_range": [min(times["friction"]) / max(times["frictionless"]),
                            max(times["friction"]) / min(times["frictionless"])],
        }
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--batch", type=int, default=1024)
    ap.add_argument("--duration", type=float, default=1.0)
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--modes", nargs="+", default=["sampled", "continuous"], choices=["sampled", "continuous"])
    ap.add_argument("--scenarios", default="same", choices=["same", "varied"])
    ap.add_argument("--out", default="friction_cost.json")
    a = ap.parse_args(argv)
    res = measure(a.batch, a.duration, a.repeats, tuple(a.modes), a.scenarios)
    write_json(a.out, res)
    for mode, r in res["modes"].items():
        print(f"{mode}: friction / frictionless = {r['ratio_of_medians']:.2f} (medians "
              f"{r['median_s']['friction']:.3f} s / {r['median_s']['frictionless']:.3f} s, "
              f"range {r['ratio_range'][0]:.2f}–{r['ratio_range'][1]:.2f})")


if __name__ == "__main__":
    main()
