"""Count JAX compilations through ``jax.monitoring`` (a test helper).

``/jax/core/compile/backend_compile_duration`` is recorded once per XLA
program JAX builds or loads, ``/jax/compilation_cache/cache_hits`` once per
program loaded from the persistent cache: programs - hits = programs really
compiled.  A stored program (``cranejax.common.stored``) loaded without
tracing fires neither: it counts as ``loaded``; ``stored``: those written.
``python tests/compile_events.py OUT.json ARGS...`` runs
``cranejax ARGS...`` in this process and writes the counts (and the seconds
each jitted function's programs took to build or load, and the command's
own wall and CPU seconds), with every
warning and every log line of level WARNING or above (JAX reports rejected
cache entries that way: JAX issue #38445), to OUT.json.
"""

from __future__ import annotations

import collections

import jax.monitoring

COUNTS = collections.Counter()
NAMES = collections.Counter()  # programs built or loaded, by the name of the jitted function
SECONDS = collections.Counter()  # their build (or load) seconds, by the same name
PROGRAM, HIT = "/jax/core/compile/backend_compile_duration", "/jax/compilation_cache/cache_hits"
LOADED, STORED = "/cranejax/stored_program/loaded", "/cranejax/stored_program/stored"  # cranejax.common.stored


def _on_event(event, **kwargs):
    COUNTS[event] += 1


def _on_duration(event, duration, **kwargs):
    COUNTS[event] += 1
    if event == PROGRAM:
        NAMES[kwargs.get("fun_name")] += 1
        SECONDS[kwargs.get("fun_name")] += duration


jax.monitoring.register_event_listener(_on_event)
jax.monitoring.register_event_duration_secs_listener(_on_duration)


def snapshot() -> dict:
    """{"programs": built or loaded so far, "hits": loaded from the cache,
    "loaded" and "stored": stored programs loaded and written, "names":
    {jitted function: programs}, "seconds": {jitted function: their build or
    load seconds, wall}}."""
    return {"programs": COUNTS[PROGRAM], "hits": COUNTS[HIT], "loaded": COUNTS[LOADED], "stored": COUNTS[STORED],
            "names": dict(NAMES), "seconds": dict(SECONDS)}


if __name__ == "__main__":
    import json
    import logging
    import sys
    import warnings

    records = []

    class _Keep(logging.Handler):
        def emit(self, record):
            records.append(f"{record.levelname} {record.name}: {record.getMessage()}")

    logging.captureWarnings(True)  # warnings.warn -> the py.warnings logger
    warnings.simplefilter("always")
    logging.getLogger().addHandler(_Keep(logging.WARNING))
    import time

    from cranejax.cli import main

    t0, c0 = time.perf_counter(), time.process_time()
    code = main(sys.argv[2:])
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    with open(sys.argv[1], "w") as fh:
        json.dump(dict(snapshot(), code=code, log=records, wall_s=wall, cpu_s=cpu), fh)
