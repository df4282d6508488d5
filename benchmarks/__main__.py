"""Command line: ``python -m benchmarks [--quick] [--only IMPL ...] --out DIR``."""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys

from .harness import QUICK, Settings, run
from .registry import REGISTRY


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__)
    ap.add_argument("--out", required=True, help="output folder for bench.json, throughput.png")
    ap.add_argument("--quick", action="store_true", help="tiny sizes, short runs (< 1 min)")
    ap.add_argument("--only", nargs="+", choices=sorted(REGISTRY), help="run these impls only")
    ap.add_argument("--batches", nargs="+", type=int, help="override the batch sizes")
    ap.add_argument("--no-mujoco-check", action="store_true", help="skip the model check")
    ap.add_argument("--devices", type=int, metavar="N", help="JAX CPU devices (default: one per usable core, "
                    "or what XLA_FLAGS sets; see docs/running-bigger.md)")
    a = ap.parse_args(argv)
    if a.devices is not None and a.devices < 1:
        ap.error(f"--devices must be >= 1, got {a.devices}")
    if a.quick and "jax" not in sys.modules and "XLA_FLAGS" not in os.environ:
        # --quick is a smoke run: cut XLA compile time ~3x; its timings are not meaningful
        os.environ["XLA_FLAGS"] = "--xla_backend_optimization_level=0"
    import cranejax

    n = cranejax.use_all_cores(a.devices)  # before JAX starts
    os.environ["JAX_NUM_CPU_DEVICES"] = str(n)  # the same in the harness's spawned case processes
    s = QUICK if a.quick else Settings()
    s = dataclasses.replace(s, impls=tuple(a.only) if a.only else None,
                            batches=tuple(a.batches) if a.batches else s.batches,
                            mujoco_check=not a.no_mujoco_check)
    run(a.out, s)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
