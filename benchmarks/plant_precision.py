"""float32 against float64 on the full-size tower crane and on the lab rig.

    python -m benchmarks.plant_precision --out docs/performance/plant_precision.json

For each case, the same closed-loop run (the LQR designed on the plant, as
``cranejax simulate --controller lqr`` builds it) in float32 and in float64;
reports the largest |float32 − float64| over the run per coordinate, also
relative to the coordinate's range of motion, and the float32 spacing (ulp)
at the largest |q| reached.  Cases:

- ``lab``: the paper's rig (Exp. 1 move, 30 s), ideal sensors and drives;
- ``tower_ideal``: ``configs/plants/tower_40m.toml``'s mechanics and cable,
  frictionless, exact sensors, drives saturated but without lag (the arithmetic alone; 15 s);
- ``tower_file``: the whole file (friction, 1 mm / 0.01° quantisation, sway
  noise, 40 ms delay, lagged rate-limited drives).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import cranejax as cj  # noqa: E402
from benchmarks import write_json  # noqa: E402
from cranejax.plant.description import PlantDescription, load_plant  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
NAMES = ("theta_s", "x", "l", "theta_1", "theta_2")


def run_case(desc: PlantDescription, start, target, duration):
    design = desc.params.replace(friction=None)
    ctrl = cj.LQRController.design(design, target)
    sc = cj.scenario(start=start, target=target, **desc.scenario_kwargs())
    out = {}
    for dt in (jnp.float32, jnp.float64):
        t0 = time.perf_counter()
        tr = cj.simulate(ctrl, sc, duration=duration, dt=desc.dt, control_period=desc.control_period,
                         record_every=0.1 if desc.control_period <= 0.1 else desc.control_period, dtype=dt)
        q = np.asarray(tr.q, dtype=float)
        out[jnp.dtype(dt).name] = (q, bool(tr.failed), time.perf_counter() - t0)
    q32, q64 = out["float32"][0], out["float64"][0]
    diff = np.abs(q32 - q64).max(axis=0)
    span = np.maximum(np.ptp(q64, axis=0), 1e-12)
    peak = np.abs(q64).max(axis=0)
    return {
        "failed": {k: v[1] for k, v in out.items()},
        "wall_s": {k: round(v[2], 2) for k, v in out.items()},
        "max_abs_diff": dict(zip(NAMES, diff.tolist())),
        "max_diff_over_range_of_motion": dict(zip(NAMES, (diff / span).tolist())),
        "float32_ulp_at_peak": dict(zip(NAMES, np.spacing(peak.astype(np.float32)).astype(float).tolist())),
        "final_q_float64": dict(zip(NAMES, q64[-1].tolist())),
    }


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="plant_precision.json")
    ap.add_argument("--duration", type=float, default=60.0, help="tower runs, s (the lab run is 30 s)")
    a = ap.parse_args(argv)
    tower = load_plant(os.path.join(ROOT, "configs", "plants", "tower_40m.toml"))
    ideal = dataclasses.replace(tower, params=tower.params.replace(friction=None), sensor_resolution=(0.0,) * 5,
                                sensor_noise_std=None, delay=0, actuator_lag=(0.0,) * 3, rate_limit=(np.inf,) * 3)
    move = dict(start=(0.0, 10.0, 10.0, 0.0, 0.0), target=(np.pi / 4, 30.0, 30.0), duration=a.duration)
    res = {
        "lab": run_case(PlantDescription(), (0.0, 0.0, 0.3, 0.0, 0.0), (np.pi / 4, 0.5, 0.5), 30.0),
        # 15 s: without friction the lab-weighted LQR loses the saturated trolley axis at 17 s (both precisions)
        "tower_ideal": run_case(ideal, **dict(move, duration=min(a.duration, 15.0))),
        "tower_file": run_case(tower, **move),
    }
    for k, v in res.items():
        print(k, {n: f"{d:.2e}" for n, d in v["max_abs_diff"].items()}, "relative:",
              {n: f"{d:.1e}" for n, d in v["max_diff_over_range_of_motion"].items()}, v["failed"])
    write_json(a.out, res)


if __name__ == "__main__":
    main()
