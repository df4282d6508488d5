"""Throughput-vs-batch figure (log-log) from the benchmark records."""

from __future__ import annotations

from collections import defaultdict


def throughput(records: list, path) -> None:
    """Plot median steps/s (min as error bar) against batch, one line per (impl, dtype)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    lines = defaultdict(list)
    for r in records:
        if "median_steps_per_s" in r:  # timed (not skipped, no error)
            lines[(r["impl"], r["dtype"])].append(r)
    fig, ax = plt.subplots(figsize=(8, 6.2), layout="constrained")
    for (impl, dtype), rs in sorted(lines.items()):
        rs.sort(key=lambda r: r["batch"])
        b = [r["batch"] for r in rs]
        med = [r["median_steps_per_s"] for r in rs]
        low = [m - r["min_steps_per_s"] for m, r in zip(med, rs)]
        ax.errorbar(b, med, yerr=[low, [0] * len(low)], marker="o" if dtype == "float32" else "s",
                    ls="-" if dtype == "float32" else "--", capsize=3, label=f"{impl} ({dtype})")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("batch (scenarios)")
    ax.set_ylabel("throughput [scenario-steps / s]  (1 step = 1 ms RK4, closed loop)")
    ax.set_title("Crane closed-loop simulation throughput (median of repeats, bar to min)")
    ax.grid(True, which="both", alpha=0.3)
    if lines:  # below the axes: never over the data
        fig.legend(loc="outside lower center", ncol=3, fontsize=7, frameon=False)
    fig.savefig(path, dpi=120)
    plt.close(fig)
