"""Paper-style figures of single runs (matplotlib, Agg backend, PNG).

- ``plot_time_series``: the manner of the paper's Fig. 8 — θs, x, l, θ1, θ2,
  m̂_c and the three inputs against time, one line per run label.
- ``plot_cargo_path_3d``: the cargo path in 3D and seen from above, like
  Figs. 6–7.

Both take ``runs``: a dict label → single-scenario ``Trajectory`` or
``RunView`` (what ``cranejax plot`` rebuilds from a saved ``trajectory.csv``
and ``metrics.json``).

Conventions, shared with the robustness and tuning figures:

- a failed run is drawn up to its last good sample and ends in a ✕ marker,
  named in the legend with the limit it hit and the time (the simulator
  freezes a failed run; the frozen tail is not drawn);
- legends sit outside the axes, never over data (``cranejax.figcheck``
  tests it);
- labels name the quantity and its unit in math text ($l$, $F_l$, never a
  bare l that reads as I);
- actuator limits (``u_max``) are drawn on the input panels when set.

Speed (``benchmarks/figures.py``): each line is decimated to at most four
points (first, min, max, last) per pixel column of its axes, the layout is
fixed (no ``tight_layout`` pass), the axes carry at most five major ticks
(ticks are most of the drawing time) and the PNG is written with light
compression.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from .common.units import DEG_PER_RAD

_STYLES = [dict(color="tab:blue", ls="-"), dict(color="tab:red", ls="--"), dict(color="tab:green", ls="-."),
           dict(color="tab:purple", ls=":")]
#: ``savefig`` settings of every figure here: PNG at 110 dpi, zlib level 1
#: (3× faster to write than the default 6, files ~1.3× larger)
SAVE = dict(dpi=110, pil_kwargs={"compress_level": 1})
FAIL_MARKER = dict(marker="X", ms=9, mec="k", mew=0.8, ls="none", zorder=5)


@dataclasses.dataclass(frozen=True)
class RunView:
    """What the figures draw of one run (NumPy, SI units, radians).

    t: (T,) s; q: (T, 5) (θs rad, x m, l m, θ1 rad, θ2 rad); u: (T, 3)
    (τs N·m, Fx N, Fl N); m_hat: (T,) kg; target: (3,) (θsd rad, x_d m,
    l_d m); fail_time: s (inf: did not fail); fail_reason: text ("" when
    not failed); u_max: (3,) actuator limits or None (none); m_c: true
    cargo mass, kg, or None.
    """

    t: np.ndarray
    q: np.ndarray
    u: np.ndarray
    m_hat: np.ndarray
    target: np.ndarray
    fail_time: float = math.inf
    fail_reason: str = ""
    u_max: np.ndarray | None = None
    m_c: float | None = None

    @property
    def failed(self) -> bool:
        return math.isfinite(self.fail_time)

    @property
    def good(self) -> int:
        """Number of samples drawn: those before the failure (all if none)."""
        return int(np.searchsorted(self.t, self.fail_time, side="left")) if self.failed else len(self.t)


def view(run, u_max=None, m_c=None) -> RunView:
    """A ``RunView`` of ``run`` (a ``RunView`` is returned as it is; a
    single-scenario ``Trajectory`` is converted; ``u_max`` and ``m_c`` fill
    what a trajectory does not carry)."""
    if isinstance(run, RunView):
        return run
    failed = bool(np.asarray(run.failed))
    reason = ""
    if failed and getattr(run, "fail_reason", None) is not None:
        from .sim.rollout import FAIL_REASONS  # a Trajectory: JAX is loaded already

        reason = FAIL_REASONS[int(np.asarray(run.fail_reason))]
    um = None if u_max is None else np.asarray(u_max, dtype=float)
    return RunView(t=np.asarray(run.t, dtype=float), q=np.asarray(run.q, dtype=float), u=np.asarray(run.u, dtype=float),
                   m_hat=np.asarray(run.m_hat, dtype=float), target=np.asarray(run.target, dtype=float),
                   fail_time=float(np.asarray(run.fail_time)) if failed else math.inf, fail_reason=reason,
                   u_max=um if um is not None and np.any(np.isfinite(um)) else None, m_c=m_c)


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def decimate_line(t, y, columns: int):
    """(t, y) reduced to at most ~4 points per pixel column (first, min,
    max, last of each of ``columns`` bins, in time order): the drawn line
    covers the same pixels as the full one."""
    t, y = np.asarray(t), np.asarray(y)
    n = y.shape[0]
    if n <= 4 * columns:
        return t, y
    edges = np.linspace(0, n, columns + 1).astype(int)
    k = int(np.max(np.diff(edges)))
    idx = np.minimum(edges[:-1, None] + np.arange(k)[None, :], edges[1:, None] - 1)  # (columns, k), edge-padded
    block = y[idx]
    keep = np.concatenate([idx[:, :1], np.take_along_axis(idx, block.argmin(1)[:, None], 1),
                           np.take_along_axis(idx, block.argmax(1)[:, None], 1), idx[:, -1:]], axis=1)
    keep = np.unique(keep)
    return t[keep], y[keep]


def _columns(ax, fig) -> int:
    """Pixel width of ``ax`` at the save resolution."""
    return max(50, int(ax.get_position().width * fig.get_figwidth() * SAVE["dpi"]))


def _few_ticks(ax, n: int = 4) -> None:
    """At most ``n`` + 1 major ticks per axis: ticks (their lines, grid lines
    and labels) are most of the drawing time of a small-multiples figure."""
    from matplotlib.ticker import MaxNLocator

    for axis in (ax.xaxis, ax.yaxis) + ((ax.zaxis,) if hasattr(ax, "zaxis") else ()):
        axis.set_major_locator(MaxNLocator(n))


def _legend_on_top(fig, handles, labels, top: float) -> None:
    """One figure legend between the title and the axes (never over data)."""
    if handles:
        fig.legend(handles, labels, loc="upper center", bbox_to_anchor=(0.5, top), ncol=min(len(labels), 3),
                   fontsize=8, frameon=False)


def _fail_label(name, r: RunView) -> str:
    return f"{name}: failed at {r.fail_time:.2f} s ({r.fail_reason or 'failed'})"


def plot_time_series(runs: dict, path, title: str | None = None) -> None:
    """Write a 3×3 grid of time series (Fig. 8 style) to ``path`` (PNG):
    positions against their targets, swings, m̂c against the true mass, the
    inputs against their limits."""
    plt = _plt()
    views = {name: view(r) for name, r in runs.items()}
    panels = [
        (r"slew $\theta_s$ (deg)", lambda r: r.q[:, 0] * DEG_PER_RAD, lambda r: r.target[0] * DEG_PER_RAD, None),
        (r"trolley $x$ (m)", lambda r: r.q[:, 1], lambda r: r.target[1], None),
        (r"cable length $l$ (m)", lambda r: r.q[:, 2], lambda r: r.target[2], None),
        (r"radial swing $\theta_1$ (deg)", lambda r: r.q[:, 3] * DEG_PER_RAD, None, None),
        (r"tangential swing $\theta_2$ (deg)", lambda r: r.q[:, 4] * DEG_PER_RAD, None, None),
        (r"mass estimate $\hat m_c$ (kg)", lambda r: r.m_hat, lambda r: r.m_c, None),
        (r"slew torque $\tau_s$ (N·m)", lambda r: r.u[:, 0], None, 0),
        (r"trolley force $F_x$ (N)", lambda r: r.u[:, 1], None, 1),
        (r"hoist force $F_l$ (N)", lambda r: r.u[:, 2], None, 2),
    ]
    fig, axes = plt.subplots(3, 3, figsize=(13, 9.4), sharex=True)
    fig.subplots_adjust(left=0.065, right=0.985, bottom=0.06, top=0.87, hspace=0.12, wspace=0.3)
    handles = {}
    first = next(iter(views.values()))
    for ax, (label, fn, ref, ui) in zip(axes.ravel(), panels):
        cols = _columns(ax, fig)
        for (name, r), style in zip(views.items(), _STYLES):
            n = r.good
            y = np.asarray(fn(r))[:n]
            line, = ax.plot(*decimate_line(r.t[:n], y, cols), lw=1.2, **style)
            handles.setdefault(name, line)
            if r.failed and n:
                mk, = ax.plot(r.t[n - 1], y[-1], color=style["color"], **FAIL_MARKER)
                handles.setdefault(_fail_label(name, r), mk)
        if ref is not None and ref(first) is not None:
            h = ax.axhline(float(ref(first)), color="k", lw=0.7, ls=":")
            key = "true cargo mass $m_c$" if "hat" in label else "target"
            handles.setdefault(key, h)
        if ui is not None and first.u_max is not None and math.isfinite(first.u_max[ui]):
            for s in (1, -1):
                h = ax.axhline(s * first.u_max[ui], color="0.4", lw=0.8, ls="--")
            handles.setdefault("actuator limit $\\pm u_{max}$", h)
        ax.set_ylabel(label, fontsize=9)
        ax.grid(alpha=0.3)
        _few_ticks(ax)
    for ax in axes[-1]:
        ax.set_xlabel("time $t$ (s)")
    _legend_on_top(fig, list(handles.values()), list(handles), 0.945)
    if title:
        fig.suptitle(title, y=0.99, fontsize=11)
    fig.savefig(path, **SAVE)
    plt.close(fig)


def cargo_path(traj) -> np.ndarray:
    """Inertial cargo positions, m, shape (T, 3), of a single-scenario trajectory."""
    q = np.asarray(traj.q, dtype=float)
    s, x, l, t1, t2 = q.T
    rho = x + l * np.sin(t1) * np.cos(t2)
    eta = l * np.sin(t2)
    zeta = -l * np.cos(t1) * np.cos(t2)
    return np.stack([rho * np.cos(s) - eta * np.sin(s), rho * np.sin(s) + eta * np.cos(s), zeta], axis=-1)


def plot_cargo_path_3d(runs: dict, path, title: str | None = None) -> None:
    """Write the cargo paths in 3D (left) and from above (right) to ``path``:
    ○ the start, □ the end (the last good sample of a failed run, marked ✕)."""
    plt = _plt()
    from matplotlib.lines import Line2D

    views = {name: view(r) for name, r in runs.items()}
    fig = plt.figure(figsize=(12, 6))
    ax3 = fig.add_subplot(1, 2, 1, projection="3d")
    ax2 = fig.add_subplot(1, 2, 2)
    fig.subplots_adjust(left=0.02, right=0.97, bottom=0.09, top=0.8, wspace=0.15)
    handles = {}
    for (name, r), style in zip(views.items(), _STYLES):
        p = cargo_path(r)[: max(r.good, 1)]
        keep = np.unique(np.concatenate([decimate_line(np.arange(len(p)), p[:, k], 400)[0] for k in range(3)]))
        p3 = p[keep]
        line, = ax2.plot(p3[:, 0], p3[:, 1], color=style["color"], ls=style["ls"], lw=1.0)
        ax3.plot(p3[:, 0], p3[:, 1], p3[:, 2], color=style["color"], ls=style["ls"], lw=1.0)
        handles[name] = line
        end = FAIL_MARKER if r.failed else dict(marker="s", ms=7, mec="k", ls="none")
        for ax, pts in ((ax3, p), (ax2, p[:, :2])):
            ax.plot(*pts[0].reshape(-1, 1), marker="o", ms=6, color=style["color"], mec="k", ls="none")
            ax.plot(*pts[-1].reshape(-1, 1), color=style["color"], **end)
        if r.failed:
            handles[_fail_label(name, r)] = Line2D([], [], color=style["color"], **FAIL_MARKER)
    handles["start"] = Line2D([], [], marker="o", ms=6, color="w", mec="k", ls="none")
    handles["end of the run"] = Line2D([], [], marker="s", ms=7, color="w", mec="k", ls="none")
    _few_ticks(ax3)
    _few_ticks(ax2, 6)
    ax3.set_xlabel("X (m)")
    ax3.set_ylabel("Y (m)")
    ax3.set_zlabel("Z (m)")
    ax3.set_title("cargo path in 3D", fontsize=10)
    ax2.set_xlabel("X (m)")
    ax2.set_ylabel("Y (m)")
    ax2.set_aspect("equal", adjustable="datalim")
    ax2.set_title("top view (seen from above)", fontsize=10)
    ax2.grid(alpha=0.3)
    _legend_on_top(fig, list(handles.values()), list(handles), 0.93)
    if title:
        fig.suptitle(title, y=0.99, fontsize=11)
    fig.savefig(path, **SAVE)
    plt.close(fig)
