"""What ``cranejax fit`` writes: plant.toml, parameters.csv, fit.json, fit.png."""

from __future__ import annotations

import csv
import io
import os

import numpy as np

from ..common import jsonio
from ..common.io import atomic_write_bytes
from .run import fitted_description

COORDS = ("theta_s", "x", "l", "theta_1", "theta_2")
COLUMNS = ("name", "unit", "start", "value", "se", "se_robust", "rel_se", "lo", "hi", "warning")


def write_outputs(out, result, cfg, figure: bool = True) -> list:
    """Write the outputs into the folder ``out``; returns their paths."""
    paths = []
    desc = fitted_description(result)
    p = os.path.join(out, "plant.toml")
    atomic_write_bytes(p, ("# written by cranejax fit; load with cranejax simulate --plant " + p + "\n"
                           + desc.dumps()).encode())
    paths.append(p)
    buf = io.StringIO(newline="")
    w = csv.writer(buf)
    w.writerow(COLUMNS)
    for row in result["table"]:
        w.writerow([row[c] if isinstance(row[c], str) else f"{row[c]:.10g}" for c in COLUMNS])
    p = os.path.join(out, "parameters.csv")
    atomic_write_bytes(p, buf.getvalue().encode())
    paths.append(p)
    info = result["info"]
    body = {"config": os.path.abspath(cfg.path), "plant": cfg.plant, "fit_logs": cfg.fit_logs,
            "validate_logs": cfg.validate_logs, "window_s": cfg.window, "windows": int(np.sum(
                np.asarray(result["problem"].windows.log) < result["n_fit"])),
            "parameters": result["table"], "cost_start": result["cost0"], "cost": result["cost"],
            "sigma2": result["sigma2"], "steps": info["steps"], "converged": info["converged"],
            "message": info["message"], "released": info.get("released", []),
            "compile_s": result["t_compile"], "solve_s": result["t_solve"],
            "not_identified": [r["name"] for r in result["table"] if r["warning"]],
            **covariance_body(result),
            "validation": result["validation"], "residual_scale": result["problem"].scale.tolist(),
            "delay": "not fitted (the plant file's sensors.delay is kept; see docs/fit.md)"}
    p = os.path.join(out, "fit.json")
    jsonio.write(p, body)
    paths.append(p)
    if figure:
        p = os.path.join(out, "fit.png")
        draw(p, result)
        paths.append(p)
    return paths


def covariance_body(result) -> dict:
    """The Gauss–Newton covariance of the fitted parameters (physical units, window parameters eliminated),
    its correlation matrix and the near-singular directions of JᵀJ, for fit.json."""
    names = [r["name"] for r in result["table"]]
    cov = np.asarray(result["cov"], float)
    se = np.sqrt(np.maximum(np.diag(cov), 0.0))
    safe = np.where(se > 0, se, 1.0)
    corr = np.where(np.outer(se, se) > 0, cov / np.outer(safe, safe), 0.0)
    return {"covariance": {"names": names, "matrix": cov.tolist(),
                           "note": "sigma2 (J^T J)^-1 in the parameters' units, window parameters eliminated"},
            "correlation": corr.tolist(),
            "weak_directions": [{"eigenvalue_ratio": ratio, "direction": dict(zip(names, np.asarray(vec).tolist()))}
                                for ratio, vec in result.get("weak", [])]}


def draw(path, result, log_index: int = 0) -> None:
    """Measured vs simulated (windowed, fitted parameters) positions of one
    fit log, each coordinate with its residual in σ units below."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pb = result["problem"]
    w = pb.windows
    sel = np.flatnonzero(w.log == log_index)
    r = pb.residual_array(result["zg"], result["zv"])[sel]
    n = w.y.shape[1]
    every = pb.every
    idx = np.arange(every - 1, n, every)
    r = r[:, :pb.n_sim].reshape(len(sel), len(idx), 5)  # the samples' residuals (not the start measurement's)
    lg = result["logs"][log_index]
    step = lg["step"]
    fig, axes = plt.subplots(2, 5, figsize=(17, 5.5), sharex=True, gridspec_kw={"height_ratios": [2, 1]})
    for c in range(5):
        ax, axr = axes[0, c], axes[1, c]
        ax.plot(lg["t"], lg["q"][:, c], color="0.3", lw=1.0, label="measured")
        for k, wi in enumerate(sel):
            t = lg["t"][0] + (w.start_row[wi] + 1 + idx) * step
            sim = w.y[wi][idx, c] + r[k, :, c] * pb.scale[c]
            ax.plot(t, sim, color="C1", lw=1.0, label="simulated (windows)" if k == 0 else None)
            axr.plot(t, r[k, :, c], color="C0", lw=0.6)
        ax.set_title(COORDS[c])
        axr.set_xlabel("t (s)")
        if c == 0:
            ax.legend(fontsize=8)
            axr.set_ylabel("residual (σ)")
    fig.suptitle(f"cranejax fit: {os.path.basename(lg['path'])}, measured vs simulated with the fitted parameters")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
