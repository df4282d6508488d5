"""Paper-style figures of single runs (matplotlib, Agg backend, PNG).

- ``plot_time_series``: the manner of the paper's Fig. 8 — θs, x, l, θ1, θ2,
  m̂_c and the three inputs against time, one line per run label.
- ``plot_cargo_path_3d``: the cargo path in 3D and seen from above, like
  Figs. 6–7.

Both take ``runs``: a dict label → single-scenario ``Trajectory``.
"""

from __future__ import annotations

import numpy as np

from .common.units import DEG_PER_RAD

_STYLES = [dict(color="tab:blue", ls="-"), dict(color="tab:red", ls="--"), dict(color="tab:green", ls="-."),
           dict(color="tab:purple", ls=":")]


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def cargo_path(traj) -> np.ndarray:
    """Inertial cargo positions, m, shape (T, 3), of a single-scenario trajectory."""
    q = np.asarray(traj.q, dtype=float)
    s, x, l, t1, t2 = q.T
    rho = x + l * np.sin(t1) * np.cos(t2)
    eta = l * np.sin(t2)
    zeta = -l * np.cos(t1) * np.cos(t2)
    return np.stack([rho * np.cos(s) - eta * np.sin(s), rho * np.sin(s) + eta * np.cos(s), zeta], axis=-1)


def plot_time_series(runs: dict, path, title: str | None = None) -> None:
    """Write a 3×3 grid of time series (Fig. 8 style) to ``path`` (PNG)."""
    plt = _plt()
    panels = [
        ("θs (deg)", lambda tr: tr.q[:, 0] * DEG_PER_RAD, lambda tr: tr.target[0] * DEG_PER_RAD),
        ("x (m)", lambda tr: tr.q[:, 1], lambda tr: tr.target[1]),
        ("l (m)", lambda tr: tr.q[:, 2], lambda tr: tr.target[2]),
        ("θ1 (deg)", lambda tr: tr.q[:, 3] * DEG_PER_RAD, None),
        ("θ2 (deg)", lambda tr: tr.q[:, 4] * DEG_PER_RAD, None),
        ("m̂c (kg)", lambda tr: tr.m_hat, None),
        ("τs (N·m)", lambda tr: tr.u[:, 0], None),
        ("Fx (N)", lambda tr: tr.u[:, 1], None),
        ("Fl (N)", lambda tr: tr.u[:, 2], None),
    ]
    fig, axes = plt.subplots(3, 3, figsize=(13, 9), sharex=True)
    for ax, (label, fn, ref) in zip(axes.ravel(), panels):
        for (name, tr), style in zip(runs.items(), _STYLES):
            t = np.asarray(tr.t)
            ax.plot(t, np.asarray(fn(tr)), label=name, lw=1.2, **style)
            if bool(np.asarray(tr.failed)):
                ax.axvline(float(tr.fail_time), color=style["color"], lw=0.8, alpha=0.6)
        if ref is not None:
            first = next(iter(runs.values()))
            ax.axhline(float(np.asarray(ref(first))), color="k", lw=0.6, ls=":")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("t (s)")
    axes[0, 0].legend(fontsize=8)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_cargo_path_3d(runs: dict, path, title: str | None = None) -> None:
    """Write the cargo paths in 3D (left) and from above (right) to ``path``."""
    plt = _plt()
    fig = plt.figure(figsize=(12, 5.5))
    ax3 = fig.add_subplot(1, 2, 1, projection="3d")
    ax2 = fig.add_subplot(1, 2, 2)
    for (name, tr), style in zip(runs.items(), _STYLES):
        p = cargo_path(tr)
        ax3.plot(p[:, 0], p[:, 1], p[:, 2], label=name, color=style["color"], ls=style["ls"], lw=1.0)
        ax3.scatter(*p[0], marker="s", color=style["color"])
        ax3.scatter(*p[-1], marker="s", color=style["color"], edgecolor="k")
        ax2.plot(p[:, 0], p[:, 1], label=name, color=style["color"], ls=style["ls"], lw=1.0)
        ax2.plot(*p[0, :2], "s", color=style["color"])
        ax2.plot(*p[-1, :2], "s", color=style["color"], mec="k")
    ax3.set_xlabel("X (m)")
    ax3.set_ylabel("Y (m)")
    ax3.set_zlabel("Z (m)")
    ax3.legend(fontsize=8)
    ax2.set_xlabel("X (m)")
    ax2.set_ylabel("Y (m)")
    ax2.set_aspect("equal", adjustable="datalim")
    ax2.set_title("vertical view")
    ax2.grid(alpha=0.3)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
