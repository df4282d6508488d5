"""The command lines of ``tuning``: ``cranejax tune`` (gradient-based gain tuning from a TOML
config), ``python -m tuning.evaluate`` (``evaluate_main``) and ``python -m tuning.report``
(``report_main``); the library modules hold no argument parsing.

Registered with the ``cranejax`` command through the ``cranejax.commands``
entry point (``tune = "tuning.cli:add_parser"``), so the simulator never
imports this package.
"""

from __future__ import annotations

import argparse
import os
import shlex

from cranejax.common import cache, jsonio
from cranejax.common.io import check_out_dir

HELP = """Tune the parameters of an adaptive output-feedback law ([controller] law: the paper's "proposed"
(default), or "swing_feedback", "enhanced_coupling", "scheduled", "friction_swing") by gradients through batched
closed-loop simulations (cranejax.simulate), as configured in a TOML file: scenario distribution
(true mass range, targets, initial swings, knocks, friction, sensors), simulation settings (horizon,
5 ms sampled or continuous control), cost weights and aggregation (mean / CVaR / worst), free and
frozen parameters (gains, k_swing, lam, schedule, f_c, eps, k_i, i_limit) with bounds, optimiser (Adam by default,
clipping, schedule), iterations, batch size, seed, an optional horizon curriculum and a held-out
evaluation.

Writes to --out: config.toml and config.json, history.jsonl (one JSON line per iteration),
checkpoint.npz (resume state, rewritten atomically every iteration), best_gains.json (a controller
file: law, estimator, filter options and parameters, replayed by plain `cranejax simulate --gains`),
final_gains.json, result.json (with the exact `cranejax simulate` command to replay the best
controller) and, if [evaluation] n > 0, evaluation.json / evaluation.md (paper gains vs LQR vs
tuned on held-out scenarios).

A killed run continues where it stopped with --resume (no finished iteration is lost; the
result equals an uninterrupted run's). See configs/tune_exp1.toml and docs/tuning.md.

examples:
  cranejax tune --config configs/tune_exp1.toml --out out/tune_exp1
  cranejax tune --out out/tune_exp1 --resume          # continue after a kill
  cranejax simulate --gains out/tune_exp1/best_gains.json --out out/check"""


def add_parser(sub) -> None:
    p = sub.add_parser("tune", help="tune an adaptive law's gains and parameters by gradient descent (TOML config)",
                       description=HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--config", metavar="FILE.toml",
                   help="tuning configuration (required unless --resume finds one in --out)")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (created if missing)")
    p.add_argument("--resume", action="store_true",
                   help="continue the run in --out from its last checkpoint (the config, if given, must match; "
                        "only run.iterations and run.progress may change)")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    from cranejax.cli import scale

    scale.add_args(p)
    p.set_defaults(func=run, resume_hint=resume_hint)


def resume_hint(args) -> str | None:
    """The command that continues an interrupted run (None before its folder holds one)."""
    if os.path.isfile(os.path.join(args.out, "config.json")):
        return f"cranejax tune --out {shlex.quote(args.out)} --resume"
    return None


def tuner_process() -> str:
    import jax

    return f"{jax.process_index()} of {jax.process_count()}"


def _usage(msg):
    from cranejax.cli import UsageError

    return UsageError(msg)


def load_run_config(args):
    """(resolved config, config text) for the arguments; raises UsageError."""
    from . import config as cfgmod

    if args.config is None:
        stored = os.path.join(args.out, "config.json")
        if not (args.resume and os.path.isfile(stored)):
            raise _usage("--config is required (or --resume with an --out that holds a run)")
        try:
            return jsonio.load(stored), None
        except (OSError, ValueError) as exc:
            raise _usage(f"--resume: {stored} cannot be read ({exc}); give --config") from None
    try:
        return cfgmod.load(args.config)
    except cfgmod.ConfigError as exc:
        raise _usage(str(exc)) from None


def run(args, on_iteration=None) -> int:
    """``cranejax tune`` for parsed ``args``; ``on_iteration``: passed to ``Tuner``."""
    check_out_dir(args.out)
    cfg, text = load_run_config(args)
    from cranejax.common.devices import agree

    from . import distributed
    from .optimize import RunDirError, Tuner

    out = distributed.process_out(args.out, args.resume)  # processes other than 0 write a scratch copy
    try:
        tuner = agree(lambda: Tuner(cfg, out, config_text=text, resume=args.resume,
                                    progress=False if args.no_progress or out != args.out else None,
                                    on_iteration=on_iteration), "tuning setup")
    except (RunDirError, ValueError) as exc:
        distributed.release(args.out, out)
        raise _usage(str(exc)) from None
    except (KeyError, TypeError) as exc:
        if text is not None:  # from a checked --config: a bug
            raise
        raise _usage(f"--resume: {os.path.join(args.out, 'config.json')} is not a run config of this version "
                     f"({type(exc).__name__}: {exc}); give --config") from None
    try:
        result = tuner.run()  # Ctrl-C: cranejax.cli.main prints resume_hint(args), exit 130
    finally:
        distributed.release(args.out, out)
    if out != args.out:
        print(f"process {tuner_process()}: done; process 0 writes the results")
        return 0
    best = result["best_cost"]
    print(f"best cost {best:.6g} at iteration {result['best_iteration']} (final {result['final_cost']}); "
          f"{result['skipped']} skipped step(s)" if best is not None else "no finite cost was reached")
    print(f"best gains: {result['best_gains']}")
    if "evaluation" in result:
        for label, r in result["evaluation"].items():
            print(f"held-out {label}: objective {r['objective']:.4g}, failed {r['failed']}, "
                  f"residual swing < 0.5° in {100 * r['share_residual_below_0.5deg']:.1f} %")
    print(f"replay: {result['simulate_command']} --out {os.path.join(args.out, 'simulate')}")
    return 0


def evaluate_main(argv=None) -> int:
    """``python -m tuning.evaluate``: the held-out results tool (see ``--help``; ``tuning.evaluate``)."""
    from cranejax import load_controller
    from cranejax.common.config import ConfigError

    from . import config as cfgmod
    from . import evaluate

    p = argparse.ArgumentParser(
        prog="python -m tuning.evaluate",
        description="Held-out results: simulate the paper's gains, the LQR and each controller file on held-out "
                    "moves of a tuning config's distribution ([scenarios], [simulation], [evaluation]; the seed is "
                    "never the training seed) and write results.json, results.md, swing_envelope.png and "
                    "light_heavy_timeseries.png to --out.")
    p.add_argument("--config", required=True, help="a cranejax tune config (TOML): the distribution and time settings")
    p.add_argument("--controller", action="append", default=[], metavar="LABEL=FILE",
                   help="a controller file (self-describing, or an old gains JSON = the paper's law); repeatable")
    p.add_argument("--n", type=int, default=256, help="held-out moves (default 256)")
    p.add_argument("--seed", type=int, default=None, help="held-out seed (default: the config's evaluation.seed)")
    p.add_argument("--duration", type=float, default=None, help="s (default: the config's evaluation.duration)")
    p.add_argument("--no-baselines", action="store_true", help="leave out the paper's gains and the LQR")
    p.add_argument("--envelope", choices=("config", "hard"), default="config",
                   help="held-out moves from the config's [scenarios] (default) or the harder envelope HARD_ENVELOPE "
                        f"(friction 0.5–1.5×, Table II sensors + noise, a one-period delay, m_t/J ±20 %%, cargo 0.3–4 kg; "
                        f"seed {evaluate.HARD_SEED})")
    p.add_argument("--plant", metavar="FILE",
                   help="judge on this plant file's crane instead of the config's [plant] (masses, friction, sensors; "
                        "the times stay the config's); the baselines are designed on the config's plant, as a user "
                        "would have them (e.g. the true crane of configs/fit_example); [scenarios] plant_from_fit is not drawn")
    p.add_argument("--out", required=True, help="output folder (files in it are replaced)")
    a = p.parse_args(argv)
    try:
        cache.start(p.prog)
        cfg, _ = cfgmod.load(a.config)
        if a.n < 1:
            raise ConfigError(f"--n: must be ≥ 1, got {a.n}")
        if a.duration is not None:
            cfg["evaluation"]["duration"] = a.duration
        ctrls = {} if a.no_baselines else evaluate.baseline_controllers(cfg)
        for item in a.controller:
            label, sep, path = item.partition("=")
            if not sep or not label or not path:
                raise ConfigError(f"--controller: expected LABEL=FILE, got {item!r}")
            ctrls[label] = load_controller(path)
        if not ctrls:
            raise ConfigError("--controller: nothing to evaluate (give one, or drop --no-baselines)")
        cfgmod.check_heldout_duration(cfg["evaluation"]["duration"],
                                      "--duration" if a.duration is not None else "evaluation.duration")
        if a.plant is not None:  # after the baselines: they know only the config's plant
            from cranejax.plant.description import load_plant

            cfg["plant"] = load_plant(a.plant, "--plant").to_dict()
            cfg["scenarios"]["plant_from_fit"] = None  # the crane judged is that file's, not drawn from a fit
        dist, seed, scen = evaluate.heldout_moves(cfg, a.n, a.seed, a.envelope)
    except (ValueError, OSError) as exc:  # ConfigError is a ValueError
        p.error(str(exc))
    setup = {"config": a.config, "plant": a.plant, "n": a.n, "seed": seed, "envelope": a.envelope,
             "training_seed": cfg["run"]["seed"], "duration_s": cfg["evaluation"]["duration"],
             "distribution": dist.to_dict(), "controllers": a.controller}
    print(evaluate.write_results(a.out, cfg, ctrls, scen, setup))
    return 0


def report_main(argv=None) -> int:
    """``python -m tuning.report``: the held-out report of finished runs (``tuning.report``)."""
    from . import report

    p = argparse.ArgumentParser(prog="python -m tuning.report", description=report.__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--run", action="append", required=True, metavar="LABEL=DIR", help="a finished run (repeatable)")
    p.add_argument("--n", type=int, default=0, help="held-out scenarios (default: the first run's [evaluation] n)")
    p.add_argument("--out", required=True, help="output folder")
    a = p.parse_args(argv)
    runs = dict(item.partition("=")[::2] for item in a.run)
    try:
        cache.start(p.prog)
        table = report.write_report(runs, a.out, a.n)
    except ValueError as exc:
        p.error(str(exc))
    print(table)
    return 0
