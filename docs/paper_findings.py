"""Regenerate the figures and the table of docs/paper-findings.md and docs/findings/.

    python docs/paper_findings.py [--out docs/findings]

Runs ``cranejax simulate --controller both`` (the paper's gains; LQR designed
on the nominal plant) for Exp. 1, 2, 3a, 3b × {5 ms sampled, continuous} ×
{frictionless, the paper's friction}, plus Exp. 1 with friction and the
paper's friction feed-forward, Exp. 1–3 with the paper's friction under the
robust friction law (``docs/tuning/robust/friction_swing.json``, runs
``*_sampled_fric_robust``) and with its dither (``friction_swing_dither.json``,
runs ``*_sampled_fric_dither``; ``friction_swing_dither_nominal.json``, runs
``*_sampled_fric_dither_nominal``), and writes each run's folder (CSV, JSON, PNG)
and ``table.md`` summarising metrics.json.  ``--only RUN ...`` re-runs only
those runs and takes the other rows from their metrics.json.
"""

from __future__ import annotations

import argparse
import math
import os

from cranejax.cli import main as cli
from cranejax.common import jsonio


def variants():
    for exp in ("1", "2", "3a", "3b"):
        for mode in ("sampled", "continuous"):
            for fric in ("nofric", "fric"):
                args = ["--experiment", exp]
                if mode == "continuous":
                    args.append("--continuous")
                if fric == "fric":
                    args.append("--friction")
                yield f"exp{exp}_{mode}_{fric}", args
    yield "exp1_sampled_fric_ff", ["--experiment", "1", "--friction", "--friction-feedforward"]
    # the files as paths relative to the working directory (the repository root), so that the
    # metrics.json written record no machine's paths
    here = os.path.relpath(os.path.dirname(os.path.abspath(__file__)))
    # hand-damped gains (φ and k_v1 raised; see docs/paper-findings.md) on the frictionless plant, 60 s
    yield "exp1_sampled_nofric_damped", ["--experiment", "1", "--duration", "60",
                                         "--gains", os.path.join(here, "damped_gains.json")]
    # the friction law (swing feedback + Coulomb compensation + clamped integral; docs/friction_laws.md)
    # with the paper's friction, 30 s sampled
    robust = os.path.join(here, "tuning", "robust", "friction_swing.json")
    for exp in ("1", "2", "3a", "3b"):
        yield f"exp{exp}_sampled_fric_robust", ["--experiment", exp, "--friction", "--gains", robust]
    # the same law with its stiction-breaking dither on the trolley (docs/friction_laws.md)
    dither = os.path.join(here, "tuning", "robust", "friction_swing_dither.json")
    for exp in ("1", "2", "3a", "3b"):
        yield f"exp{exp}_sampled_fric_dither", ["--experiment", exp, "--friction", "--gains", dither]
    # the dither file's search on both envelopes (friction_swing_dither_nominal.json: also ≥ 98 % frictionless)
    both = os.path.join(here, "tuning", "robust", "friction_swing_dither_nominal.json")
    for exp in ("1", "2", "3a", "3b"):
        yield f"exp{exp}_sampled_fric_dither_nominal", ["--experiment", exp, "--friction", "--gains", both]
    yield "exp2_sampled_nofric_damped_integral", ["--experiment", "2", "--duration", "60", "--estimator", "integral",
                                                  "--gains", os.path.join(here, "damped_gains_integral.json")]


def _fmt(v, digits=3):
    """— for not available (null: a failed run's final and settling values), ∞ for never settled."""
    if v is None:
        return "—"
    if math.isinf(v):
        return "∞"
    return f"{v:.{digits}g}"


def row(name, ctrl, m):
    fe = m["final_error"]
    flags = m["flags"]
    status = f"fails at {flags['fail_time_s']:.2f} s" if flags["failed"] else "ok"
    st = m["settling_time_s"]
    return (f"| {name} | {ctrl} | {status} | {_fmt(fe['theta_s_deg'])} | {_fmt(fe['x_m'])} | {_fmt(fe['l_m'])} | "
            f"{_fmt(m['peak_swing_deg'])} | {_fmt(m['residual_swing_after_5s_deg'])} | {_fmt(st['l'])} | "
            f"{_fmt(st['swing'])} | {_fmt(m['final_m_hat_kg'])} |")


def _controllers(m):
    """(label, metrics) of each controller of a metrics.json (one run of a controller file: flat)."""
    if "final_error" in m:
        return [("proposed", m)]
    return [(c, m[c]) for c in ("proposed", "lqr") if c in m]


#: Suffixes of the runs of one controller file (its law fixed by the file).
FILE_RUNS = ("_robust", "_dither", "_dither_nominal")


def _label(name, ctrl):
    """The table's law column: the controller file's law for the robust runs."""
    if ctrl == "proposed" and name.endswith("_dither_nominal"):
        return "friction_swing + dither (both envelopes)"
    if ctrl == "proposed" and name.endswith("_dither"):
        return "friction_swing + dither"
    return "friction_swing" if ctrl == "proposed" and name.endswith("_robust") else ctrl


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", default="docs/findings")
    ap.add_argument("--only", nargs="+", metavar="RUN", default=None,
                    help="re-run only these runs; the table takes the others from their metrics.json in --out")
    args = ap.parse_args(argv)
    lines = ["| run | law | status | final e_θs (°) | final e_x (m) | final e_l (m) | peak swing (°) | "
             "swing after 5 s (°) | l settles (s) | swing settles (s) | final m̂c (kg) |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for name, extra in variants():
        out = os.path.join(args.out, name)
        if args.only is not None and name not in args.only:
            m = jsonio.load(os.path.join(out, "metrics.json"))
            lines += [row(name, _label(name, ctrl), mc) for ctrl, mc in _controllers(m)]
            continue
        both = [] if name.endswith(FILE_RUNS) else ["--controller", "both"]  # a controller file fixes its law
        rc = cli(["simulate", *both, "--out", out] + extra)
        if rc != 0:
            raise SystemExit(f"{name}: cranejax simulate exited {rc}")
        m = jsonio.load(os.path.join(out, "metrics.json"))
        lines += [row(name, _label(name, ctrl), mc) for ctrl, mc in _controllers(m)]
        drop = ["trajectory.csv", "trajectory_lqr.csv"] + ([] if name.startswith("exp1_") else ["cargo_path_3d.png"])
        for f in drop:  # keep the repository small
            if os.path.exists(os.path.join(out, f)):
                os.remove(os.path.join(out, f))
    with open(os.path.join(args.out, "table.md"), "w") as fh:
        fh.write("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
