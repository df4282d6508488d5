"""Count the work XLA actually executes per plant step, forward and gradient.

Compiles the objective of ``core_speed.gradient`` (mean squared swing plus
cable error, d/d all gains) for one batch size and horizon, then walks the
optimised HLO text of the forward and of the gradient:

- *elementwise ops*: arithmetic instructions (add, multiply, divide, sin, …)
  inside every fusion, each counted once per execution, i.e. multiplied by
  the trip counts of the while loops around it (XLA annotates them);
- *kernels*: top-level instructions executed (fusions, copies, conditionals
  and their branch bodies), weighted the same way.

Both are per scenario-element and per plant step (divided by
``duration / dt`` and by the number of cache tiles run one after the other).
A count is deterministic (no timing): it says how much work the gradient
does against the forward, which the timed ratio of ``core_speed`` then
reflects through the machine's noise.

    python -m benchmarks.hlo_ops --batch 1024 --duration 0.1 [--friction] --out DIR/hlo_ops.json

``--friction`` counts the same objective on the plant with the paper's
friction (the IMEX step of ``cranejax.sim.friction``).
"""

from __future__ import annotations

import argparse
import os
import re
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)

from benchmarks import write_json

ARITH = {"add", "subtract", "multiply", "divide", "negate", "sine", "cosine", "tanh", "abs", "sqrt", "rsqrt",
         "exponential", "log", "power", "maximum", "minimum", "select", "compare"}
_FREE = {"tuple", "get-tuple-element", "parameter", "constant", "bitcast"}


def _computations(text: str):
    comps, cur = {}, None
    for line in text.split("\n"):
        m = re.match(r"^(?:ENTRY )?%?([\w.\-]+) .*\{$", line)
        if m and not line.startswith(" "):
            cur = m.group(1)
            comps[cur] = []
        elif cur and line.startswith("  "):
            comps[cur].append(line)
    entry = re.search(r"^ENTRY %?([\w.\-]+)", text, re.MULTILINE).group(1)
    return comps, entry


def _opcode(line: str):
    i = line.find(" = ")
    if i < 0:
        return None
    rest = line[i + 3:]
    if rest.startswith("("):  # a tuple type: skip to its closing parenthesis
        depth = 0
        for j, ch in enumerate(rest):
            depth += (ch == "(") - (ch == ")")
            if depth == 0:
                break
        rest = rest[j + 1:].lstrip()
    else:
        rest = rest.split(" ", 1)[1] if " " in rest else rest
    m = re.match(r"([a-z][\w\-]*)\(", rest)
    return m.group(1) if m else None


def executed(text: str) -> tuple[int, int]:
    """(elementwise ops, kernels) executed by an optimised HLO module."""
    comps, entry = _computations(text)

    def fused(c):
        n = 0
        for line in comps.get(c, []):
            op = _opcode(line)
            if op == "fusion":
                n += fused(re.search(r"calls=%([\w.\-]+)", line).group(1))
            elif op in ARITH:
                n += 1
        return n

    memo = {}

    def run(c):
        if c in memo:
            return memo[c]
        ops = kernels = 0
        for line in comps.get(c, []):
            op = _opcode(line)
            if op is None or op in _FREE:
                continue
            if op == "while":
                body = re.search(r"body=%([\w.\-]+)", line).group(1)
                trip = re.search(r'"n":"(\d+)"', line)
                n = int(trip.group(1)) if trip else 1
                o, k = run(body)
                ops, kernels = ops + n * o, kernels + n * k
            elif op == "conditional":
                branch = re.search(r"branch_computations=\{%([\w.\-]+)", line) or re.search(r"true_computation=%([\w.\-]+)", line)
                o, k = run(branch.group(1)) if branch else (0, 0)
                ops, kernels = ops + o, kernels + 1 + k
            elif op == "fusion":
                ops, kernels = ops + fused(re.search(r"calls=%([\w.\-]+)", line).group(1)), kernels + 1
            elif op == "call":
                o, k = run(re.search(r"to_apply=%([\w.\-]+)", line).group(1))
                ops, kernels = ops + o, kernels + k
            else:
                ops, kernels = ops + (op in ARITH), kernels + 1
        memo[c] = (ops, kernels)
        return memo[c]

    return run(entry)


def measure(batch: int, duration: float, friction: bool = False) -> dict:
    import jax
    import jax.numpy as jnp

    import cranejax as cj
    from benchmarks.core_speed import DT, _batch, _objective
    from cranejax.internal import sharding

    sc = _batch(batch)
    if friction:  # the same scenarios on the plant with the paper's friction
        import numpy as np

        sc = cj.stack_scenarios([cj.scenario(plant=cj.CraneParams(m_c=float(m), friction=cj.PAPER_FRICTION))
                                 for m in np.linspace(0.5, 2.0, batch)])
    gains = jax.tree.map(lambda x: jnp.asarray(x, jnp.float32), cj.PAPER_GAINS)
    f, g = _objective(cj.simulate, sc, duration)
    tiles = max(1, -(-batch // (sharding.tile_size(batch) or batch)))
    per = round(duration / DT) * tiles  # plant steps executed per scenario-element
    fo, fk = executed(f.lower(gains).compile().as_text())
    go, gk = executed(g.lower(gains).compile().as_text())
    return {"batch": batch, "duration_s": duration, "friction": friction, "tiles": tiles, "backend": jax.default_backend(),
            "forward_ops_per_step": fo / per, "gradient_ops_per_step": go / per, "ops_ratio": go / fo,
            "forward_kernels_per_step": fk / per, "gradient_kernels_per_step": gk / per}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--batch", type=int, default=1024, help="scenarios")
    ap.add_argument("--duration", type=float, default=0.1, help="simulated time, s (the count is per step)")
    ap.add_argument("--friction", action="store_true", help="the plant with cranejax.PAPER_FRICTION")
    ap.add_argument("--out", help="JSON output path")
    a = ap.parse_args(argv)
    res = measure(a.batch, a.duration, a.friction)
    print(f"B={res['batch']}: forward {res['forward_ops_per_step']:.0f} ops and {res['forward_kernels_per_step']:.0f} "
          f"kernels per step; gradient {res['gradient_ops_per_step']:.0f} ops and "
          f"{res['gradient_kernels_per_step']:.0f} kernels per step; ops ratio {res['ops_ratio']:.2f}")
    if a.out:
        write_json(a.out, res)
    return 0


if __name__ == "__main__":
    sys.exit(main())
