"""Make the worked example's logs: the true crane (true_plant.toml) under the LQR, set-point moves,
Table II quantisation and noise.

    python configs/fit_example/make_logs.py [--out out/fit_example/logs] [--duration 20] [--seed 100]

Writes run_0.csv, run_1.csv, run_2.csv (cargo 0.7, 1.3, 1.9 kg) and validate_0.csv (1.1 kg), each
``--duration`` s of moves to random targets (4 s each), with trajectory.csv's column names; the noise of log k
is drawn with seed ``--seed`` + k (another ``--seed``: the same moves with another noise draw).
"""

from __future__ import annotations

import argparse
import os

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
CARGO = {"run_0": 0.7, "run_1": 1.3, "run_2": 1.9, "validate_0": 1.1}


def targets(seed: int, n: int):
    rng = np.random.default_rng(seed)
    return [(float(rng.uniform(-0.6, 0.6)), float(rng.uniform(0.2, 0.7)), float(rng.uniform(0.3, 0.7)))
            for _ in range(n)]


def make(out: str, duration: float = 20.0, move_time: float = 4.0, names=None, seed: int = 100) -> list:
    from cranejax.fit import synth
    from cranejax.plant.description import load_plant

    desc = load_plant(os.path.join(HERE, "true_plant.toml"))
    os.makedirs(out, exist_ok=True)
    paths = []
    for k, (name, m_c) in enumerate(CARGO.items()):
        if names is not None and name not in names:
            continue
        plant = desc.params.replace(m_c=m_c)
        log = synth.make_log(plant, targets(k, int(round(duration / move_time))), move_time,
                             resolution=desc.sensor_resolution, noise_std=desc.sensor_noise_std, seed=seed + k,
                             control_period=desc.control_period, dt=desc.dt)
        path = os.path.join(out, f"{name}.csv")
        synth.write_log(path, log)
        paths.append(path)
        print(f"wrote {path} ({len(log['t'])} rows, cargo {m_c} kg)")
    return paths


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default="out/fit_example/logs")
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--move-time", type=float, default=4.0)
    ap.add_argument("--seed", type=int, default=100, help="noise seed of the first log (log k: seed + k)")
    ap.add_argument("--skip-run-2", action="store_true", help="only run_0, run_1, validate_0 (the small problem)")
    a = ap.parse_args()
    make(a.out, a.duration, a.move_time, names=None if not a.skip_run_2 else ("run_0", "run_1", "validate_0"),
         seed=a.seed)
