"""Timing loop, checks and output of the benchmark (``python -m benchmarks``).

Throughput = batch x plant steps / wall seconds, one step = one 1 ms RK4 step of one
scenario in closed loop; the first call (compile / warm-up) is timed separately as
``compile_s`` and excluded.  Results go to OUT/bench.json and OUT/throughput.png.
"""

from __future__ import annotations

import contextlib
import json
import os
import statistics
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import machine, write_json
from .registry import BIG, REGISTRY, Skip
from .scenario import DT, SUBSTEPS, exp1_batch, n_periods

BATCHES = (1, 64, 1024, 4096, 16384)


@dataclass
class Settings:
    """What to run: batch sizes, dtypes, repeats, per-case time budget [s]."""

    batches: tuple = BATCHES
    dtypes: tuple = ("float32", "float64")
    repeats: int = 5
    min_repeats: int = 3
    repeat_budget_s: float = 15.0   # stop repeating (after min_repeats) past this
    case_budget_s: float = 60.0     # timed calls slower than this cap larger batches
    case_timeout_s: float = 150.0   # a case silent this long is killed (isolate only)
    isolate: bool = True            # each (impl, dtype) in a child process
    quick: bool = False
    impls: tuple | None = None      # None = all registered
    jax_batches: tuple | None = None  # batches for JAX impls (compile per shape); None = all
    jax_dtypes: tuple | None = None   # dtypes for JAX impls; None = dtypes
    mujoco_check: bool = True
    flops: bool = True

    def duration_s(self, batch: int) -> float:
        """Simulated seconds per rollout: long for small batches, about 256 scenario-s of
        work for large ones, never over 2 s (the frictionless sampled-data Exp. 1 loop
        with the paper's gains diverges, NaN, at about 3.4 s)."""
        if self.quick:
            return 0.02
        return min(2.0, max(0.05, 256.0 / batch))


QUICK = Settings(batches=(1, 4), dtypes=("float32", "float64"), repeats=2, min_repeats=2,
                 case_budget_s=30.0, quick=True, jax_batches=(4,), jax_dtypes=("float32",),
                 isolate=False)


def _x64(dtype):
    try:
        import jax
        return jax.enable_x64(dtype == "float64")
    except Exception:   # pragma: no cover
        return contextlib.nullcontext()


def _block(out):
    if hasattr(out, "block_until_ready"):
        out.block_until_ready()
    return np.asarray(out)


_REF_CACHE: dict = {}


def _numpy_reference(duration_s: float) -> np.ndarray:
    """Final q (5,) of one Exp. 1 scenario, float64 NumPy sampled-data loop (cached)."""
    if duration_s not in _REF_CACHE:
        from . import numpy_impl
        _REF_CACHE[duration_s] = numpy_impl.rollout_numpy(
            *exp1_batch(1, np.float64), n_periods(duration_s))[0][0]
    return _REF_CACHE[duration_s]


def time_case(impl, batch: int, dtype: str, s: Settings) -> dict:
    """Time one (impl, batch, dtype); returns its record: ``skipped`` with a
    reason when the implementation raised ``Skip`` (not installed, too large),
    ``error`` with the exception when it failed otherwise (the run goes on;
    the smoke tests fail on any ``error`` record)."""
    dur = s.duration_s(batch)
    n_steps = n_periods(dur) * SUBSTEPS
    rec = {"impl": impl.name, "dtype": dtype, "batch": batch, "n_steps": n_steps,
           "duration_s": n_steps * DT, "note": impl.note, "closed_loop": impl.closed_loop,
           "sampled_data": impl.sampled}
    try:
        with _x64(dtype):
            t0 = time.perf_counter()
            fn, args = impl.make(batch, dur, dtype)
            t1 = time.perf_counter()
            q = _block(fn(*args))
            t2 = time.perf_counter()
            walls = []
            while len(walls) < s.repeats:
                t = time.perf_counter()
                _block(fn(*args))
                walls.append(time.perf_counter() - t)
                if len(walls) >= s.min_repeats and sum(walls) > s.repeat_budget_s:
                    break
    except Skip as exc:
        return {**rec, "skipped": True, "reason": str(exc)}
    except Exception as exc:
        return {**rec, "error": f"{type(exc).__name__}: {exc}"}
    rates = [batch * n_steps / w for w in walls]
    rec.update(setup_s=t1 - t0, compile_s=max(0.0, (t2 - t1) - statistics.median(walls)),
               first_call_s=t2 - t1, wall_s=walls, repeats=len(walls),
               median_steps_per_s=statistics.median(rates), min_steps_per_s=min(rates),
               max_steps_per_s=max(rates), finite_fraction=float(np.isfinite(q).all(1).mean()))
    if impl.closed_loop:
        rec["max_abs_err_vs_numpy_f64"] = float(np.abs(q - _numpy_reference(dur)).max())
    return rec


def group_cases(name: str, dtype: str, batches: tuple, s: Settings):
    """Yield the records of one (impl, dtype) over ``batches``, smallest first; after a
    skip or an over-budget case the larger batches are recorded skipped with the reason."""
    impl = REGISTRY[name]
    cap, reason = impl.max_batch[dtype] or BIG, None
    for batch in batches:
        if s.quick and not impl.quick:
            reason = "skipped in --quick mode (compile takes ~30 s per shape)"
        elif batch > cap:
            reason = reason or f"not run above batch {cap} for {dtype}: {impl.cap_reason}"
        if reason:
            yield {"impl": name, "dtype": dtype, "batch": batch, "skipped": True,
                   "reason": reason, "note": impl.note}
            continue
        rec = time_case(impl, batch, dtype, s)
        took = sum(rec.get("wall_s", []))    # timed calls only: compile is not held against it
        if rec.get("skipped"):
            reason = rec["reason"]       # same reason for the larger sizes
        elif took > s.case_budget_s:
            reason = (f"batch {batch}: timed calls took {took:.0f} s > budget "
                      f"{s.case_budget_s:.0f} s; larger sizes skipped")
        yield rec


def _group_worker(queue, name, dtype, batches, s, refs):
    """Child-process body: put each record of the group on ``queue``, then None."""
    _REF_CACHE.update(refs)
    for rec in group_cases(name, dtype, batches, s):
        queue.put(rec)
    queue.put(None)


def _isolated(name, dtype, batches, s: Settings):
    """``group_cases`` in a spawned child, so a hung case (e.g. jaxlib 0.10.2's batched
    LAPACK deadlock on 2 cores) is killed after ``s.case_timeout_s`` and recorded."""
    import multiprocessing as mp

    ctx = mp.get_context("spawn")
    queue = ctx.Queue()
    proc = ctx.Process(target=_group_worker, args=(queue, name, dtype, batches, s, dict(_REF_CACHE)),
                       daemon=True)
    proc.start()
    pending = list(batches)
    try:
        while pending:
            try:
                rec = queue.get(timeout=s.case_timeout_s)
            except Exception:   # queue.Empty: the case hung or the child died
                why = ("no result" if proc.is_alive() else f"child exited {proc.exitcode}")
                note = REGISTRY[name].note
                yield {"impl": name, "dtype": dtype, "batch": pending[0], "skipped": True,
                       "note": note, "reason": f"hung: {why} after {s.case_timeout_s:.0f} s "
                       "(killed)"}
                for b in pending[1:]:
                    yield {"impl": name, "dtype": dtype, "batch": b, "skipped": True,
                           "note": note, "reason": f"not run: batch {pending[0]} hung"}
                return
            if rec is None:
                return
            pending.remove(rec["batch"])
            yield rec
    finally:
        if proc.is_alive():
            proc.kill()
        proc.join(5)


def run_cases(s: Settings, log=print) -> list:
    """All (impl, dtype, batch) cases in ``s``; slow peers are capped and recorded skipped."""
    records = []
    for b in s.batches:                  # consistency references, computed once here
        _numpy_reference(s.duration_s(b))
    for name in s.impls or tuple(REGISTRY):
        impl = REGISTRY[name]
        dtypes = (s.jax_dtypes if impl.jax else None) or s.dtypes
        batches = (s.jax_batches if impl.jax else None) or s.batches
        for dtype in (d for d in dtypes if d in impl.max_batch):
            cases = _isolated if s.isolate else group_cases
            for rec in cases(name, dtype, tuple(batches), s):
                records.append(rec)
                log(_fmt(rec))
    return records


def _fmt(r: dict) -> str:
    head = f"{r['impl']:>26s} {r['dtype']:>8s} B={r['batch']:<6d}"
    if r.get("skipped"):
        return f"{head} skipped: {r['reason']}"
    err = r.get("max_abs_err_vs_numpy_f64")
    err = "" if err is None else f" err={err:.1e}"
    return (f"{head} {r['median_steps_per_s']:12.4g} steps/s (min {r['min_steps_per_s']:.4g},"
            f" {r['repeats']} reps) compile {r['compile_s']:.2f} s{err}")


def checks(s: Settings) -> dict:
    """MuJoCo model checks: cargo kinematics and open-loop agreement with the Lagrangian."""
    from . import mujoco_impl

    if not s.mujoco_check:
        return {"mujoco": {"skipped": True, "reason": "disabled"}}
    if mujoco_impl.mujoco is None:
        return {"mujoco": {"skipped": True, "reason": f"mujoco not installed: "
                                                      f"{mujoco_impl.IMPORT_ERROR}"}}
    return {"mujoco": {
        "cargo_position_max_abs_m": mujoco_impl.cargo_position_error(),
        "openloop_vs_lagrangian_max_abs": mujoco_impl.agreement_vs_lagrangian(2.0),
        "what": "max |q_mujoco - q_lagrangian| over 2 s of 1 ms steps and the 5 coordinates, "
                "float64, same open-loop inputs (benchmarks.mujoco_impl.check_inputs), "
                "Lagrangian = reference_jax (autodiff) integrated by RK4 at 1 ms",
    }}


def add_ceiling(records: list, counts: dict, peaks: dict) -> None:
    """Add flops_per_step (closed-form yardstick) and fraction_of_peak to timed records."""
    fps = counts["closed_form"]["flops_per_step"]
    for r in records:
        if not r.get("skipped"):
            r["flops_per_step"] = fps
            r["fraction_of_peak"] = r["median_steps_per_s"] * fps / peaks[r["dtype"]]["peak_flops"]


def run(out: str | os.PathLike, s: Settings = Settings(), log=print) -> dict:
    """Run everything, write OUT/bench.json and OUT/throughput.png; returns the JSON dict."""
    from . import flops, plot

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    result = {"machine": machine.info(), "quick": s.quick,
              "settings": {"batches": list(s.batches), "dtypes": list(s.dtypes),
                           "repeats": s.repeats, "step": "one 1 ms RK4 plant step of one "
                           "scenario, closed loop (controller every 5 ms, zero-order hold)",
                           "scenario": "Exp. 1 replicated over the batch"}}
    log("checks ...")
    result["checks"] = checks(s)
    log(json.dumps(result["checks"]))
    result["records"] = run_cases(s, log)
    peaks = {d: flops.peak_flops(d) for d in ("float32", "float64")}
    if s.flops:
        counts = flops.flop_counts() if not s.quick else {
            "closed_form": flops.count_period(_closed_form_accel()),
            "method": "quick mode: closed-form count only; see benchmarks/flops.py"}
        add_ceiling(result["records"], counts, peaks)
        result["flops"] = {"per_scenario_step": counts, "peak": peaks}
    result["total_s"] = time.perf_counter() - t0
    result["loadavg_at_end"] = list(os.getloadavg()) if hasattr(os, "getloadavg") else None
    write_json(out / "bench.json", result)
    plot.throughput(result["records"], out / "throughput.png")
    log(f"wrote {out / 'bench.json'} and {out / 'throughput.png'} in {result['total_s']:.0f} s")
    return result


def _closed_form_accel():
    import jax.numpy as jnp

    from . import closed_form
    return lambda q, dq, u: closed_form.accel(jnp, q, dq, u)
