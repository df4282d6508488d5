"""``cranejax robustness``: run a robustness study from a TOML config."""

from __future__ import annotations

import argparse
import os
import shlex
import sys

from ..common.io import check_new_file, check_out_dir

HELP = """Run a robustness study: many scenarios (cargo mass, start, target, knocks, sensor
quantisation and noise, actuator saturation, control period, friction, m_t/J mismatch) for one
or more controllers, in batches, with a progress bar. Writes to --out:

  metrics.csv         one row per (controller, scenario): the factor values and the metrics
  summary.json        per controller: success rate under the stated criteria, failures,
                      percentiles of settling times, peak/residual swing, final errors, m̂c error
  swing_envelope.png  swing over time: median and percentile bands per controller
  cdf.png             cumulative distributions of metrics per controller
  heatmap_*.png       a metric over two swept factors
  scenarios.npz/.csv  the scenario set (reload exactly with ScenarioSet.load)
  batches/            finished batches; --resume continues from them after an interruption

A minimal config (see docs/robustness.md for every key; `--list-factors` lists the factors):

  [study]
  name = "mass-x-swing"
  seed = 0
  samples_per_cell = 4              # random draws per grid cell

  [simulation]
  duration = 20.0                   # s

  [controllers.proposed]            # the paper's law; gains = "paper" or a gains JSON file
  type = "proposed"                 # (or any law of cranejax.LAWS; a controller file as gains
                                    # replays its own law and options, no type needed)
  [controllers.lqr]
  type = "lqr"

  [factors]
  m_c = { grid = [0.5, 1.0, 1.5, 2.0] }          # kg
  start_theta1_deg = { grid = [0, 5, 10] }       # deg
  start_theta2_deg = { uniform = [-5, 5] }       # deg, random
  friction = true

examples:
  cranejax robustness --config configs/robustness_quick.toml --out out/quick
  cranejax robustness --config configs/robustness_quick.toml --out out/quick --resume
  cranejax robustness --config my.toml --dry-run
  cranejax robustness --config my.toml --export-scenarios set.json
  cranejax robustness --list-factors"""


def add_parser(sub) -> None:
    p = sub.add_parser("robustness", help="batched robustness study from a TOML config; CSV, JSON and PNG",
                       description=HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--config", metavar="FILE.toml", help="study configuration (TOML)")
    p.add_argument("--out", metavar="DIR", help="output folder (default out/robustness/<study name>)")
    p.add_argument("--resume", action="store_true",
                   help="continue an interrupted study in --out from its last finished batch")
    p.add_argument("--batch-size", type=int, metavar="N",
                   help="scenarios per simulate call (default: run.batch_size of the config, 'auto' = from "
                        "run.max_memory_mb, at most 256)")
    p.add_argument("--scenarios", metavar="FILE", help="run a saved scenario set (.npz or .json) instead of "
                   "the config's [factors]")
    p.add_argument("--dry-run", action="store_true", help="print the scenario count, groups and batches; run nothing")
    p.add_argument("--export-scenarios", metavar="FILE", help="write the scenario set to FILE (.npz or .json) and exit")
    p.add_argument("--list-factors", action="store_true", help="list the factors a config can vary, and exit")
    p.add_argument("--show", type=int, metavar="I", help="print scenario I of the study (the 'scenario' column of "
                   "metrics.csv) and the equivalent single 'cranejax simulate' command per controller, and exit")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    from ..cli import scale

    scale.add_args(p)
    p.set_defaults(func=run, resume_hint=resume_hint)


def resume_hint(args) -> str | None:
    """The command that continues an interrupted study (None before its
    folder holds one; ``run`` sets ``args.out`` to the folder it uses)."""
    if not (args.out and os.path.isfile(os.path.join(args.out, "plan.json"))):
        return None
    argv = ["cranejax", "robustness", "--config", args.config, "--out", args.out]
    if args.scenarios is not None:
        argv += ["--scenarios", args.scenarios]
    return " ".join(shlex.quote(a) for a in argv + ["--resume"])


def _usage(msg):
    from cranejax.cli import UsageError

    return UsageError(msg)


def list_factors() -> str:
    from ..sim.factors import FACTORS

    lines = [f"{'factor':<20} {'unit':<11} {'default':<8} meaning"]
    for f in FACTORS.values():
        lines.append(f"{f.name:<20} {f.unit:<11} {str(f.default).lower():<8} {f.doc}")
    lines.append("\ndistributions: 1.0 (fixed) | {grid=[..]} | {linspace=[a,b,n]} | {uniform=[a,b]} | "
                 "{loguniform=[a,b]} | {normal=[mean,std], clip=[a,b]} | {choice=[..], weights=[..]}")
    return "\n".join(lines)


def simulate_command(cfg, sset, i: int, controller: str):
    """(argv list for ``cranejax simulate`` reproducing scenario ``i`` under
    ``controller``, list of reasons it cannot) — the reasons name the
    factors or options that ``cranejax simulate`` does not expose."""
    from ..sim.factors import FACTORS

    r = sset.row(i)
    spec = cfg.controllers[controller]
    why = []
    for name in ("m_t", "J"):
        if r[name] != FACTORS[name].default:
            why.append(f"{name} = {r[name]!r} (mismatch)")
    if r["kick_speed_deg_s"] > 0 and r["kick_time"] < cfg.duration:
        why.append("a knock (kick_time, kick_speed_deg_s)")
    for name in ("quantization", "noise"):
        if r[name] > 0:
            why.append(f"{name} = {r[name]!r}")
    for name in ("u_max_tau_s", "u_max_F_x", "u_max_F_l"):
        if r[name] != float("inf"):
            why.append(f"{name} = {r[name]!r}")
    o = spec.options
    # a controller file replays its law and options with --gains alone
    described = spec.from_file
    if spec.type not in ("proposed", "lqr") and not described:
        why.append(f"the {spec.type!r} law given inline (save it with cranejax.save_controller for --gains)")
    argv = ["cranejax", "simulate", "--experiment", "1",
            *([] if described else ["--controller", spec.type]), "--mass", repr(r["m_c"]),
            "--start", *[repr(r[k]) for k in ("start_theta_s_deg", "start_x", "start_l", "start_theta1_deg",
                                               "start_theta2_deg")],
            "--target", *[repr(r[k]) for k in ("target_theta_s_deg", "target_x", "target_l")],
            "--duration", repr(cfg.duration), "--dt", repr(cfg.dt)]
    if r["control_period"] == 0:
        argv.append("--continuous")
    else:
        argv += ["--control-period", repr(r["control_period"])]
    if cfg.record_every is not None:
        argv += ["--record-every", repr(cfg.record_every)]
    if r["friction"]:
        argv.append("--friction")
    if cfg.dtype == "float64":
        argv.append("--x64")
    if described:
        argv += ["--gains", cfg.resolve_path(o["gains"])]
    elif spec.type == "proposed":
        g = o.get("gains", "paper")
        if isinstance(g, dict):
            why.append("inline gains table (save it as JSON for --gains)")
        elif g != "paper":
            argv += ["--gains", cfg.resolve_path(g)]
        ff = o.get("friction_feedforward", False)
        if ff is True or (ff == "auto" and r["friction"]):
            argv.append("--friction-feedforward")
        for opt in ("estimator", "filter_init"):
            if o.get(opt, "paper") != "paper":
                argv += [f"--{opt.replace('_', '-')}", o[opt]]
        if float(o.get("mcp0", 0.0)) != 0.0:
            argv += ["--mcp0", repr(float(o["mcp0"]))]
    else:
        if list(o.get("design_target", [45.0, 0.5, 0.5])) != [45.0, 0.5, 0.5]:
            why.append("LQR design_target other than the Exp. 1 target")
        if float(o.get("nominal_m_c", 1.0)) != 1.0:
            why.append("LQR nominal_m_c other than 1 kg")
    return argv, why


def show_scenario(cfg, sset, i: int) -> str:
    """Text: scenario i's factor values and, per controller, the single
    ``cranejax simulate`` command that reproduces its metrics.csv row (or
    why there is none, with the Python equivalent)."""
    import shlex

    r = sset.row(i)
    lines = [f"scenario {i} of study {cfg.name!r} (grid cell {int(sset.cell[i])}):"]
    lines += [f"  {k} = {v!r}" for k, v in r.items()]
    for ctrl in cfg.controllers:
        argv, why = simulate_command(cfg, sset, i, ctrl)
        lines.append(f"\n{ctrl}:")
        if why:
            lines.append("  not expressible with 'cranejax simulate' (" + "; ".join(why) + "); in Python:")
            lines.append("    sc, ts = cranejax.robustness.make_scenario_set(cfg).scenario(%d)" % i)
            lines.append("    traj = cranejax.simulate(controller, sc, duration=%r, control_period=ts or %r, "
                         "continuous=ts == 0)" % (cfg.duration, cfg.dt))
        else:
            lines.append("  " + " ".join(shlex.quote(a) for a in argv) + " --out out/check")
    if cfg.residual_after != 5.0:
        lines.append(f"\nnote: this study measures residual swing after {cfg.residual_after:g} s; "
                     "cranejax simulate reports it after 5 s")
    return "\n".join(lines)


def run(args) -> int:
    if args.list_factors:
        print(list_factors())
        return 0
    if args.config is None:
        raise _usage("--config FILE.toml is required (or --list-factors)")
    if args.batch_size is not None and args.batch_size < 1:
        raise _usage(f"--batch-size must be >= 1, got {args.batch_size}")
    if args.out is not None:
        check_out_dir(args.out)
    if args.export_scenarios is not None:
        check_new_file(args.export_scenarios, "--export-scenarios")
    if args.scenarios is not None:  # read it once here so that its errors name the flag
        from ._scenario_set import ScenarioSet

        try:
            ScenarioSet.load(args.scenarios)
        except (OSError, ValueError) as exc:
            raise _usage(f"--scenarios {args.scenarios}: {getattr(exc, 'strerror', None) or exc}") from None
    from ..common.config import ConfigError, load_toml
    from ._config import parse_config

    try:
        data, text = load_toml(args.config)
        cfg = parse_config(data, os.path.dirname(os.path.abspath(args.config)))
        if args.scenarios is not None:
            if cfg.factors:
                raise ConfigError("--scenarios: the config also declares [factors]; use one or the other")
            cfg.scenario_file = os.path.abspath(args.scenarios)
            cfg.raw.setdefault("study", {})["scenario_file"] = cfg.scenario_file
    except ConfigError as exc:
        raise _usage(str(exc)) from None
    if cfg.dtype == "float64":
        import jax

        jax.config.update("jax_enable_x64", True)
    from ._runner import StudyError, auto_batch_size, make_scenario_set, plan, run_study

    try:
        if args.show is not None:
            sset = make_scenario_set(cfg)
            if not 0 <= args.show < len(sset):
                raise _usage(f"--show {args.show}: the study has scenarios 0..{len(sset) - 1}")
            print(show_scenario(cfg, sset, args.show))
            return 0
        if args.dry_run or args.export_scenarios is not None:
            sset = make_scenario_set(cfg)
            if args.export_scenarios is not None:
                try:
                    sset.save(args.export_scenarios)
                except ValueError as exc:
                    raise _usage(f"--export-scenarios: {exc}") from None
                print(f"wrote {len(sset)} scenarios to {args.export_scenarios}")
                return 0
            bs = args.batch_size or auto_batch_size(cfg, sset)
            jobs = plan(cfg, sset, bs)
            print(f"study {cfg.name!r}: {len(sset)} scenarios × {len(cfg.controllers)} controller(s) "
                  f"({', '.join(cfg.controllers)}), {cfg.duration:g} s each; {len(jobs)} batches (at most {bs} "
                  "scenarios each)")
            first = next(iter(cfg.controllers))
            for gi, (key, rows) in enumerate(sset.groups().items()):
                mine = [j for j in jobs if j["group"] == gi and j["controller"] == first]
                print(f"  group {key.label()}: {len(rows)} scenarios in {len(mine)} batch(es) of {mine[0]['size']}")
            return 0
        if args.out is None:
            if cfg.name in ("", ".", "..") or any(c in cfg.name for c in (os.sep, os.altsep or os.sep, "\0")):
                raise _usage(f"study.name {cfg.name!r} cannot name the default folder out/robustness/<name>; "
                             "give --out or a name without path separators")
            args.out = os.path.join("out", "robustness", cfg.name)
        out = args.out
        summary = run_study(cfg, out, resume=args.resume, batch_size=args.batch_size, progress=not args.quiet,
                            figures=not args.no_figures, config_text=text)
    except (ConfigError, StudyError) as exc:
        raise _usage(str(exc)) from None
    if summary is None:  # a process other than 0 of a multi-process run: its batches are written
        import jax

        print(f"process {jax.process_index()} of {jax.process_count()}: batches done; process 0 writes the results")
        return 0
    for name, r in summary["results"].items():
        print(f"{name}: success {r['n_success']}/{r['n']} ({100 * r['success_rate']:.1f} %), "
              f"failed {r['n_failed']}, non-finite {r['n_nonfinite']}")
    print(f"criteria: {summary['criteria']['rule']}")
    print(f"wrote {out}")
    sys.stdout.flush()
    return 0
