"""The main job: the paper's Experiment 1 and a short tuning run.

    python -m tuning.main_job --out out/main [--law swing_feedback]

1. ``cranejax simulate --experiment 1 --controller both`` with the paper's
   gains (frictionless plant, 5 ms zero-order hold) → ``OUT/exp1_paper/``;
2. a short ``cranejax tune`` run of the law ``--law`` (default the paper's,
   "proposed"; any tunable ``cranejax.LAWS`` name; Exp. 1 task, true mass
   0.5–3 kg, initial swings up to 15°; small batch and horizon so it takes
   minutes) → ``OUT/tune/`` (its config is written to ``OUT/tune_config.toml``);
3. Exp. 1 again with the tuned controller file (plain ``cranejax simulate
   --gains``: the file fixes the law and its options) → ``OUT/exp1_tuned/``;
4. ``OUT/summary.md`` and ``OUT/summary.json`` comparing the runs.

Everything goes through the ``cranejax`` command line.  Running it again on
the same ``--out`` resumes the tuning run instead of starting over.
"""

from __future__ import annotations

import math
import argparse
import os
import sys

from cranejax.common import jsonio

QUICK_TUNE = """\
# Written by python -m tuning.main_job: a short version of configs/tune_exp1.toml.
# Start gains: the default "sane" point (tuning.config.SANE_GAINS); the law's other parameters start at 0.
[run]
seed = 0
iterations = 25
progress = true

[scenarios]
batch_size = 8
m_c = { uniform = [0.5, 3.0] }
start_theta1_deg = { uniform = [-15.0, 15.0] }
start_theta2_deg = { uniform = [-15.0, 15.0] }

[simulation]
duration = 6.0
record_every = 0.05

[gains]
frozen = ["kl"]

[gains.upper]
kp = [2000.0, 2000.0, 5000.0]
kv1 = [5000.0, 5000.0, 20000.0]

[cost]
settle_time = 4.0

[evaluation]
n = 16
seed = 1000003
duration = 20.0
settle_time = 10.0
"""


def _cli(args) -> None:
    from cranejax.cli import main as cli

    print("$ cranejax " + " ".join(args), flush=True)
    rc = cli(args)
    if rc != 0:
        raise SystemExit(f"cranejax {args[0]} exited with {rc}")


def _load(path):
    return jsonio.load(path)


def _row(label, m):
    fe = m["final_error"]
    status = f"fails at {m['flags']['fail_time_s']:.2f} s" if m["flags"]["failed"] else "ok"
    f = lambda v: "—" if v is None else "∞" if math.isinf(v) else f"{v:.3g}"  # —: not available (failed run)
    return (f"| {label} | {status} | {f(fe['theta_s_deg'])} | {f(fe['x_m'])} | {f(fe['l_m'])} | "
            f"{f(m['peak_swing_deg'])} | {f(m['residual_swing_after_5s_deg'])} | {f(m['final_m_hat_kg'])} |")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tuning.main_job", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default="out/main", help="output folder (default out/main)")
    ap.add_argument("--law", default="proposed", help="the law to tune (default proposed: the paper's; or "
                    "swing_feedback, enhanced_coupling, scheduled)")
    args = ap.parse_args(argv)
    out = args.out
    os.makedirs(out, exist_ok=True)

    _cli(["simulate", "--experiment", "1", "--controller", "both", "--out", os.path.join(out, "exp1_paper")])

    cfg_path = os.path.join(out, "tune_config.toml")
    with open(cfg_path, "w") as fh:
        fh.write(QUICK_TUNE + f'\n[controller]\nlaw = "{args.law}"\n')
    tune_dir = os.path.join(out, "tune")
    resume = ["--resume"] if os.path.exists(os.path.join(tune_dir, "checkpoint.npz")) else []
    _cli(["tune", "--config", cfg_path, "--out", tune_dir] + resume)
    gains = os.path.join(tune_dir, "best_gains.json")

    _cli(["simulate", "--experiment", "1", "--gains", gains, "--out", os.path.join(out, "exp1_tuned")])

    paper = _load(os.path.join(out, "exp1_paper", "metrics.json"))
    tuned = _load(os.path.join(out, "exp1_tuned", "metrics.json"))
    result = _load(os.path.join(tune_dir, "result.json"))
    lines = [
        "# cranejax main job", "",
        "Exp. 1 (θs 0→45°, x 0→0.5 m, l 0.3→0.5 m, m_c = 1 kg), frictionless plant, 5 ms zero-order hold, 30 s.", "",
        "| run | outcome | final e_θs (°) | final e_x (m) | final e_l (m) | peak swing (°) | swing after 5 s (°) | final m̂c (kg) |",
        "|---|---|---|---|---|---|---|---|",
        _row("proposed law, paper gains", paper["proposed"]),
        _row("LQR (nominal 1 kg)", paper["lqr"]),
        _row(f"{args.law} law, tuned", tuned),
        "",
        f"Tuning: {result.get('iterations_done', '?')} iterations, best training cost "
        f"{result.get('best_cost')} at iteration {result.get('best_iteration')}; best controller in `tune/best_gains.json`.",
    ]
    if "evaluation" in result:
        lines += ["", "Held-out scenarios (not used in tuning):", "",
                  "| gains | objective | failed | residual swing < 0.5° after 10 s |", "|---|---|---|---|"]
        for label, r in result["evaluation"].items():
            lines.append(f"| {label} | {r['objective']:.4g} | {r['failed']} | {100 * r['share_residual_below_0.5deg']:.0f} % |")
    lines += ["", "Figures: `exp1_paper/time_series.png`, `exp1_paper/cargo_path_3d.png`, `exp1_tuned/time_series.png`."]
    text = "\n".join(lines) + "\n"
    with open(os.path.join(out, "summary.md"), "w") as fh:
        fh.write(text)
    jsonio.write(os.path.join(out, "summary.json"), {"exp1_paper": paper, "exp1_tuned": tuned, "tuning": result})
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
