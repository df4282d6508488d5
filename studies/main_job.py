"""The main job: the paper's law and a swing-aware law tuned side by side
on one task, then compared with the paper's gains and the LQR on held-out moves.

    python -m studies.main_job --out out/main

1. two short ``cranejax tune`` runs on the same task and training batch
   (moves near Exp. 1, true mass 0.5–3 kg, initial swings up to 15°, Table II
   quantisation, integral mass estimator): the paper's law ("proposed") →
   ``OUT/tune_proposed/`` and the swing-feedback law, which adds the measured
   swing angles (τs += k_swing[0]·θ2, Fx += k_swing[1]·θ1) →
   ``OUT/tune_swing_feedback/`` (configs in ``OUT/tune_*.toml``);
2. ``python -m tuning.evaluate`` on held-out moves never used in tuning: the
   paper's gains, the LQR and both tuned controllers → ``OUT/heldout/``
   (``results.md``, ``swing_envelope.png``: the swing of every move over time,
   one panel per controller);
3. the same held-out moves with the paper's identified friction in the plant
   (``OUT/heldout_friction/``): the tuned swing-feedback law, tuned without
   friction, beside the shipped ``friction_swing`` controller file
   (``docs/tuning/robust/friction_swing.json``: Coulomb compensation and a
   clamped integral on top of the swing feedback, found under friction), so
   the summary shows what a frictionless tuning leaves undone on a real rig;
4. ``OUT/summary.md`` and ``OUT/summary.json``.

Everything goes through the command lines.  The two tuning runs go side by
side, each in its own ``python -m cranejax tune`` process with its output in
``OUT/tune_*/log.txt``: most of a short run is the compilation of its
gradient, and the two compilations then share the machine's cores instead of
waiting for each other (on 2 cores this takes about 25 s off the job).
Running it again on the same ``--out`` resumes the tuning runs instead of
starting over.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys

from cranejax.common import cache, jsonio

#: The task and settings shared by both tuning runs: a short version of
#: configs/tune_exp1_swing.toml (same distribution and start gains, 8 moves,
#: 6 s horizon, 20 iterations), so that the two laws differ only in the law.
QUICK_TUNE = """\
# Written by python -m studies.main_job: a short version of configs/tune_exp1_swing.toml.
[run]
seed = 0
iterations = {iterations}
progress = false

[scenarios]
batch_size = 8
m_c = {{ uniform = [0.5, 3.0] }}
start_theta1_deg = {{ uniform = [-15.0, 15.0] }}
start_theta2_deg = {{ uniform = [-15.0, 15.0] }}
start_l = {{ uniform = [0.3, 0.4] }}
target_theta_s_deg = {{ uniform = [30.0, 60.0] }}
target_x = {{ uniform = [0.4, 0.6] }}
target_l = {{ uniform = [0.45, 0.55] }}
quantization = 1.0
friction = {friction}

[simulation]
duration = 6.0
record_every = 0.05

[controller]
law = "{law}"
estimator = "integral"
filter_init = "plant"
mcp0 = 1.75

[controller.gains]
kp = [35.0, 86.0, 400.0]
kv1 = [200.0, 300.0, 1000.0]
kv2 = [5.0, 5.0, 5.0]
phi = [25.0, 40.0, 30.0]
mv = [0.1, 0.1, 0.1]
km1 = 1.12
km2 = 20.0
{params}
[gains]
frozen = ["kl", "km1"]
transform = "exp"
floor = 1e-4

[gains.upper]
kp = [2000.0, 2000.0, 5000.0]
kv1 = [5000.0, 5000.0, 20000.0]

[cost]
settle_time = 4.0
u_limit = [60.0, 60.0, 80.0]

[cost.weights]
swing_residual = 10000.0
final_error = 100.0
mass_error = 1.0

[optimizer]
learning_rate = 0.05
clip_norm = 1.0

[evaluation]
n = 0
seed = 1000003
duration = 20.0
settle_time = 10.0
"""

#: (law, label in the tables, start of its extra parameters)
LAWS = (
    ("proposed", "paper's law, tuned", ""),
    ("swing_feedback", "swing feedback, tuned", "\n[controller.params]\nk_swing = [50.0, 50.0]\n"),
)


def task_config(law: str, params: str = "", iterations: int = 20, friction: bool = False) -> str:
    """``QUICK_TUNE`` for ``law`` (its extra ``[controller.params]`` text
    ``params``), with the paper's friction in every move when ``friction``."""
    return QUICK_TUNE.format(iterations=iterations, law=law, params=params, friction=str(friction).lower())


#: The shipped law for a plant with friction (docs/friction_laws.md), judged in stage 3.
FRICTION_LAW = ("friction_swing (shipped)",
                os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                             "docs", "tuning", "robust", "friction_swing.json"))
#: The frictionless-tuned law judged beside it under friction (a label of ``LAWS``).
FRICTION_BESIDE = "swing feedback, tuned"


def _tail(path, n=3) -> str:
    with open(path, errors="replace") as fh:
        return "".join(fh.readlines()[-n:])


def _tune_side_by_side(runs) -> None:
    """Run ``cranejax tune ARGS`` for each ``(args, log_path)`` of ``runs`` at
    once, each in its own process writing to ``log_path``; wait for all, print
    the end of each log, and stop (naming the log) if one failed."""
    procs = []
    for args, log in runs:
        print("$ cranejax " + " ".join(args) + f"   (output: {log})", flush=True)
        with open(log, "w") as fh:
            procs.append(subprocess.Popen([sys.executable, "-m", "cranejax", *args], stdout=fh,
                                          stderr=subprocess.STDOUT))
    codes = [p.wait() for p in procs]
    for (args, log), rc in zip(runs, codes):
        print(f"[{args[2]}]\n" + _tail(log), end="", flush=True)
        if rc != 0:
            raise SystemExit(f"cranejax tune exited with {rc}: see {log}")


def _pct(r):
    return f"{100 * r['residual_swing_10s_deg']['share_below_0.5deg']:.0f} %"


def summary_lines(heldout: dict, n: int, duration: float, tuning: dict, friction: dict | None = None) -> list[str]:
    """The summary's markdown: the held-out table, the best controller, the
    same moves with friction (``friction``: its ``results.json``), the files."""
    res = heldout["results"]
    runs = "; ".join(f"{label}: best training cost {r['best_cost']:.4g} after {r['iterations_done']} iterations"
                     for label, r in tuning.items())
    lines = ["# cranejax main job", "",
             (f"Two laws tuned by gradients through batched rollouts on the same 8 training moves ({runs}), "
             "then judged beside the paper's gains and the LQR baseline."), "",
             f"## Held-out moves ({n} moves never used in tuning, {duration:g} s each)", "",
             ("Moves near Exp. 1 (θs 30–60°, x 0.4–0.6 m, l 0.3–0.4 → 0.45–0.55 m), true mass 0.5–3 kg, "
             "initial swings up to ±15°, sensors quantised at the paper's resolutions."), "",
             "| controller | failed | moves whose swing is below 0.5° after 10 s |", "|---|---|---|"]
    for label, r in res.items():
        lines.append(f"| {label} | {r['failed']} of {r['n']} | {_pct(r)} |")
    best = max(res, key=lambda k: res[k]["residual_swing_10s_deg"]["share_below_0.5deg"])
    lines += ["", (f"Best here: **{best}**. The paper's law never reads the swing angles, so no gains can damp "
              "the swing of every mass quickly; the swing-aware law reads them (still no velocity).")]
    if friction is not None:
        lines += friction_lines(friction)
    lines += ["", ("Figures: `heldout/swing_envelope.png` (swing of every held-out move over time, one panel per "
              "controller)" + (", the same under friction in `heldout_friction/`" if friction is not None else "")
              + "; full tables `heldout*/results.md`; tuned controllers `tune_*/best_gains.json` "
              "(replay: `cranejax simulate --gains FILE`, with `--friction` for the paper's friction).")]
    return lines


def friction_lines(friction: dict) -> list[str]:
    """The summary's section on the same held-out moves with the paper's friction."""
    res = friction["results"]
    tol = next(iter(res.values()))["share_within_tolerance"]["tolerance"]
    lines = ["", "## The same moves with the paper's friction", "",
             ("The plant now has the Coulomb and viscous friction the paper identified on its rig. A law tuned "
              "without friction stalls short of its target; `friction_swing` adds Coulomb compensation and a "
              "clamped integral of the error to the swing feedback (docs/friction_laws.md); its price is the trolley "
              "force in the last column, more than a real drive of this rig gives."), "",
             (f"| controller | failed | swing below 0.5° after 10 s | worst final abs(e_x) | all three targets within "
              f"{tol['theta_s_deg']:g}°, {1000 * tol['x_m']:g} mm, {1000 * tol['l_m']:g} mm | peak abs(F_x) |"),
             "|---|---|---|---|---|---|"]
    for label, r in res.items():
        lines.append(f"| {label} | {r['failed']} of {r['n']} | {_pct(r)} | "
                     f"{1000 * r['final_error']['x_m']['max_abs']:.1f} mm | "
                     f"{100 * r['share_within_tolerance']['all']:.0f} % | {r['peak_input']['F_x_N']:.0f} N |")
    return lines


def _evaluate(args: list) -> dict:
    """``python -m tuning.evaluate ARGS`` in this process; its ``results.json``."""
    from tuning.cli import evaluate_main

    print("$ python -m tuning.evaluate " + " ".join(args), flush=True)
    if evaluate_main(args) != 0:
        raise SystemExit("tuning.evaluate failed")
    return jsonio.load(os.path.join(args[args.index("--out") + 1], "results.json"))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m studies.main_job", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default="out/main", help="output folder (default out/main)")
    ap.add_argument("--iterations", type=int, default=20, help="Adam iterations per law (default 20)")
    ap.add_argument("--n", type=int, default=32, help="held-out moves (default 32)")
    ap.add_argument("--duration", type=float, default=20.0, help="held-out horizon, s (default 20)")
    args = ap.parse_args(argv)
    cache.start(ap.prog, ap.error)  # the persistent compilation cache, as every command line
    out = args.out
    os.makedirs(out, exist_ok=True)

    tuned, tuning, runs = {}, {}, []
    for law, label, params in LAWS:
        cfg_path = os.path.join(out, f"tune_{law}.toml")
        with open(cfg_path, "w") as fh:
            fh.write(task_config(law, params, args.iterations))
        tune_dir = os.path.join(out, f"tune_{law}")
        resume = ["--resume"] if os.path.exists(os.path.join(tune_dir, "checkpoint.npz")) else []
        os.makedirs(tune_dir, exist_ok=True)
        runs.append((["tune", "--config", cfg_path, "--out", tune_dir] + resume, os.path.join(tune_dir, "log.txt")))
        tuned[label] = os.path.join(tune_dir, "best_gains.json")
    _tune_side_by_side(runs)
    for (law, label, _) in LAWS:
        tuning[label] = jsonio.load(os.path.join(out, f"tune_{law}", "result.json"))

    held = ["--n", str(args.n), "--duration", str(args.duration)]
    heldout = _evaluate(["--config", cfg_path, *held, "--out", os.path.join(out, "heldout")]
                        + [a for label, path in tuned.items() for a in ("--controller", f"{label}={path}")])
    fric_cfg = os.path.join(out, "heldout_friction.toml")
    with open(fric_cfg, "w") as fh:  # the same task and held-out seed, friction on
        fh.write(task_config(LAWS[-1][0], LAWS[-1][2], args.iterations, friction=True))
    friction = _evaluate(["--config", fric_cfg, *held, "--no-baselines", "--out", os.path.join(out, "heldout_friction"),
                          "--controller", f"{FRICTION_BESIDE}={tuned[FRICTION_BESIDE]}",
                          "--controller", "=".join(FRICTION_LAW)])

    text = "\n".join(summary_lines(heldout, args.n, args.duration, tuning, friction)) + "\n"
    with open(os.path.join(out, "summary.md"), "w") as fh:
        fh.write(text)
    jsonio.write(os.path.join(out, "summary.json"), {"tuning": tuning, "heldout": heldout, "heldout_friction": friction})
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
