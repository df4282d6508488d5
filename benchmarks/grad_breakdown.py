"""Where the time of a batched gradient goes: primal pass, per-period
bookkeeping, rematerialisation (with its residual stores) and the plant adjoint.

The objective is ``core_speed``'s (mean squared swing plus cable error over a
``--duration`` s rollout of ``--batch`` Exp. 1 scenarios, d/d all 18 gains).
Four programs are compiled ahead of time and then timed alternately, repeat by
repeat, in this one process, so that machine load hits them alike:

- ``forward``: the objective (F);
- ``gradient``: its gradient, as the simulator computes it (G);
- ``no_adjoint``: the gradient with the plant step's hand-written adjoint
  replaced by a trivial one (cotangents q̄ ← q̄', dq̄ ← dq̄' + h q̄', ū ← h dq̄') that still
  reads every residual the real one reads, so each control period is still
  rematerialised and its residuals stored.  G − this = the plant adjoint;
- ``no_residuals``: the same trivial adjoint without reading the residuals.
  Nothing in the backward pass then needs the plant's rematerialisation (the
  failure mask is saved, not recomputed), so XLA drops it: what this costs
  above F is the per-period bookkeeping of the backward pass (the
  controller's adjoint, the failure freeze, the cotangent accumulators, loop
  carries), and ``no_adjoint`` − this is the rematerialisation with its
  residual stores.

The parts add up to G by construction.  The two trivial variants give wrong
gradients on purpose (they are timing probes, traced inside
``cranejax.internal.swapped_adjoint`` only).  Timings on a
shared machine move by ±20 %; ``PJRT_NPROC=1`` (XLA:CPU's thread pool cut to
one thread) makes them steadier.  Compare numbers from the same run only.

    python -m benchmarks.grad_breakdown --batch 1024 --duration 0.5 --out DIR/grad_breakdown.json
"""

from __future__ import annotations

import argparse
import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)

from benchmarks import write_json  # noqa: E402  (after the path set-up above)
from benchmarks.timing import time_alternating  # noqa: E402


def _trivial_adjoint(read_residuals: bool):
    """A backward rule for ``cranejax.internal.swapped_adjoint``: cotangents
    q̄ ← q̄', dq̄ ← dq̄' + h q̄', ū ← h dq̄', reading every residual the real
    adjoint reads (or none)."""
    import jax
    import jax.numpy as jnp

    from cranejax.internal import sum_to

    def bwd(h, res, g):
        params, q, dq, u, token, T1, cores = res
        gq, gdq = g
        # 0·(sum of the residuals) keeps them alive without changing a value
        # XLA could fold away (0·x is not 0 for x = inf or nan)
        keep = 0.0 * (sum(sum(c) for c in cores) + sum(T1)) if read_residuals else 0.0
        G_q = tuple(sum_to(a + keep, qi) for a, qi in zip(gq, q))
        G_dq = tuple(sum_to(b + h * a + keep, vi) for a, b, vi in zip(gq, gdq, dq))
        G_u = tuple(sum_to(h * gdq[i] + keep, ui) for i, ui in enumerate(u))
        return jax.tree.map(jnp.zeros_like, params), G_q, G_dq, G_u, None

    return bwd


def measure(batch: int, duration: float, repeats: int) -> dict:
    import contextlib

    import jax
    import jax.numpy as jnp

    import cranejax as cj
    from benchmarks.core_speed import _batch, _objective
    from cranejax.internal import swapped_adjoint

    sc = _batch(batch)
    gains = jax.tree.map(lambda x: jnp.asarray(x, jnp.float32), cj.PAPER_GAINS)
    programs = {}
    variants = (("gradient", None), ("no_adjoint", _trivial_adjoint(True)), ("no_residuals", _trivial_adjoint(False)))
    for name, bwd in variants:
        # the simulator is traced anew with this variant's plant adjoint (the block clears JAX's caches)
        with swapped_adjoint(bwd) if bwd else contextlib.nullcontext():
            f, g = _objective(cj.simulate, sc, duration)
            if name == "gradient":
                programs["forward"] = f.lower(gains).compile()
            programs[name] = g.lower(gains).compile()
    outputs = {name: jax.block_until_ready(p(gains)) for name, p in programs.items()}  # the first calls
    # a probe that left the gradient unchanged was not patched in: its timing would be the gradient's
    changed = {name: any(bool(jnp.any(a != b)) for a, b in zip(jax.tree.leaves(outputs[name]),
                                                              jax.tree.leaves(outputs["gradient"])))
               for name in ("no_adjoint", "no_residuals")}
    t = time_alternating({name: lambda p=p: jax.block_until_ready(p(gains)) for name, p in programs.items()}, repeats,
                         first=False)
    med = {k: v["median_s"] for k, v in t.items()}
    F = med["forward"]
    parts = {
        "primal": F,
        "bookkeeping": med["no_residuals"] - F,
        "remat_and_residuals": med["no_adjoint"] - med["no_residuals"],
        "plant_adjoint": med["gradient"] - med["no_adjoint"],
    }
    return {"batch": batch, "duration_s": duration, "repeats": repeats, "backend": jax.default_backend(),
            "pjrt_nproc": os.environ.get("PJRT_NPROC"), "median_s": med, "min_s": {k: v["min_s"] for k, v in t.items()},
            "ratio_gradient_over_forward": med["gradient"] / F, "probe_changed_gradient": changed,
            "parts_s": parts, "parts_over_forward": {k: v / F for k, v in parts.items()}}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--batch", type=int, default=1024, help="scenarios")
    ap.add_argument("--duration", type=float, default=0.5, help="simulated time, s")
    ap.add_argument("--repeats", type=int, default=9, help="timed calls of each program")
    ap.add_argument("--out", help="JSON output path")
    a = ap.parse_args(argv)
    res = measure(a.batch, a.duration, a.repeats)
    m, p = res["median_s"], res["parts_over_forward"]
    print(f"B={a.batch}, {a.duration} s: forward {1e3 * m['forward']:.1f} ms, gradient {1e3 * m['gradient']:.1f} ms "
          f"(ratio {res['ratio_gradient_over_forward']:.2f}); trivial plant adjoint {1e3 * m['no_adjoint']:.1f} ms, "
          f"and without residuals {1e3 * m['no_residuals']:.1f} ms")
    print("in forwards: primal {primal:.2f} + bookkeeping {bookkeeping:.2f} + rematerialisation with residual "
          "stores {remat_and_residuals:.2f} + plant adjoint {plant_adjoint:.2f}".format(**p))
    if a.out:
        write_json(a.out, res)
    return 0


if __name__ == "__main__":
    sys.exit(main())
