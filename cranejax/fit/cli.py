"""``cranejax fit``: identify plant parameters from recorded runs (see docs/fit.md)."""

from __future__ import annotations

import argparse

HELP = """Identify plant parameters (m_t, J, m_c, friction f1 f2 f3 per axis) from CSV logs with trajectory.csv's
columns, by multiple shooting through the simulator and Levenberg-Marquardt. Writes to --out: plant.toml (the
fitted plant file, for cranejax simulate --plant), parameters.csv and fit.json (values, standard errors,
warnings for parameters the logs do not identify, validation error) and fit.png.

example:
  cranejax fit --config configs/fit_example/fit.toml --out out/fit"""


def add_parser(sub) -> None:
    p = sub.add_parser("fit", help="fit plant parameters to recorded runs; write a plant file and a report",
                       description=HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--config", required=True, metavar="FIT.toml", help="the fit's config (docs/fit.md)")
    p.add_argument("--out", default="out/fit", metavar="DIR", help="output folder (default out/fit)")
    p.add_argument("--no-plots", action="store_true", help="skip fit.png")
    p.set_defaults(func=run)


def run(args) -> int:
    from ..common.io import check_out_dir, make_out_dir
    from .config import load_fit_config
    from .report import write_outputs
    from .run import fit, prepare

    check_out_dir(args.out)
    cfg = load_fit_config(args.config)
    prepare(cfg)  # every log and key checked before anything is compiled
    result = fit(cfg)
    make_out_dir(args.out)
    for row in result["table"]:
        line = f"  {row['name']:<12} {row['value']:.6g} ± {row['se']:.2g} {row['unit']}"
        print(line + (f"   WARNING: {row['warning']}" if row["warning"] else ""))
    write_outputs(args.out, result, cfg, figure=not args.no_plots)
    print(f"wrote {args.out}")
    return 0
