"""The figures of held-out evaluations and tuning runs (``tuning.report``,
``tuning.evaluate``): one held-out scenario under every controller, the
residual-swing distribution and its dependence on the mass, training curves,
swing envelopes and a light/heavy comparison.  Drawing only: the
trajectories and histories come from the caller."""

from __future__ import annotations

import numpy as np

import cranejax
from cranejax.common.units import DEG_PER_RAD

from .history import read_history

#: Residual swing is measured from this time on (s): every figure and table
#: of the held-out evaluation uses it (``tuning.evaluate`` re-exports it).
RESIDUAL_AFTER = 10.0


FAIL_MARKER = {"marker": "X", "ms": 8, "mec": "k", "mew": 0.6, "ls": "none", "zorder": 5}


def _good(t, fail_time) -> int:
    """Samples of a run before its failure (all when it did not fail): the
    convention of every cranejax figure draws a failed run up to there and
    ends it with a ✕ (``FAIL_MARKER``)."""
    return int(np.searchsorted(t, fail_time, side="left")) if np.isfinite(fail_time) else len(t)


def _fail_handle():
    from matplotlib.lines import Line2D

    return Line2D([], [], color="0.45", **FAIL_MARKER)


def heldout_timeseries_figure(trajs: dict, scen, path) -> None:
    """One held-out scenario (light cargo, large initial swing), every
    controller: θs, x, l, θ1, θ2 and m̂c against time."""
    import matplotlib.pyplot as plt

    m = np.asarray(scen.plant.m_c)
    sw0 = np.max(np.abs(np.asarray(scen.q0)[:, 3:]), axis=1)
    hard = np.argsort(-(sw0 / sw0.max() - m / m.max()))[0]  # a representative hard scenario
    t = np.asarray(next(iter(trajs.values())).t)
    fig, axes = plt.subplots(3, 2, figsize=(12, 9.5), sharex=True, layout="constrained")
    names = [(r"slew $\theta_s$ (deg)", 0, DEG_PER_RAD), (r"trolley $x$ (m)", 1, 1), (r"cable length $l$ (m)", 2, 1),
             (r"radial swing $\theta_1$ (deg)", 3, DEG_PER_RAD), (r"tangential swing $\theta_2$ (deg)", 4, DEG_PER_RAD)]
    any_failed = False
    for label, tr in trajs.items():
        q = np.asarray(tr.q)[hard]
        n = _good(t, float(np.asarray(tr.fail_time)[hard]))
        for k, (nm, i, sc) in enumerate(names):
            line, = axes.flat[k].plot(t[:n], q[:n, i] * sc, label=label)
            if n < len(t):
                axes.flat[k].plot(t[n - 1], q[n - 1, i] * sc, color=line.get_color(), **FAIL_MARKER)
        line, = axes.flat[5].plot(t[:n], np.asarray(tr.m_hat)[hard][:n], label=label)
        if n < len(t):
            any_failed = True
            axes.flat[5].plot(t[n - 1], np.asarray(tr.m_hat)[hard][n - 1], color=line.get_color(), **FAIL_MARKER)
    for k, (nm, _, _) in enumerate(names):
        axes.flat[k].set_ylabel(nm)
    axes.flat[5].axhline(m[hard], color="k", ls=":", lw=1, label="true cargo mass $m_c$")
    axes.flat[5].set_ylabel(r"mass estimate $\hat m_c$ (kg)")
    for ax in axes.flat:
        ax.grid(alpha=0.3)
    axes.flat[3].set_ylim(-20, 20)
    axes.flat[4].set_ylim(-20, 20)
    axes[2, 0].set_xlabel("time $t$ (s)")
    axes[2, 1].set_xlabel("time $t$ (s)")
    handles, labels = axes.flat[5].get_legend_handles_labels()
    if any_failed:
        handles, labels = handles + [_fail_handle()], labels + ["failed (drawn up to the failure)"]
    fig.legend(handles, labels, loc="outside lower center", ncol=min(5, len(labels)), fontsize=8, frameon=False)
    fig.suptitle(f"held-out scenario {hard}: $m_c$ = {m[hard]:.2f} kg, $\\theta_1(0)$ = "
                 f"{np.asarray(scen.q0)[hard, 3] * DEG_PER_RAD:.1f}°, $\\theta_2(0)$ = "
                 f"{np.asarray(scen.q0)[hard, 4] * DEG_PER_RAD:.1f}° (5 ms sampled control)")
    fig.savefig(path, dpi=110)
    plt.close(fig)


def residual_cdf_figure(trajs: dict, path) -> None:
    """Distribution of the residual swing after ``RESIDUAL_AFTER`` over the
    held-out batch; failed runs count as +inf (the curve ends below 1, ✕)."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.5, 4.6), layout="constrained")
    failed_any = False
    for label, tr in trajs.items():
        s = np.asarray(cranejax.metrics.summary(tr, RESIDUAL_AFTER)["residual_swing"]) * DEG_PER_RAD
        r = np.sort(s[~np.isnan(s)])  # a failed run has none (NaN): it counts as above every x
        y = np.arange(1, r.size + 1) / s.size
        line, = ax.step(np.maximum(r, 1e-4), y, where="post", label=label)
        if r.size < s.size and r.size:
            failed_any = True
            ax.plot(max(r[-1], 1e-4), y[-1], color=line.get_color(), **FAIL_MARKER)
    ax.axvline(0.5, color="k", ls=":", lw=1)
    ax.axhline(0.95, color="k", ls=":", lw=1)
    ax.set_xscale("log")
    _finish(fig, ax, path, f"residual swing after {RESIDUAL_AFTER:g} s, max($|\\theta_1|, |\\theta_2|$) (deg)",
            "share of held-out scenarios ≤ x", extra=[(_fail_handle(), "curve ends: the rest failed")] if failed_any
            else ())


def residual_vs_mass_figure(trajs: dict, scen, path) -> None:
    """Residual swing after ``RESIDUAL_AFTER`` against the true mass (θ1 ○,
    θ2 ×) per run; failed runs are left out (their count is in the legend)."""
    import matplotlib.pyplot as plt

    m = np.asarray(scen.plant.m_c)
    fig, ax = plt.subplots(figsize=(6.5, 4.6), layout="constrained")
    for label, tr in trajs.items():
        t = np.asarray(tr.t)
        q = np.asarray(tr.q)
        ok = ~np.asarray(tr.failed)
        after = t >= RESIDUAL_AFTER
        r1 = np.abs(q[:, after, 3]).max(axis=1) * DEG_PER_RAD
        r2 = np.abs(q[:, after, 4]).max(axis=1) * DEG_PER_RAD
        note = f" ({int((~ok).sum())} failed, not shown)" if not ok.all() else ""
        ax.scatter(m[ok], r1[ok], s=10, marker="o", label=f"{label}: $\\theta_1$ (radial){note}")
        ax.scatter(m[ok], r2[ok], s=10, marker="x", label=f"{label}: $\\theta_2$ (tangential)")
    ax.axhline(0.5, color="k", ls=":", lw=1)
    ax.set_yscale("log")
    _finish(fig, ax, path, "true cargo mass $m_c$ (kg)", f"residual swing after {RESIDUAL_AFTER:g} s (deg)",
            legend_size=7)


def training_curves_figure(histories: dict, path) -> None:
    """Training objective per iteration of each run (label → history.jsonl)."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.5, 4.6), layout="constrained")
    for label, hpath in histories.items():
        h = [r for r in read_history(hpath) if not r.get("final")]
        ax.semilogy([r["iteration"] for r in h], [r["cost"] if r["cost"] is not None else np.nan for r in h], label=label)
        changes = [r["iteration"] for i, r in enumerate(h) if i and r["stage"] != h[i - 1]["stage"]]
        for c in changes:
            ax.axvline(c, color="grey", lw=0.8, ls=":")
    _finish(fig, ax, path, "iteration (dotted: curriculum stage changes, longer horizon)", "training objective")


def redraw_tune_run(folder, out):
    """``cranejax plot`` for a ``cranejax tune`` folder (entry point of the
    ``cranejax.plotters`` group): ``training_curves.png`` in ``out`` from
    the run's ``history.jsonl``; the paths written, or None when ``folder``
    holds no history (not a tune run)."""
    import os

    hist = os.path.join(folder, "history.jsonl")
    if not os.path.isfile(hist):
        return None
    path = os.path.join(out, "training_curves.png")
    training_curves_figure({os.path.basename(os.path.abspath(folder)): hist}, path)
    return [path]


def swing_envelope_figure(trajs: dict, path) -> None:
    """The swing envelope per controller: max over the batch (solid) and median
    (dashed) of max(|θ1|, |θ2|) against time, log scale.  A failed run counts
    as +inf from its failure on (so the max curve stops at the first
    failure, ✕; the median where half have failed)."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 5.0), layout="constrained")
    failed_any = False
    for label, tr in trajs.items():
        sw = np.abs(np.asarray(tr.q)[:, :, 3:]).max(axis=2) * DEG_PER_RAD
        t = np.asarray(tr.t)
        ft = np.where(np.asarray(tr.failed), np.asarray(tr.fail_time, dtype=float), np.inf)
        sw = np.where(t[None, :] >= ft[:, None], np.inf, sw)
        top = sw.max(axis=0)
        med = np.median(sw, axis=0)
        line, = ax.semilogy(t, np.where(np.isfinite(top), np.maximum(top, 1e-3), np.nan), label=f"{label}: max")
        ax.semilogy(t, np.where(np.isfinite(med), np.maximum(med, 1e-3), np.nan), ls="--", color=line.get_color(), lw=1)
        if np.any(np.isfinite(ft)):
            failed_any = True
            k = int(np.argmin(ft))
            n = max(1, int(np.searchsorted(t, ft[k], side="left")))
            ax.plot(t[n - 1], max(top[n - 1], 1e-3), color=line.get_color(), **FAIL_MARKER)
    ax.axhline(0.5, color="k", ls=":", lw=1)
    ax.axvline(RESIDUAL_AFTER, color="k", ls=":", lw=1)
    ax.set_ylim(1e-3, 100)
    ax.set_title("swing over the held-out batch: max (solid) and median (dashed)", fontsize=9)
    _finish(fig, ax, path, "time $t$ (s)", r"swing max($|\theta_1|, |\theta_2|$) (deg)", legend_size=7,
            extra=[(_fail_handle(), "first failure (+inf from then on)")] if failed_any else ())


def light_heavy_figure(trajs: dict, scenarios, path) -> None:
    """Time series of the lightest and the heaviest cargo of the batch, every
    controller: θ1, θ2 (deg), e_θs (deg), e_x, e_l (mm), m̂c (kg); failed
    runs drawn up to the failure, ✕."""
    import matplotlib.pyplot as plt

    m = np.asarray(scenarios.plant.m_c)
    picks = (int(np.argmin(m)), int(np.argmax(m)))
    rows = [(r"radial swing $\theta_1$ (deg)", lambda tr, i: np.asarray(tr.q)[i, :, 3] * DEG_PER_RAD),
            (r"tangential swing $\theta_2$ (deg)", lambda tr, i: np.asarray(tr.q)[i, :, 4] * DEG_PER_RAD),
            (r"slew error $e_{\theta_s}$ (deg)",
             lambda tr, i: (np.asarray(tr.q)[i, :, 0] - np.asarray(tr.target)[i, 0]) * DEG_PER_RAD),
            (r"trolley error $e_x$ (mm)", lambda tr, i: (np.asarray(tr.q)[i, :, 1] - np.asarray(tr.target)[i, 1]) * 1000),
            (r"cable error $e_l$ (mm)", lambda tr, i: (np.asarray(tr.q)[i, :, 2] - np.asarray(tr.target)[i, 2]) * 1000),
            (r"mass estimate $\hat m_c$ (kg)", lambda tr, i: np.asarray(tr.m_hat)[i])]
    fig, axes = plt.subplots(len(rows), 2, figsize=(12, 13.5), sharex=True, layout="constrained")
    failed_any = False
    for c, i in enumerate(picks):
        for label, tr in trajs.items():
            t = np.asarray(tr.t)
            n = _good(t, float(np.asarray(tr.fail_time)[i]))
            for r, (_, f) in enumerate(rows):
                y = f(tr, i)
                line, = axes[r, c].plot(t[:n], y[:n], lw=1, label=label)
                if n < len(t):
                    failed_any = True
                    axes[r, c].plot(t[n - 1], y[n - 1], color=line.get_color(), **FAIL_MARKER)
        axes[-1, c].axhline(m[i], color="k", ls=":", lw=1, label="true cargo mass $m_c$")
        q0 = np.asarray(scenarios.q0)[i] * DEG_PER_RAD
        axes[0, c].set_title(f"{'light' if c == 0 else 'heavy'}: $m_c$ = {m[i]:.2f} kg, $\\theta_1(0)$ = {q0[3]:.1f}°, "
                             f"$\\theta_2(0)$ = {q0[4]:.1f}°", fontsize=9)
        axes[-1, c].set_xlabel("time $t$ (s)")
        for r, (name, _) in enumerate(rows):
            axes[r, c].set_ylabel(name)
            axes[r, c].grid(alpha=0.3)
        for r in (0, 1):
            axes[r, c].set_ylim(-20, 20)
        for r in (2, 3, 4):
            axes[r, c].set_yscale("symlog", linthresh={2: 0.1, 3: 1.0, 4: 1.0}[r])
    handles, labels = axes[-1, 0].get_legend_handles_labels()
    if failed_any:
        handles, labels = handles + [_fail_handle()], labels + ["failed (drawn up to the failure)"]
    fig.legend(handles, labels, loc="outside lower center", ncol=min(5, len(labels)), fontsize=8, frameon=False)
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _finish(fig, ax, path, xlabel, ylabel, legend_size=8, extra=()):
    """Label, grid and legend (below the axes: never over data) one-axes figure ``fig`` and write it to ``path``; ``extra``:
    (handle, label) pairs added to the legend."""
    import matplotlib.pyplot as plt

    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3, which="both")
    handles, labels = ax.get_legend_handles_labels()
    for h, lab in extra:
        handles.append(h)
        labels.append(lab)
    fig.legend(handles, labels, loc="outside lower center", ncol=2, fontsize=legend_size, frameon=False)
    fig.savefig(path, dpi=110)
    plt.close(fig)
