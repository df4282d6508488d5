"""Held-out report of finished tuning runs: table (JSON + markdown) and figures.

    python -m tuning.report --run "tuned (paper estimator)=out/tune_exp1" \
        --run "tuned (integral estimator)=out/tune_exp1_integral" --out docs/tuning

For the first run's config: draws the held-out batch ([evaluation] n, seed;
never the training seed), simulates the paper's gains, the LQR and every
run's best gains over [evaluation] duration, and writes

  heldout.json, heldout.md      the comparison table (``tuning.evaluate``)
  heldout_timeseries.png        one held-out scenario, every controller
  heldout_residual_cdf.png      residual swing after 10 s: distribution
  heldout_residual_vs_mass.png  residual swing against the true mass (tuned runs)
  training_curves.png           training objective per iteration of each run
"""

from __future__ import annotations

import argparse
import os
import sys

import numpy as np

import cranejax
from cranejax.common import jsonio

from . import config as cfgmod
from .evaluate import baseline_controllers, evaluate_controllers, heldout_batch, markdown_table
from .figures import (
    heldout_timeseries_figure,
    residual_cdf_figure,
    residual_vs_mass_figure,
    training_curves_figure,
)


def _load_run(path):
    cfg = jsonio.load(os.path.join(path, "config.json"))
    return cfg, cranejax.load_controller(os.path.join(path, "best_gains.json"))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--run", action="append", required=True, metavar="LABEL=DIR", help="a finished run (repeatable)")
    p.add_argument("--n", type=int, default=0, help="held-out scenarios (default: the first run's [evaluation] n)")
    p.add_argument("--out", required=True, help="output folder")
    a = p.parse_args(argv)
    import matplotlib

    matplotlib.use("Agg")

    runs = {}
    for item in a.run:
        label, _, path = item.partition("=")
        runs[label] = (path,) + _load_run(path)
    cfg0 = next(iter(runs.values()))[1]
    try:
        cfgmod.check_heldout_duration(cfg0["evaluation"]["duration"], f"{runs[next(iter(runs))][0]}: evaluation.duration")
    except ValueError as exc:
        p.error(str(exc))
    if a.n:
        cfg0["evaluation"]["n"] = a.n
    scen = heldout_batch(cfg0)
    ctrls = baseline_controllers(cfg0)
    for label, (_, cfg, ctrl) in runs.items():
        ctrls[label] = ctrl
    res, trajs = evaluate_controllers(cfg0, ctrls, scenarios=scen, return_trajectories=True)
    os.makedirs(a.out, exist_ok=True)
    info = {
        "n": int(np.shape(scen.q0)[0]),
        "seed": cfg0["evaluation"]["seed"],
        "duration_s": cfg0["evaluation"]["duration"],
        "distribution": cfgmod.scenario_distribution(cfg0).to_dict(),
        "runs": {
            k: {"dir": v[0], "controller": v[1]["controller"], "gains": cranejax.controller_to_dict(v[2])}
            for k, v in runs.items()
        },
    }
    jsonio.write(os.path.join(a.out, "heldout.json"), {"setup": info, "results": res}, default=str)
    with open(os.path.join(a.out, "heldout.md"), "w") as fh:
        fh.write(markdown_table(res))
    print(markdown_table(res))

    heldout_timeseries_figure(trajs, scen, os.path.join(a.out, "heldout_timeseries.png"))
    residual_cdf_figure(trajs, os.path.join(a.out, "heldout_residual_cdf.png"))
    residual_vs_mass_figure({k: trajs[k] for k in runs}, scen, os.path.join(a.out, "heldout_residual_vs_mass.png"))
    training_curves_figure({label: os.path.join(path, "history.jsonl") for label, (path, _, _) in runs.items()},
                           os.path.join(a.out, "training_curves.png"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
