"""What merging the broad study's programs would cost and change, per group of
``configs/robustness_broad.toml`` (its first ``--rows`` scenarios of each group).

    python -m benchmarks.law_switch --out FILE.json [--rows 256] [--repeat 3] [--groups 0,1,2,3]

1. One program for two laws: the adaptive law (paper gains) and the LQR, each
   run alone and as a ``cranejax.control.switch.LawSwitch`` of both (what
   ``run.share_programs = true`` runs).  Recorded: whether q, dq, u, m̂,
   failures are bit-identical (and the largest difference where not), the
   first call's wall and CPU seconds (compile and run: the switch acting as
   the LQR reuses the program compiled for it acting as the adaptive law),
   and the best of ``--repeat`` later calls, alternated.
2. A frictionless group in the friction program (``--friction-zero``): the
   adaptive law on the first group's scenarios with friction switched on at
   zero strength (``friction_scale`` 0: the IMEX integrator of friction runs,
   against RK4 today); the largest differences.

CPU seconds are ``time.process_time`` of this process (all its threads).
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

from benchmarks import write_json

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
FIELDS = ("q", "dq", "u", "m_hat", "failed", "fail_time")


def compare(a, b) -> dict:
    out = {}
    for k in FIELDS:
        x, y = np.asarray(getattr(a, k), float), np.asarray(getattr(b, k), float)
        same = bool(np.array_equal(x, y, equal_nan=True))
        both = np.isfinite(x) & np.isfinite(y)
        out[k] = {"identical": same, "max_abs_diff": float(np.max(np.abs(x[both] - y[both]), initial=0.0)),
                  "n_different": int(np.count_nonzero(~((x == y) | (np.isnan(x) & np.isnan(y)))))}
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.law_switch", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", required=True, help="JSON file to write")
    ap.add_argument("--rows", type=int, default=256, help="scenarios per group (default 256, the study's batch)")
    ap.add_argument("--repeat", type=int, default=3, help="later calls per variant, alternated (default 3)")
    ap.add_argument("--groups", default="0,1,2,3", help="which of the 4 groups (default all)")
    ap.add_argument("--friction-zero", action="store_true", help="also run part 2")
    a = ap.parse_args(argv)

    import cranejax as cj
    from benchmarks.machine import info as machine_info
    from cranejax.control.switch import LawSwitch
    from cranejax.robustness import build_controller, load_config, make_scenario_set

    load_before = os.getloadavg()
    cfg = load_config(os.path.join(ROOT, "configs", "robustness_broad.toml"))
    sset = make_scenario_set(cfg)
    groups = list(sset.groups().items())
    res = {"what": __doc__.split("\n\n")[0], "rows": a.rows, "law_switch": []}

    def timed(ctrl, scen, ts):
        t0, c0 = time.perf_counter(), time.process_time()
        tr = cj.simulate(ctrl, scen, time=ts)
        np.asarray(tr.q)
        return tr, time.perf_counter() - t0, time.process_time() - c0

    for gi in [int(g) for g in a.groups.split(",")]:
        key, rows = groups[gi]
        rows = rows[: a.rows]
        scen, ts = sset.to_scenarios(rows, noisy=key.noisy), cfg.time_settings(key.control_period)
        ad = build_controller(cfg.controllers["paper"], cfg, key.friction)
        lq = build_controller(cfg.controllers["lqr"], cfg, key.friction)
        variants = {"adaptive": ad, "lqr": lq, "switch_adaptive": LawSwitch.of([ad, lq], 0),
                    "switch_lqr": LawSwitch.of([ad, lq], 1)}
        first, trajs = {}, {}
        for name, c in variants.items():
            trajs[name], w, cpu = timed(c, scen, ts)
            first[name] = {"wall_s": w, "cpu_s": cpu}
            print(f"{key.label()} {name}: first call {w:.2f} s wall, {cpu:.2f} s CPU", flush=True)
        later = {name: [] for name in variants}
        for _ in range(a.repeat):
            for name, c in variants.items():
                _, w, cpu = timed(c, scen, ts)
                later[name].append({"wall_s": w, "cpu_s": cpu})
        best = {name: min(r["cpu_s"] for r in v) for name, v in later.items()}
        res["law_switch"].append({
            "group": key.label(), "rows": int(len(rows)),
            "adaptive_vs_switch": compare(trajs["adaptive"], trajs["switch_adaptive"]),
            "lqr_vs_switch": compare(trajs["lqr"], trajs["switch_lqr"]),
            "first_call": first, "later_calls": later, "best_later_cpu_s": best,
            "switch_over_alone_cpu": {"adaptive": best["switch_adaptive"] / best["adaptive"],
                                      "lqr": best["switch_lqr"] / best["lqr"]},
        })
        print(key.label(), "best later CPU s", {k: round(v, 3) for k, v in best.items()}, flush=True)
    if a.friction_zero:
        key, rows = groups[0]
        assert not key.friction
        rows = rows[: a.rows]
        scen, ts = sset.to_scenarios(rows, noisy=key.noisy), cfg.time_settings(key.control_period)
        ad = build_controller(cfg.controllers["paper"], cfg, False)
        f, n = cj.PAPER_FRICTION, len(rows)  # the paper's friction with f1 = f3 = 0 (friction_scale 0)
        off = cj.Friction(f1=np.zeros((n, 3)), f2=np.broadcast_to(np.asarray(f.f2), (n, 3)).copy(), f3=np.zeros((n, 3)))
        zero = scen.replace(plant=scen.plant.replace(friction=off))
        rk4, _, _ = timed(ad, scen, ts)
        imex, _, _ = timed(ad, zero, ts)
        res["friction_zero"] = {"group": key.label(), "rows": int(len(rows)), "controller": "paper",
                                "rk4_vs_imex_at_zero_friction": compare(rk4, imex)}
    res["loadavg_before_after"] = [list(load_before), list(os.getloadavg())]
    res["machine"] = machine_info()
    write_json(a.out, res)
    return 0


if __name__ == "__main__":
    sys.exit(main())
