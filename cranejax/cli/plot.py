"""``cranejax plot DIR``: draw the figures of a saved run or study again,
from the data it saved, without simulating anything.

- a ``cranejax simulate`` folder (``metrics.json`` and the trajectory CSVs
  it names): ``time_series.png`` and ``cargo_path_3d.png``, with the same
  titles, failure markers and actuator limits as the run drew;
- a ``cranejax robustness`` folder (``config.toml``, ``plan.json``,
  ``scenarios.npz``, ``batches/``): its swing envelopes, CDFs and heat maps;
- a folder of an installed plug-in's command (entry-point group
  ``cranejax.plotters``; a ``cranejax tune`` run: ``training_curves.png``
  from its ``history.jsonl``).

The figures are written into DIR (replacing the ones there) or into
``--out``.
"""

from __future__ import annotations

import csv
import math
import os

import numpy as np

from ..common.io import make_out_dir


def add_parser(sub) -> None:
    p = sub.add_parser("plot", help="redraw the figures of a saved simulate run, robustness study or tune run",
                       description=__doc__.split("\n\n", 1)[1].strip())
    p.add_argument("dir", metavar="DIR", help="a folder written by cranejax simulate, robustness or tune")
    p.add_argument("--out", metavar="DIR", help="write the figures here instead of into DIR")
    p.set_defaults(func=run)


def _usage(msg):
    from . import UsageError

    return UsageError(msg)


def read_trajectory_csv(path) -> dict:
    """Columns of a ``trajectory.csv`` as float arrays (name → (T,))."""
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    if len(rows) < 2:
        raise _usage(f"DIR: {path} holds no samples")
    data = np.array(rows[1:], dtype=float)
    return {name: data[:, i] for i, name in enumerate(rows[0])}


def run_views(folder: str, metrics: dict) -> dict:
    """label → ``plots.RunView`` of each run recorded in a simulate folder."""
    from .. import plots

    settings = metrics["settings"]
    views = {}
    for name, fname in settings["runs"].items():
        m = metrics if len(settings["runs"]) == 1 else metrics[name]
        c = read_trajectory_csv(os.path.join(folder, fname))
        scen, flags = m["scenario"], m["flags"]
        tg = scen["target"]
        um = scen["u_max"]
        fail_time = flags["fail_time_s"]
        views[name] = plots.RunView(
            t=c["t"], q=np.stack([c[k] for k in ("theta_s", "x", "l", "theta_1", "theta_2")], axis=1),
            u=np.stack([c[k] for k in ("tau_s", "F_x", "F_l")], axis=1), m_hat=c["m_hat"],
            target=np.array([math.radians(tg["theta_s_deg"]), tg["x_m"], tg["l_m"]]),
            fail_time=float(fail_time) if flags["failed"] else math.inf, fail_reason=flags["fail_reason"],
            u_max=None if um is None else np.array([um["tau_s_Nm"], um["F_x_N"], um["F_l_N"]]), m_c=scen["m_c_kg"])
    return views


def _plugin_redraw(folder: str, out: str):
    """The paths a ``cranejax.plotters`` plug-in drew for ``folder`` (each
    is called as ``redraw(folder, out)`` and returns None for a folder not
    its own), or None when none knew it."""
    from . import plugins

    for redraw in plugins("cranejax.plotters"):
        paths = redraw(folder, out)
        if paths is not None:
            return paths
    return None


def run(args) -> int:
    folder = args.dir
    if not str(folder).strip() or not os.path.isdir(folder):
        raise _usage(f"DIR {folder!r}: not a folder")
    out = make_out_dir(args.out) if args.out is not None else folder
    metrics_path = os.path.join(folder, "metrics.json")
    if os.path.exists(os.path.join(folder, "plan.json")):
        from ..robustness._runner import redraw

        paths = redraw(folder, out)
    elif os.path.exists(metrics_path):
        from ..common import jsonio
        from .simulate import draw

        try:
            metrics = jsonio.load(metrics_path)
            settings = metrics["settings"]
            views = run_views(folder, metrics)
            scens = {name: (metrics if len(settings["runs"]) == 1 else metrics[name])["scenario"]
                     for name in settings["runs"]}
        except (KeyError, TypeError, ValueError) as exc:
            raise _usage(f"DIR {folder}: metrics.json lacks what the figures need ({exc!r}); it was written by an "
                         "older cranejax simulate: rerun the run") from None
        paths = draw(out, views, settings, scens)
    else:
        paths = _plugin_redraw(folder, out)
        if paths is None:
            raise _usage(f"DIR {folder}: neither a simulate run (metrics.json), a robustness study (plan.json) "
                         "nor a tune run (history.jsonl)")
    for p in paths:
        print(f"wrote {p}")
    return 0

