"""The one timing harness of the benchmarks: first calls, then alternated repeats, then medians.

``time_alternating({name: fn}, repeats)`` calls each zero-argument ``fn`` once (its first
call, compilation included; ``first=False`` when the caller has warmed them already), then
``repeats`` rounds calling every one in turn, so that the shared machine's load drift hits
all of them alike.  Each ``fn`` must return only when its work is done (e.g. after
``jax.block_until_ready``)."""

from __future__ import annotations

import statistics
import time


def time_alternating(fns: dict, repeats: int, first: bool = True) -> dict:
    """{name: stats} for the callables ``fns`` (see the module docstring); stats: ``first_s``
    (None with ``first=False``), ``times_s`` and ``cpu_s`` (wall and process CPU time of each
    timed call, s), ``median_s``, ``min_s``, ``max_s`` (None when ``repeats`` is 0)."""
    out = {name: {"first_s": None, "times_s": [], "cpu_s": []} for name in fns}
    if first:
        for name, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            out[name]["first_s"] = time.perf_counter() - t0
    for _ in range(repeats):
        for name, fn in fns.items():
            c0, t0 = time.process_time(), time.perf_counter()
            fn()
            out[name]["times_s"].append(time.perf_counter() - t0)
            out[name]["cpu_s"].append(time.process_time() - c0)
    for s in out.values():
        t = s["times_s"]
        s.update(median_s=statistics.median(t) if t else None, min_s=min(t, default=None), max_s=max(t, default=None))
    return out


def time_one(fn, repeats: int, first: bool = True) -> dict:
    """``time_alternating`` of the one callable ``fn``: its stats."""
    return time_alternating({"fn": fn}, repeats, first)["fn"]
