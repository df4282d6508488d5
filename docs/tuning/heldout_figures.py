"""Redraw the held-out figures of docs/tuning.md from the committed tuned gains.

    python docs/tuning/heldout_figures.py        (from the repository root, about a minute)

The four controllers of ``docs/tuning/heldout.json`` (the paper's gains, the LQR, the paper's law
tuned with the paper's estimator and with the integral one: ``tuned_gains_*.json``, with the
options the runs used) on the held-out batch of ``configs/tune_exp1.toml`` ([evaluation]: 128 moves,
seed 1000003, 30 s), drawn as ``tuning.report`` draws them (failed runs end in a ✕, no legend over data).
Prints each controller's share of moves below 0.5° after 10 s beside the one in heldout.json,
so a drift of the core shows. The training curves need the runs' history.jsonl, which is not
committed, so they are not drawn here.
"""
import os

import cranejax
from cranejax.common import jsonio
from tuning import config as cfgmod
from tuning.evaluate import baseline_controllers, evaluate_controllers, heldout_batch
from tuning.report import draw_heldout_figures

HERE = os.path.dirname(os.path.abspath(__file__))
TUNED = {"tuned (paper estimator)": ("tuned_gains_paper_estimator.json", dict(estimator="paper", mcp0=0.0)),
         "tuned (integral estimator)": ("tuned_gains_integral_estimator.json", dict(estimator="integral", mcp0=1.75))}

if __name__ == "__main__":
    cfg, _ = cfgmod.load(os.path.join(HERE, "..", "..", "configs", "tune_exp1.toml"))
    scen = heldout_batch(cfg)
    ctrls = baseline_controllers(cfg)
    for label, (name, options) in TUNED.items():
        gains = cranejax.Gains.load(os.path.join(HERE, name))
        ctrls[label] = cranejax.build_controller("proposed", gains=gains, filter_init="paper", **options)
    res, trajs = evaluate_controllers(cfg, ctrls, scenarios=scen, return_trajectories=True)
    before = jsonio.load(os.path.join(HERE, "heldout.json"))["results"]
    for label, r in res.items():
        share = lambda x: f"{100 * x['residual_swing_10s_deg']['share_below_0.5deg']:.1f} %"  # noqa: E731
        print(f"{label}: below 0.5° after 10 s {share(r)} (heldout.json: {share(before[label])})")
    draw_heldout_figures(trajs, scen, list(TUNED), HERE)
