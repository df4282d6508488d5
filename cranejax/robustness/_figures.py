"""Robustness figures (matplotlib, object-oriented API, PNG; no pyplot state).

- ``plot_swing_envelopes``: max(|θ1|, |θ2|) over time, median and percentile
  bands across scenarios, one panel per controller.
- ``plot_cdfs``: empirical cumulative distribution of metrics, one line per
  controller (a curve that stays below 1 has scenarios at inf: never settled).
- ``plot_heatmap``: a statistic of a metric over two factors, one panel per
  controller (factors with many values are binned).
"""

from __future__ import annotations

import math
import os

import numpy as np

from ..sim.factors import FACTORS
from ._config import SIGNED_METRICS

COLORS = ["tab:blue", "tab:red", "tab:green", "tab:purple", "tab:orange", "tab:brown"]


def _figure(w, h):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(w, h))
    FigureCanvasAgg(fig)
    return fig


#: axis label of each metric (math text: $l$ never reads as I)
METRIC_LABELS = {
    "success": "success (0/1)", "failed": "failed (0/1)", "fail_time_s": "failure time (s)",
    "nonfinite": "non-finite (0/1)",
    "peak_swing_deg": r"peak swing max($|\theta_1|, |\theta_2|$) (deg)",
    "residual_swing_deg": r"residual swing max($|\theta_1|, |\theta_2|$) (deg)",
    "swing_settling_time_s": "swing settling time (s)",
    "settling_time_theta_s_s": r"slew $\theta_s$ settling time (s)",
    "settling_time_x_s": r"trolley $x$ settling time (s)",
    "settling_time_l_s": r"cable length $l$ settling time (s)",
    "final_error_theta_s_deg": r"final slew error $|e_{\theta_s}|$ (deg)",
    "final_error_x_m": r"final trolley error $|e_x|$ (m)",
    "final_error_l_m": r"final cable-length error $|e_l|$ (m)",
    "final_m_hat_kg": r"final mass estimate $\hat m_c$ (kg)",
    "m_hat_error_kg": r"mass-estimate error $|\hat m_c - m_c|$ (kg)",
    "max_abs_tau_s": r"peak slew torque $|\tau_s|$ (N·m)",
    "max_abs_F_x": r"peak trolley force $|F_x|$ (N)",
    "max_abs_F_l": r"peak hoist force $|F_l|$ (N)",
}
FAIL_MARKER = {"marker": "X", "ms": 7, "mec": "k", "mew": 0.6, "ls": "none", "zorder": 5}


def _label(metric):
    """A readable axis label with unit for a metric name of ``METRICS``."""
    return METRIC_LABELS.get(metric, metric.replace("_", " "))


def _legend_below(fig, handles, labels, ncol=4) -> None:
    """One figure legend below the axes (the layout engine keeps it off them)."""
    if handles:
        fig.legend(handles, labels, loc="outside lower center", ncol=min(ncol, len(labels)), fontsize=8,
                   frameon=False)


def plot_swing_envelopes(t, envelopes: dict, path, percentiles=(5, 25, 50, 75, 95), failed: dict | None = None,
                         title: str | None = None, fail_time: dict | None = None) -> None:
    """Write swing envelopes to ``path``.

    t: (T,) s; envelopes: controller → (N, T) swing max(|θ1|, |θ2|) in deg;
    percentiles: 3 (band, median, band) or 5 (outer, inner, median, inner,
    outer) increasing values; failed: controller → (N,) bool, counted in the
    panel titles; fail_time: controller → (N,) s (inf: did not fail).

    The convention of every figure here: a failed run counts as worse than
    any value from its failure on (+inf), so a percentile curve stops where
    it reaches failed runs, and each failed run is drawn as a ✕ at its
    failure time and last good swing.  Without ``fail_time`` failed runs
    stay in the bands at their frozen last state (as before).
    """
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    names = list(envelopes)
    fig = _figure(5.2 * len(names), 4.4)
    fig.set_layout_engine("constrained")
    axes = fig.subplots(1, len(names), sharey=True, squeeze=False)[0]
    pc = list(percentiles)
    mid = pc[len(pc) // 2]
    t = np.asarray(t, dtype=float)
    any_failed = False
    for ax, name, color in zip(axes, names, COLORS):
        env = np.asarray(envelopes[name], dtype=float)
        ft = None if fail_time is None or name not in fail_time else np.asarray(fail_time[name], dtype=float)
        if ft is not None:
            after = t[None, :] >= ft[:, None]
            env_inf = np.where(after, np.inf, env)
        else:
            env_inf = env
        p = {q: np.percentile(env_inf, q, axis=0, method="nearest") for q in pc}
        fin = {q: np.where(np.isfinite(v), v, np.nan) for q, v in p.items()}
        ax.fill_between(t, fin[pc[0]], fin[pc[-1]], where=np.isfinite(p[pc[-1]]), color=color, alpha=0.18, lw=0)
        if len(pc) == 5:
            ax.fill_between(t, fin[pc[1]], fin[pc[3]], where=np.isfinite(p[pc[3]]), color=color, alpha=0.35, lw=0)
        ax.plot(t, fin[mid], color=color, lw=1.5)
        ax.plot(t, np.where(np.isfinite(env_inf.max(axis=0)), env.max(axis=0), np.nan), color=color, lw=0.6, ls=":")
        if ft is not None and np.any(np.isfinite(ft)):
            any_failed = True
            k = np.flatnonzero(np.isfinite(ft))
            last = np.clip(np.searchsorted(t, ft[k], side="left") - 1, 0, len(t) - 1)
            ax.plot(t[last], env[k, last], color=color, **FAIL_MARKER)
        nf = int(np.sum(failed[name])) if failed is not None and name in failed else 0
        ax.set_title(f"{name}: {env.shape[0]} runs" + (f", {nf} failed" if nf else ""), fontsize=10)
        ax.set_xlabel("time $t$ (s)")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel(r"swing max($|\theta_1|, |\theta_2|$) (deg)")
    grey = "0.45"
    handles = [Patch(color=grey, alpha=0.25), Patch(color=grey, alpha=0.5)][: 2 if len(pc) == 5 else 1]
    labels = [f"{pc[0]:g}–{pc[-1]:g} % of runs", f"{pc[1]:g}–{pc[3]:g} %"][: len(handles)]
    handles += [Line2D([], [], color=grey, lw=1.5), Line2D([], [], color=grey, lw=0.6, ls=":")]
    labels += ["median" if mid == 50 else f"{mid:g} %", "max"]
    if any_failed:
        handles.append(Line2D([], [], color=grey, **FAIL_MARKER))
        labels.append("a failed run (counted as +inf from then on)")
    if title:
        fig.suptitle(title)
    _legend_below(fig, handles, labels, ncol=5)
    fig.savefig(path, dpi=110)


def plot_cdfs(results: dict, metrics, path, title: str | None = None) -> None:
    """Write empirical CDFs of ``metrics`` (names of ``METRICS``) per
    controller; ``results``: controller → dict of (N,) arrays.  Signed
    metrics use |value|.  Failed scenarios count as +inf (worse than any
    value), so a curve tops out at the fraction of scenarios that neither
    failed nor stayed at inf (never settled); each panel's title gives the
    rest, and a ✕ at the top of the curve marks where the failed begin."""
    from matplotlib.lines import Line2D

    metrics = list(metrics)
    cols = min(3, len(metrics))
    rows = int(math.ceil(len(metrics) / cols))
    fig = _figure(4.6 * cols, 3.6 * rows + 0.4)
    fig.set_layout_engine("constrained")
    axes = fig.subplots(rows, cols, squeeze=False).ravel()
    for ax, metric in zip(axes, metrics):
        rest = []
        for (name, r), color in zip(results.items(), COLORS):
            v = np.asarray(r[metric], dtype=float)
            if metric in SIGNED_METRICS:
                v = np.abs(v)
            if "failed" in r:
                v = np.where(np.asarray(r["failed"]) > 0, np.inf, v)
            v = v[~np.isnan(v)]
            n = v.size
            fin = np.sort(v[np.isfinite(v)])
            if n == 0:
                continue
            y = np.arange(1, fin.size + 1) / n
            n_inf = n - fin.size
            if n_inf:
                rest.append(f"{name} {100 * n_inf / n:.0f} %")
            if fin.size:
                ax.step(np.concatenate([[fin[0]], fin]), np.concatenate([[0.0], y]), where="post", color=color)
                if n_inf:
                    ax.plot(fin[-1], y[-1], color=color, **FAIL_MARKER)
        ax.set_xlabel(_label(metric), fontsize=9)
        ax.set_ylabel("fraction of scenarios ≤ x", fontsize=9)
        ax.set_ylim(0, 1.02)
        ax.grid(alpha=0.3)
        ax.set_title("failed or inf: " + (", ".join(rest) if rest else "none"), fontsize=8)
    for ax in axes[len(metrics):]:
        ax.set_visible(False)
    if title:
        fig.suptitle(title)
    handles = [Line2D([], [], color=c) for _, c in zip(results, COLORS)] + \
        [Line2D([], [], color="0.45", **FAIL_MARKER)]
    _legend_below(fig, handles, list(results) + ["curve ends: the rest failed or stayed at inf"])
    fig.savefig(path, dpi=110)


def _axis_bins(values, bins):
    """(labels, index per row) for one heat-map axis: distinct values when
    there are at most 12 of them, else ``bins`` equal-width bins."""
    u = np.unique(values)
    if u.size <= 12:
        return [f"{x:g}" for x in u], np.searchsorted(u, values)
    from matplotlib.ticker import MaxNLocator

    edges = MaxNLocator(nbins=bins).tick_values(u[0], u[-1])  # round numbers covering the range
    edges = edges[(edges > u[0]) & (edges < u[-1])]
    edges = np.concatenate([[u[0]], edges, [u[-1]]])
    n = len(edges) - 1
    idx = np.clip(np.searchsorted(edges, values, side="right") - 1, 0, n - 1)
    return [f"{edges[i]:.3g}–{edges[i + 1]:.3g}" for i in range(n)], idx


def _stat(v, statistic):
    v = v[~np.isnan(v)]  # not available: a failed scenario's final/settling metrics
    if v.size == 0:
        return math.nan
    if statistic == "mean":
        return float(np.mean(v))
    if statistic == "median":
        return float(np.median(v))
    if statistic == "max":
        return float(np.max(v))
    if statistic == "min":
        return float(np.min(v))
    return float(np.percentile(v, 95))


def heatmap_table(x, y, values, statistic="mean", bins=8):
    """(x labels, y labels, table (ny, nx)) of ``statistic`` of ``values``
    over the cells of factors ``x`` and ``y`` (arrays (N,)).  NaN values (the
    metrics a failed scenario does not have) are left out; a cell without any
    other value is NaN."""
    xl, xi = _axis_bins(np.asarray(x, dtype=float), bins)
    yl, yi = _axis_bins(np.asarray(y, dtype=float), bins)
    table = np.full((len(yl), len(xl)), math.nan)
    v = np.asarray(values, dtype=float)
    for a in range(len(yl)):
        for b in range(len(xl)):
            sel = (yi == a) & (xi == b)
            table[a, b] = _stat(v[sel], statistic)
    return xl, yl, table


def plot_heatmap(x, y, results: dict, path, *, x_name, y_name, metric="success", statistic="mean", bins=8,
                 title=None) -> None:
    """Write a heat map of ``statistic`` of ``metric`` over factors x and y
    (arrays (N,), named x_name, y_name), one panel per controller;
    ``results``: controller → dict of (N,) metric arrays.  Cells at inf are
    hatched grey and marked "inf"; the number in each cell is its value."""
    from matplotlib import colormaps

    tables = {}
    for name, r in results.items():
        v = np.asarray(r[metric], dtype=float)
        if metric in SIGNED_METRICS:
            v = np.abs(v)
        if metric == "success":
            v = v * 100.0
        tables[name] = heatmap_table(x, y, v, statistic, bins)
    finite = np.concatenate([t[2][np.isfinite(t[2])] for t in tables.values()] + [np.array([])])
    vmin, vmax = (0.0, 100.0) if metric == "success" else (
        (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0))
    if vmax <= vmin:
        vmax = vmin + 1e-12
    cmap = colormaps["RdYlGn" if metric == "success" else "viridis"].with_extremes(bad="0.8")
    names = list(tables)
    xl0, yl0, _ = tables[names[0]]
    wide = max(len(t) for t in xl0) > 4
    w = max(4.0, (0.7 if wide else 0.5) * len(xl0) + 1.8)
    fig = _figure(w * len(names) + 0.8, max(3.5, 0.4 * len(yl0) + 2.2))
    fig.set_layout_engine("constrained")
    axes = fig.subplots(1, len(names), squeeze=False)[0]
    im = None
    for ax, name in zip(axes, names):
        xl, yl, tab = tables[name]
        shown = np.where(np.isfinite(tab), tab, np.nan)
        im = ax.imshow(shown, origin="lower", aspect="auto", cmap=cmap, vmin=vmin, vmax=vmax)
        for a in range(tab.shape[0]):
            for b in range(tab.shape[1]):
                val = tab[a, b]
                txt = "inf" if np.isinf(val) else ("" if np.isnan(val) else f"{val:.3g}")
                if np.isinf(val):
                    ax.add_patch(_hatch(b, a))
                shade = cmap((val - vmin) / (vmax - vmin)) if np.isfinite(val) else (0.8, 0.8, 0.8, 1.0)
                dark = 0.299 * shade[0] + 0.587 * shade[1] + 0.114 * shade[2] < 0.5
                ax.text(b, a, txt, ha="center", va="center", fontsize=7, color="w" if dark else "k")
        ax.set_xticks(range(len(xl)), xl, rotation=35 if wide or len(xl) > 6 else 0, ha="right" if wide else "center",
                      fontsize=8)
        ax.set_yticks(range(len(yl)), yl, fontsize=8)
        ax.set_xlabel(_factor_label(x_name))
        ax.set_ylabel(_factor_label(y_name))
        ax.set_title(name, fontsize=10)
    what = "success rate (%)" if metric == "success" else f"{statistic} of {_label(metric)}"
    fig.colorbar(im, ax=list(axes), label=what, shrink=0.9)
    fig.suptitle(title or what)
    fig.savefig(path, dpi=110)


def _hatch(b, a):
    from matplotlib.patches import Rectangle

    return Rectangle((b - 0.5, a - 0.5), 1, 1, fill=False, hatch="//", edgecolor="0.4", lw=0)


def _factor_label(name):
    """A readable axis label of a factor: its description up to the first
    comma or parenthesis, and its unit (``start_theta1_deg`` →
    "initial radial swing θ1(0) (deg)")."""
    f = FACTORS.get(name)
    if f is None:
        return name.replace("_", " ")
    text = f.doc.split(",")[0].split(" (")[0].split(":")[0].strip()
    return text if f.unit == "bool" else f"{text} ({f.unit})"


def swept_factors(sset, cfg=None) -> list:
    """Factors that take more than one value in the set, config order first."""
    order = list(cfg.factors) if cfg is not None else []
    order += [n for n in FACTORS if n not in order]
    return [n for n in order if np.unique(sset.columns[n]).size > 1]


def default_heatmaps(sset, cfg=None) -> list:
    """Heat maps drawn when the config names none: success rate and median
    peak swing over the first two swept factors (none with fewer than two)."""
    sw = swept_factors(sset, cfg)
    if len(sw) < 2:
        return []
    return [{"x": sw[0], "y": sw[1], "metric": "success", "statistic": "mean", "bins": 8},
            {"x": sw[0], "y": sw[1], "metric": "peak_swing_deg", "statistic": "median", "bins": 8}]


def write_all(cfg, sset, results, env_t, out) -> list:
    """All figures of a study into ``out``; returns their paths."""
    paths = []
    p = os.path.join(out, "swing_envelope.png")
    plot_swing_envelopes(env_t, {c: r["swing_envelope_deg"] for c, r in results.items()}, p,
                         cfg.envelope_percentiles, {c: r["failed"] > 0 for c, r in results.items()},
                         f"{cfg.name}: swing envelopes over {len(sset)} scenarios",
                         fail_time={c: np.where(r["failed"] > 0, r["fail_time_s"], np.inf) for c, r in results.items()})
    paths.append(p)
    if cfg.cdf:
        p = os.path.join(out, "cdf.png")
        plot_cdfs(results, cfg.cdf, p, f"{cfg.name}: distributions over {len(sset)} scenarios")
        paths.append(p)
    hms = cfg.heatmaps if cfg.heatmaps is not None else default_heatmaps(sset, cfg)
    for hm in hms:
        p = os.path.join(out, f"heatmap_{hm['metric']}_{hm['x']}_{hm['y']}.png")
        plot_heatmap(sset.columns[hm["x"]], sset.columns[hm["y"]], results, p, x_name=hm["x"], y_name=hm["y"],
                     metric=hm["metric"], statistic=hm["statistic"], bins=hm["bins"])
        paths.append(p)
    return paths
