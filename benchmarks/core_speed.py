"""Speed of the cranejax core, optionally against an earlier revision of it.

    python benchmarks/core_speed.py --out DIR [--quick] [--baseline-rev REV]

writes ``DIR/core_speed.json`` and prints a summary.  Everything is measured in
one run, on this machine, so that the ratios are meaningful even when other
jobs load it (the load average is recorded before and after):

- forward throughput, float32, Exp. 1 scenarios (cargo masses spread over
  0.5–2 kg), for B = 1, 64, 1024, 4096, 16384: ``cranejax.simulate`` ("new");
  median and best of the repeats, compilation excluded and reported
  separately.  One scenario-step = one 1 ms plant RK4 step of one scenario in
  closed loop (controller every 5 ms, zero-order hold), records every 10 ms;
- gradient / forward time of a batched objective (mean squared swing plus
  cable-length error over the recorded samples, w.r.t. all 18 gains) at
  B = 512 and 1024 over a short horizon, with the compiled programs'
  temporary memory;
- first-call time of a 30 s single-scenario ``simulate`` in a fresh process
  (import excluded), and the steady-state time of the same call;
- 1 vs 2 host devices (``XLA_FLAGS=--xla_force_host_platform_device_count``),
  each in its own subprocess, same batch and duration;
- flops per scenario-step and the fraction of the machine's ceiling (see
  ``flop_counts``).

``--baseline-rev REV`` (a git revision of this repository, e.g. ``3088e87``,
the core before the performance work of issue 4) also times that revision's
``cranejax.simulate`` ("baseline"): it is checked out with ``git worktree
add`` into a temporary folder and run in subprocesses with that tree on
``PYTHONPATH``, right after the current core's timings (forward, gradient at
the largest batch, first call); the worktree is removed at the end.  Without
it the JSON has no baseline rows.

``--quick`` shrinks every size so the script finishes in well under a minute
(used by the smoke test); its numbers are not meaningful.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import re
import shutil
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)
from benchmarks import write_json  # noqa: E402  (after the path set-up above)
from benchmarks.timing import time_alternating, time_one  # noqa: E402

DT = 1e-3
#: Settings of a full and a --quick run: name -> (full, quick).  grad_batches: a baseline at the last only.
SETTINGS = {
    "batches": ((1, 64, 1024, 4096, 16384), (1, 64)),
    "durations": ({1: 10.0, 64: 2.0, 1024: 1.0, 4096: 0.5, 16384: 0.25}, {1: 0.1, 64: 0.05}),
    "repeats": (5, 2),
    "grad_batches": ((512, 1024), (32,)),
    "grad_duration": (0.5, 0.05),
    "grad_repeats": (5, 2),
    "devices_batch": (4096, 128),
    "devices_duration": (0.5, 0.05),
    "compile_duration": (30.0, 0.5),
    "flops_batch": (4096, 64),
}
FULL = {k: v[0] for k, v in SETTINGS.items()}
QUICK = {k: v[1] for k, v in SETTINGS.items()}


# ---------------------------------------------------------------- helpers


#: Which core this process times: "new" (this tree), or "baseline" in a
#: worker started with ``--baseline-rev``'s tree first on ``sys.path``.
IMPL = "new"


def _simulate():
    import cranejax as cj

    return cj.simulate


def baseline_tree(rev: str, parent: str) -> str:
    """Check out revision ``rev`` of this repository into ``parent``/tree
    (``git worktree add --detach``); returns that folder."""
    path = os.path.join(parent, "tree")
    res = subprocess.run(["git", "-C", ROOT, "worktree", "add", "--detach", path, rev], capture_output=True, text=True)
    if res.returncode != 0:
        why = (res.stderr.strip().splitlines() or ["git worktree add failed"])[-1]
        print(f"core_speed.py: error: --baseline-rev {rev}: not a revision of this repository ({why})", file=sys.stderr)
        raise SystemExit(2)
    return path


def remove_tree(path: str) -> None:
    subprocess.run(["git", "-C", ROOT, "worktree", "remove", "--force", path], capture_output=True, text=True)


def _batch(n):
    """``n`` Exp. 1 scenarios with cargo masses spread over 0.5–2 kg (a single
    ``Scenario`` for n = 1)."""
    import numpy as np

    import cranejax as cj

    if n == 1:
        return cj.scenario()
    return cj.stack_scenarios([cj.scenario(m_c=float(m)) for m in np.linspace(0.5, 2.0, n)])


def _block(tree):
    import jax

    return jax.block_until_ready(tree)


def _stats(t, steps):
    """The throughput of ``benchmarks.timing`` stats ``t`` over ``steps`` plant steps."""
    return {
        "repeats": len(t["times_s"]),
        "median_s": t["median_s"],
        "min_s": t["min_s"],
        "median_steps_per_s": steps / t["median_s"],
        "max_steps_per_s": steps / t["min_s"],
    }


def machine_info() -> dict:
    """CPU model, core count, clock and the float32 peak used for the ceiling."""
    import jax

    model, mhz = platform.processor() or "unknown", None
    try:
        with open("/proc/cpuinfo") as fh:
            text = fh.read()
        m = re.search(r"model name\s*:\s*(.+)", text)
        model = m.group(1).strip() if m else model
        m = re.search(r"cpu MHz\s*:\s*([\d.]+)", text)
        mhz = float(m.group(1)) if m else None
        avx512 = "avx512f" in text
    except OSError:
        avx512 = False
    if mhz is None:
        try:
            out = subprocess.run(["lscpu"], capture_output=True, text=True).stdout
            m = re.search(r"CPU max MHz:\s*([\d.]+)", out) or re.search(r"CPU MHz:\s*([\d.]+)", out)
            mhz = float(m.group(1)) if m else None
        except OSError:
            pass
    cores = os.cpu_count() or 1
    lanes = 16 if avx512 else 8
    flop_per_cycle = 2 * lanes  # one fused multiply-add per cycle and core, float32
    peak = cores * (mhz or 0.0) * 1e6 * flop_per_cycle
    return {
        "cpu": model,
        "cores": cores,
        "clock_mhz": mhz,
        "avx512": avx512,
        "float32_flop_per_cycle_per_core": flop_per_cycle,
        "peak_float32_flops": peak,
        "peak_note": "cores × clock × (2 × SIMD lanes) float32 flop/cycle: one FMA per cycle and core, "
                     "no second FMA port, no turbo — the ceiling the issue asks for",
        "python": platform.python_version(),
        "jax": jax.__version__,
        "devices": [str(d) for d in jax.devices()],
        "xla_flags": os.environ.get("XLA_FLAGS", ""),
    }


# ---------------------------------------------------------------- forward


def forward_rows(cfg) -> list:
    """Throughput of this process's core (``IMPL``) for each batch size."""
    import cranejax as cj

    sim = _simulate()
    ctrl = cj.AdaptiveController()
    rows = []
    for B in cfg["batches"]:
        dur = cfg["durations"][B]
        batch = _batch(B)
        steps = B * round(dur / DT)
        t = time_one(lambda: _block(sim(ctrl, batch, duration=dur).q), cfg["repeats"])
        first, st = t["first_s"], _stats(t, steps)
        rows.append({
            "impl": IMPL, "dtype": "float32", "batch": B, "duration_s": dur, "steps": steps,
            "first_call_s": first, "compile_s_est": max(first - st["median_s"], 0.0), **st,
        })
        print(f"  B={B:6d}: {IMPL} {st['median_steps_per_s']:.3g} steps/s (best {st['max_steps_per_s']:.3g}); "
              f"first call {first:.1f} s", flush=True)
    return rows


def forward(cfg, quick, tree=None) -> list:
    """Forward throughput of the current core, then of the baseline tree (if any)."""
    rows = forward_rows(cfg)
    if tree:
        base = _spawn({"kind": "forward", "quick": quick, "tree": tree})
        for b in base:
            n = next(r for r in rows if r["batch"] == b["batch"])
            print(f"  B={b['batch']:6d}: baseline {b['median_steps_per_s']:.3g} steps/s; "
                  f"new ×{n['median_steps_per_s'] / b['median_steps_per_s']:.1f}", flush=True)
        rows += base
    return rows


# ---------------------------------------------------------------- gradient


def _objective(sim, batch, dur):
    """(jitted objective, jitted gradient) of the mean squared swing plus
    cable error over a ``dur`` s rollout of ``batch``, d/d(all gains)."""
    import jax
    import jax.numpy as jnp

    import cranejax as cj

    def loss(g):
        tr = sim(cj.AdaptiveController(gains=g), batch, duration=dur)
        return jnp.mean(tr.q[..., 3] ** 2 + tr.q[..., 4] ** 2) + jnp.mean((tr.q[..., 2] - tr.target[:, None, 2]) ** 2)

    return jax.jit(loss), jax.jit(jax.grad(loss))


def _forward_and_gradient(f, g, x, repeats):
    """``benchmarks.timing`` stats of ``f(x)`` and ``g(x)``, alternated: {"forward": …, "gradient": …}."""
    return time_alternating({"forward": lambda: _block(f(x)), "gradient": lambda: _block(g(x))}, repeats)


def gradient(cfg, quick, tree=None) -> list:
    """Gradient / forward time of a batched objective for each of
    ``grad_batches`` (the baseline tree, if any, at the largest only)."""
    out = gradient_rows(cfg, cfg["grad_batches"])
    if tree:
        out += _spawn({"kind": "gradient", "quick": quick, "tree": tree, "batches": cfg["grad_batches"][-1:]})
    return out


def gradient_rows(cfg, batches) -> list:
    """Gradient / forward time of this process's core for each of ``batches``,
    forward and gradient alternated."""
    import jax
    import jax.numpy as jnp

    import cranejax as cj

    dur = cfg["grad_duration"]
    gains = jax.tree.map(lambda x: jnp.asarray(x, jnp.float32), cj.PAPER_GAINS)
    out = []
    name = IMPL
    for B in batches:
        sim, batch = _simulate(), _batch(B)

        f, g = _objective(sim, batch, dur)
        t = _forward_and_gradient(f, g, gains, cfg["grad_repeats"])
        tf, tg, cg = t["forward"], t["gradient"], t["gradient"]["first_s"]
        mem = {}
        for key, fn in (("forward", f), ("gradient", g)):
            try:
                ma = fn.lower(gains).compile().memory_analysis()
                mem[key] = int(getattr(ma, "temp_size_in_bytes", 0))
            except Exception:  # memory analysis is optional in some backends
                mem[key] = None
        row = {
            "impl": name, "batch": B, "duration_s": dur, "objective": "mean swing² + cable error², d/d(all gains)",
            "forward_median_s": tf["median_s"], "forward_min_s": tf["min_s"],
            "gradient_median_s": tg["median_s"], "gradient_min_s": tg["min_s"],
            "ratio_median": tg["median_s"] / tf["median_s"], "ratio_min": tg["min_s"] / tf["min_s"],
            "forward_first_call_s": tf["first_s"], "gradient_first_call_s": cg,
            "temp_bytes": mem,
        }
        out.append(row)
        print(f"  B={B} {name}: gradient/forward = {row['ratio_median']:.2f} (best {row['ratio_min']:.2f}); "
              f"gradient compiles in {cg:.1f} s, temp memory {mem['gradient'] and mem['gradient'] / 1e6:.1f} MB", flush=True)
    return out


# ---------------------------------------------------------------- subprocess workers


def _worker_compile(duration):
    """First call of a single-scenario run in this fresh process."""
    t0 = time.perf_counter()
    import cranejax as cj  # noqa: F401

    sim = _simulate()
    t_import = time.perf_counter() - t0
    sc, ctrl = cj.scenario(), cj.AdaptiveController()
    t = time_one(lambda: _block(sim(ctrl, sc, duration=duration).q), 3)
    return {"impl": IMPL, "duration_s": duration, "import_s": t_import, "first_call_s": t["first_s"],
            "steady_call_s": t["min_s"], "compile_s_est": t["first_s"] - t["min_s"]}


def _worker_devices(batch, duration, repeats):
    import jax

    import cranejax as cj

    ctrl, sc = cj.AdaptiveController(), _batch(batch)
    last = {}  # the latest run's q, for its sharding
    t = time_one(lambda: last.update(q=_block(cj.simulate(ctrl, sc, duration=duration).q)), repeats)
    st = _stats(t, batch * round(duration / DT))
    # the gradient of the objective of ``gradient`` (same batch), alternated with its forward
    gains = jax.tree.map(lambda x: jax.numpy.asarray(x, jax.numpy.float32), cj.PAPER_GAINS)
    fg = _forward_and_gradient(*_objective(cj.simulate, sc, duration), gains, repeats)
    grad = {"forward_median_s": fg["forward"]["median_s"], "gradient_median_s": fg["gradient"]["median_s"]}
    grad["ratio_median"] = grad["gradient_median_s"] / grad["forward_median_s"]
    return {"devices": len(jax.devices()), "batch": batch, "duration_s": duration, "first_call_s": t["first_s"],
            "cpu_over_wall": sum(t["cpu_s"]) / sum(t["times_s"]), "sharding": str(last["q"].sharding), **st, "gradient": grad}


def _spawn(args, env_extra=None):
    env = dict(os.environ)
    env.pop("XLA_FLAGS", None)
    env.update(env_extra or {})
    env["PYTHONPATH"] = args.get("tree") or env.get("PYTHONPATH") or ROOT
    res = subprocess.run([sys.executable, os.path.abspath(__file__), "--worker", json.dumps(args)],
                         capture_output=True, text=True, env=env, cwd=ROOT)
    lines = [l for l in res.stdout.splitlines() if l.startswith(("{", "["))]
    if res.returncode != 0 or not lines:
        raise RuntimeError(f"worker {args} failed:\n{res.stdout}\n{res.stderr}")
    return json.loads(lines[-1])


def compile_times(cfg, tree=None) -> list:
    out = [_spawn({"kind": "compile", "duration": cfg["compile_duration"], "tree": t}) for t in [None] + [tree] * bool(tree)]
    for r in out:
        print(f"  {r['impl']}: first call of a {r['duration_s']:g} s single run {r['first_call_s']:.1f} s "
              f"(≈{r['compile_s_est']:.1f} s compile), steady {r['steady_call_s'] * 1e3:.0f} ms", flush=True)
    return out


def devices(cfg) -> dict:
    """1 vs 2 host devices, alternated twice to average out load drift."""
    runs = {1: [], 2: []}
    for _ in range(2):
        for n in (1, 2):
            runs[n].append(
                _spawn(
                    {
                        "kind": "devices",
                        "batch": cfg["devices_batch"],
                        "duration": cfg["devices_duration"],
                        "repeats": cfg["repeats"],
                    },
                    {"XLA_FLAGS": f"--xla_force_host_platform_device_count={n}"},
                )
            )
    best = {n: max(r["median_steps_per_s"] for r in runs[n]) for n in runs}
    grad = {n: min(r["gradient"]["gradient_median_s"] for r in runs[n]) for n in runs}
    ratio = {n: min(r["gradient"]["ratio_median"] for r in runs[n]) for n in runs}
    out = {"runs": runs, "speedup_2_over_1": best[2] / best[1], "gradient_speedup_2_over_1": grad[1] / grad[2],
           "gradient_over_forward": ratio}
    print(f"  B={cfg['devices_batch']}: 1 device {best[1]:.3g} steps/s, 2 devices {best[2]:.3g} steps/s, "
          f"×{out['speedup_2_over_1']:.2f} (cpu/wall {runs[1][-1]['cpu_over_wall']:.2f} vs {runs[2][-1]['cpu_over_wall']:.2f}); "
          f"gradient {grad[1]:.3f} s vs {grad[2]:.3f} s, ×{out['gradient_speedup_2_over_1']:.2f} "
          f"(gradient/forward {ratio[1]:.2f} and {ratio[2]:.2f})", flush=True)
    return out


# ---------------------------------------------------------------- flops


_ARITH = {"add", "sub", "mul", "div", "neg", "max", "min", "abs", "sign", "select_n", "integer_pow", "square",
          "add_any", "exp", "log", "tanh", "sqrt", "rsqrt", "pow"}
_TRANS = {"sin", "cos", "atan", "atan2", "tan", "exp", "log", "tanh", "sqrt", "rsqrt", "pow"}


def _jaxpr_counts(jaxpr):
    """Elementwise arithmetic and transcendental equations of a jaxpr (one per
    output element: run on unbatched scalars), recursing into sub-jaxprs."""
    flops = trans = 0
    for eqn in jaxpr.eqns:
        name = eqn.primitive.name
        size = 1
        for v in eqn.outvars:
            aval = getattr(v, "aval", None)
            if aval is not None and hasattr(aval, "shape"):
                size = max(size, int(math.prod(aval.shape)))
        if name in _TRANS:
            trans += size
        elif name in _ARITH:
            flops += size
        for sub in _subjaxprs(eqn):
            f, t = _jaxpr_counts(sub)
            if name == "cond":  # both branches are the identity (fusion barriers) or alternatives: count one
                f, t = f / 2, t / 2
            flops += f
            trans += t
    return flops, trans


def _subjaxprs(eqn):
    import jax
    import jax.extend  # noqa: F401  (jax.extend.core)

    for v in eqn.params.values():
        for item in v if isinstance(v, (tuple, list)) else (v,):
            if isinstance(item, jax.extend.core.ClosedJaxpr):
                yield item.jaxpr
            elif isinstance(item, jax.extend.core.Jaxpr):
                yield item


def flop_counts(cfg, machine, fwd_rows, dev=None) -> dict:
    """Flops per scenario-step, two ways, and the fraction of the ceiling.

    *executed*: XLA's ``cost_analysis()['flops']`` of the compiled programs at
    B = ``flops_batch`` float32 (the code that actually runs, with XLA's own
    recomputation inside fused kernels): one plant RK4 step, plus one control
    period's controller work (the period compiled with a single 1 ms substep,
    minus that step) divided by the 5 substeps of a period.  Sine/cosine/atan
    are counted by XLA as 'transcendentals', reported apart.
    *intrinsic*: the elementwise arithmetic of the same functions counted in
    their jaxprs for one scenario (what the algorithm needs, before XLA
    duplicates anything).
    The ceiling is ``peak_float32_flops`` (``machine_info``, all cores); the
    fraction reached is steps/s × flops per step / peak, at the best
    throughput of the new core on the whole machine (the 2-device run when it
    ran, else one device for B ≥ 4096); ``fraction_of_core_peak_*`` compares
    the one-device best with one core's peak."""
    import jax
    import jax.numpy as jnp

    import cranejax as cj
    from cranejax import internal as S
    from cranejax.internal import plant_step_rows, rows

    B = cfg["flops_batch"]
    sc = S.cast(_batch(B), jnp.float32)
    ctrl = S.cast(cj.AdaptiveController(), jnp.float32)
    ctrl_t, sc_t = S.batch_minor(ctrl, sc)
    feats = S.features_of(sc, B)
    token = S.fusion.runtime_token if feats.barriers else (lambda: None)
    cfg1 = S.make_config(duration=DT, dt=DT, control_period=DT, record_every=DT)
    state0 = S.over_batch(S.init_state, S.Loop(ctrl_t, sc_t, None, cfg1, feats), out_axes=S.STATE_AXES)

    def plant(p, q, dq, u):
        return jax.vmap(lambda p_, q_, dq_, u_: tuple(map(jnp.stack, plant_step_rows(
            p_, rows(q_, 5), rows(dq_, 5), rows(u_, 3), DT, token()))), in_axes=-1, out_axes=-1)(p, q, dq, u)

    def tick(c, s, st):
        return S.over_batch(S.period, S.Loop(c, s, token(), cfg1, feats), st, out_axes=S.STATE_AXES)

    def cost(fn, *args):
        c = jax.jit(fn).lower(*args).compile().cost_analysis()
        c = c[0] if isinstance(c, (list, tuple)) else c
        return float(c.get("flops", 0.0)) / B, float(c.get("transcendentals", 0.0)) / B

    u0 = jnp.zeros((3, B), jnp.float32)
    step_f, step_t = cost(plant, sc_t.plant, state0.q, state0.dq, u0)
    tick_f, tick_t = cost(tick, ctrl_t, sc_t, state0)
    n_sub = 5
    executed = step_f + (tick_f - step_f) / n_sub
    executed_t = step_t + (tick_t - step_t) / n_sub

    # intrinsic: jaxpr of one scenario (unbatched), no barriers
    one = jax.tree.map(lambda x: x[..., 0], sc_t)
    c1 = jax.tree.map(lambda x: x[..., 0], ctrl_t)
    st1 = jax.tree.map(lambda x: x[..., 0], state0.replace(k=None))
    st1 = st1.replace(k=state0.k)
    feats0 = feats._replace(barriers=False)
    jp_step = jax.make_jaxpr(lambda p_, q_, dq_, u_: plant_step_rows(p_, rows(q_, 5), rows(dq_, 5), rows(u_, 3), DT))(
        one.plant, st1.q, st1.dq, jnp.zeros(3, jnp.float32))
    jp_tick = jax.make_jaxpr(lambda: S.period(S.Loop(c1, one, None, cfg1, feats0), st1))()
    i_step, i_step_t = _jaxpr_counts(jp_step.jaxpr)
    i_tick, i_tick_t = _jaxpr_counts(jp_tick.jaxpr)
    intrinsic = i_step + (i_tick - i_step) / n_sub
    intrinsic_t = i_step_t + (i_tick_t - i_step_t) / n_sub

    big = [r for r in fwd_rows if r["impl"] == "new" and r["batch"] >= 4096] or [r for r in fwd_rows if r["impl"] == "new"]
    best1 = max(big, key=lambda r: r["max_steps_per_s"]) if big else {"max_steps_per_s": float("nan"), "batch": None}
    best_all = best1["max_steps_per_s"]
    runs2 = (dev or {}).get("runs", {}).get(2, [])
    if runs2:
        best_all = max(best_all, max(r["max_steps_per_s"] for r in runs2))
    peak = machine["peak_float32_flops"]
    core_peak = peak / machine["cores"] if peak else 0.0
    out = {
        "executed_flops_per_step": executed,
        "executed_transcendentals_per_step": executed_t,
        "executed_plant_step_flops": step_f,
        "intrinsic_flops_per_step": intrinsic,
        "intrinsic_transcendentals_per_step": intrinsic_t,
        "flops_batch": B,
        "best_new_steps_per_s_one_device": best1["max_steps_per_s"],
        "best_new_batch": best1["batch"],
        "best_new_steps_per_s_machine": best_all,
        "peak_float32_flops": peak,
        "ceiling_steps_per_s_executed": peak / executed if executed else None,
        "fraction_of_peak_executed": best_all * executed / peak if peak else None,
        "fraction_of_peak_intrinsic": best_all * intrinsic / peak if peak else None,
        "fraction_of_core_peak_executed": best1["max_steps_per_s"] * executed / core_peak if core_peak else None,
        "how": flop_counts.__doc__.strip(),
    }
    print(f"  executed {executed:.0f} flops + {executed_t:.1f} transcendentals per scenario-step "
          f"(plant step alone: {step_f:.0f} + {step_t:.0f}); intrinsic {intrinsic:.0f} + {intrinsic_t:.1f}", flush=True)
    if peak:
        print(
            f"  peak {peak / 1e9:.0f} GFLOP/s float32 ({machine['cores']} cores) → ceiling {peak / executed:.3g} steps/s "
            f"at the executed count; best new {best_all:.3g} steps/s = {100 * out['fraction_of_peak_executed']:.1f} % of peak "
            f"(executed flops), {100 * out['fraction_of_peak_intrinsic']:.1f} % (intrinsic); one device "
            f"{best1['max_steps_per_s']:.3g} steps/s = {100 * out['fraction_of_core_peak_executed']:.1f} % of one core",
            flush=True,
        )
    return out


# ---------------------------------------------------------------- main


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", help="output folder (core_speed.json)")
    ap.add_argument("--quick", action="store_true", help="tiny sizes: a smoke run, not a measurement")
    ap.add_argument("--skip", default="", help="comma list of sections to skip: forward,gradient,compile,devices,flops")
    ap.add_argument("--baseline-rev", metavar="REV",
                    help="also time this git revision's core (checked out with git worktree add into a temp dir)")
    ap.add_argument("--worker", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        print(json.dumps(_worker(json.loads(args.worker))))
        return 0
    if not args.out:
        ap.error("--out is required")
    os.makedirs(args.out, exist_ok=True)
    cfg = QUICK if args.quick else FULL
    tmp = tempfile.mkdtemp(prefix="core_speed_baseline_") if args.baseline_rev else None
    try:
        tree = baseline_tree(args.baseline_rev, tmp) if tmp else None
        return _run(args, cfg, argv, tree)
    finally:
        if tmp:
            remove_tree(os.path.join(tmp, "tree"))
            shutil.rmtree(tmp, ignore_errors=True)


def _worker(w: dict):
    """One measurement in this fresh process: ``w["kind"]`` with its sizes;
    with ``w["tree"]``, of the core in that folder (the baseline)."""
    global IMPL
    if w.get("tree"):
        sys.path.insert(0, w["tree"])
        IMPL = "baseline"
        import cranejax

        if not os.path.abspath(cranejax.__file__).startswith(os.path.abspath(w["tree"]) + os.sep):
            raise RuntimeError(f"the baseline worker imported {cranejax.__file__}, not the core in {w['tree']}")
    cfg = QUICK if w.get("quick") else FULL
    if w["kind"] == "compile":
        return _worker_compile(w["duration"])
    if w["kind"] == "forward":
        return forward_rows(cfg)
    if w["kind"] == "gradient":
        return gradient_rows(cfg, w["batches"])
    return _worker_devices(w["batch"], w["duration"], w["repeats"])


def _run(args, cfg, argv, tree) -> int:
    skip = set(filter(None, args.skip.split(",")))
    machine = machine_info()
    result = {
        "command": " ".join([os.path.relpath(__file__, ROOT)] + (argv if argv is not None else sys.argv[1:])),
        "quick": args.quick,
        "baseline_rev": args.baseline_rev,
        "machine": machine,
        "loadavg_start": os.getloadavg(),
        "config": {k: (v if not isinstance(v, dict) else {str(a): b for a, b in v.items()}) for k, v in cfg.items()},
    }
    print(f"{machine['cpu']}, {machine['cores']} cores at {machine['clock_mhz']} MHz, "
          f"load {result['loadavg_start'][0]:.1f}; jax {machine['jax']}, devices {machine['devices']}", flush=True)
    t0 = time.perf_counter()
    if "forward" not in skip:
        print("forward throughput (float32, steps/s; median of repeats):", flush=True)
        result["forward"] = forward(cfg, args.quick, tree)
    if "gradient" not in skip:
        print(f"gradient vs forward (B={cfg['grad_batches']}, {cfg['grad_duration']} s):", flush=True)
        result["gradient"] = gradient(cfg, args.quick, tree)
    if "compile" not in skip:
        print("first call, single scenario (fresh process):", flush=True)
        result["compile"] = compile_times(cfg, tree)
    if "devices" not in skip:
        print("1 vs 2 host devices (fresh processes):", flush=True)
        result["devices"] = devices(cfg)
    if "flops" not in skip:
        print("flops per scenario-step and ceiling:", flush=True)
        result["flops"] = flop_counts(cfg, machine, result.get("forward", []), result.get("devices"))
    result["loadavg_end"] = os.getloadavg()
    result["wall_s"] = time.perf_counter() - t0
    path = os.path.join(args.out, "core_speed.json")
    write_json(path, result, default=str)
    print(f"wrote {path} ({result['wall_s']:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
