"""``cranejax export --gains FILE --out DIR``: a controller file as C99, pure
Python and a data sheet (``cranejax.export.export``)."""

from __future__ import annotations

import argparse
import math
import os

HELP = """Write the controller of a controller file (cranejax.save_controller, cranejax tune's best_gains.json,
an old gains file) as code that needs nothing from cranejax: NAME.h and NAME.c (C99, no allocation, double or
-DNAME_REAL=float), NAME.py (pure Python) and NAME.md (a one-page sheet: law, gains with units, control period,
limits, the plant and envelope it was tuned for). Files of the same names in --out are replaced, nothing else.

examples:
  cranejax export --gains docs/tuning/swing_laws/scheduled.json --out out/export
  cranejax export --gains best_gains.json --out rig --name trolley_ctl --u-max 60 60 60"""


def add_parser(sub) -> None:
    p = sub.add_parser("export", help="export a controller file as C99 and Python code with a data sheet",
                       description=HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--gains", required=True, metavar="FILE.json", help="the controller file to export")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (created if missing)")
    p.add_argument("--name", metavar="NAME", help="a C identifier naming the files and functions (default crane_LAW)")
    p.add_argument("--control-period", type=float, metavar="S",
                   help="control period the exact filter step is computed for, s (default: the period the file "
                        "was tuned with, else 0.005)")
    p.add_argument("--u-max", type=float, nargs=3, metavar=("TAU_S_NM", "F_X_N", "F_L_N"),
                   help="actuator limits the code clamps u to (default none)")
    p.set_defaults(func=run)


def run(args) -> int:
    from ..cli import UsageError
    from ..common.io import check_out_dir, make_out_dir
    from ..control import files
    from . import check_name, export

    if not args.gains.strip():
        raise UsageError("--gains: expected the path of a controller file, got an empty string")
    if args.control_period is not None and not (math.isfinite(args.control_period) and 0 < args.control_period <= 1):
        raise UsageError(f"--control-period must be a number in (0, 1] s, got {args.control_period}")
    if args.u_max is not None and not all(v > 0 and not math.isnan(v) for v in args.u_max):
        raise UsageError(f"--u-max values must be > 0 (inf for none), got {args.u_max}")
    if args.name is not None:
        check_name(args.name)
    check_out_dir(args.out)
    data = files.read(args.gains)
    controller = files.controller_from_dict(data, source=args.gains)
    record = files.tuned_for(data, source=args.gains)
    period = args.control_period
    if period is None:
        tuned = (record or {}).get("envelope", {}).get("control_period")
        period = float(tuned) if isinstance(tuned, (int, float)) and not isinstance(tuned, bool) else 5e-3
    make_out_dir(args.out)
    paths = export(controller, args.out, name=args.name, period=period, u_max=args.u_max, tuned_for=record)
    print(f"wrote {', '.join(os.path.basename(p) for p in map(str, paths))} to {args.out} "
          f"(law {files.law_of(controller)}, T_s = {period:g} s)")
    return 0
