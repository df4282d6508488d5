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

(``write_report``; the command line is ``tuning.cli.report_main``.)
"""

from __future__ import annotations

import os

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


def write_report(runs: dict, out_dir, n: int = 0) -> str:
    """Write the report of ``runs`` ({label: run folder}) to ``out_dir`` (``n`` held-out
    scenarios, 0: the first run's [evaluation] n) and return its table.  Raises
    ``ValueError`` before writing anything when the first run's evaluation is too short."""
    import matplotlib

    matplotlib.use("Agg")

    runs = {label: (path,) + _load_run(path) for label, path in runs.items()}
    path0, cfg0, _ = next(iter(runs.values()))
    cfgmod.check_heldout_duration(cfg0["evaluation"]["duration"], f"{path0}: evaluation.duration")
    if n:
        cfg0["evaluation"]["n"] = n
    scen = heldout_batch(cfg0)
    ctrls = baseline_controllers(cfg0)
    for label, (_, cfg, ctrl) in runs.items():
        ctrls[label] = ctrl
    res, trajs = evaluate_controllers(cfg0, ctrls, scenarios=scen, return_trajectories=True)
    os.makedirs(out_dir, exist_ok=True)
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
    jsonio.write(os.path.join(out_dir, "heldout.json"), {"setup": info, "results": res}, default=str)
    table = markdown_table(res)
    with open(os.path.join(out_dir, "heldout.md"), "w") as fh:
        fh.write(table)

    draw_heldout_figures(trajs, scen, list(runs), out_dir)
    training_curves_figure({label: os.path.join(path, "history.jsonl") for label, (path, _, _) in runs.items()},
                           os.path.join(out_dir, "training_curves.png"))
    return table


def draw_heldout_figures(trajs: dict, scen, tuned: list, out_dir) -> None:
    """The report's three held-out figures in ``out_dir`` from ``trajs`` ({label: batched
    trajectory} on the held-out batch ``scen``): one scenario's time series and the residual
    swing's distribution for every controller, the residual swing against the mass for the
    labels in ``tuned``."""
    heldout_timeseries_figure(trajs, scen, os.path.join(out_dir, "heldout_timeseries.png"))
    residual_cdf_figure(trajs, os.path.join(out_dir, "heldout_residual_cdf.png"))
    residual_vs_mass_figure({k: trajs[k] for k in tuned}, scen, os.path.join(out_dir, "heldout_residual_vs_mass.png"))


if __name__ == "__main__":  # python -m tuning.report: the command line lives in tuning.cli
    import sys

    from tuning.cli import report_main

    sys.exit(report_main())
