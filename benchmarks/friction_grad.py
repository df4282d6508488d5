"""What gradients through friction cost against frictionless ones (issue 24).

    python benchmarks/friction_grad.py --out DIR/friction_grad.json [--baseline-rev REV]
        [--tuning-batch 64] [--tuning-duration 2] [--timeout 900] [--only NAME ...]

Each variant runs in a fresh Python process (``--worker``), so that compile
caches and peak memory are its own:

- ``first_call_s``: the first call of the jitted function (trace, compile,
  one run), wall clock;
- ``second_call_s``: the second call; ``best_call_s`` the best of
  ``--repeats`` further calls (the machine is shared, so the best is the
  steadier figure);
- ``best_call_cpu_s``: the least process CPU time (all threads) of those
  ``--repeats`` calls: steadier than wall time on a loaded machine, where
  other jobs take the cores but not this process's CPU seconds;
- ``peak_rss_gb``: the child's peak resident memory
  (``resource.getrusage(RUSAGE_SELF).ru_maxrss``), imports included.

The "new user" case of the issue: the swing-feedback law of
``docs/tuning/swing_laws/swing_feedback.json`` (``cranejax.load_controller``),
2 scenarios × 1 s, sampled control (the default), float32,
``jax.jit(jax.grad(cost))`` of a swing and position cost with respect to the
controller's gains through ``cranejax.simulate``, frictionless and with
``cranejax.PAPER_FRICTION``; forward (``jax.jit(cost)``) as well.  The tuning
scale repeats it with ``--tuning-batch`` scenarios × ``--tuning-duration`` s
(the issue's 1024 × 30 s does not fit the time of a shared 2-core machine;
the JSON records the size used).

The fit's case: ``jax.jacfwd`` of a windowed replay, 20 control periods of
5 ms (5 plant steps of 1 ms each, ``cranejax.internal.plant_step``, logged
inputs held) with friction, with respect to the 9 friction parameters
(f₁, f₂, f₃ of the three axes), against the replay itself ("window_primal");
"window_jvp1" and "window_jvp3" are ``jax.vmap`` of ``jax.jvp`` over the first
1 and 3 unit tangents (how the cost grows with the directions).

``--setups`` runs every variant under each of these XLA:CPU set-ups (one
fresh process each, the pair frictionless / friction back to back):
``default`` (one JAX device, XLA's thread pool as it starts: one thread
per core), ``one-thread`` (one device, ``PJRT_NPROC=1``) and ``all-cores``
(``cranejax.use_all_cores()``: one device per core, the batch split over
them, as the ``cranejax`` commands and tuning run).  On a shared 2-core
machine the friction gradient suffers more than the frictionless one from
the default pool (docs/model.md §6, "Threads").

``--alternate ROUNDS`` measures the gradient pair differently: one fresh
process per set-up compiles both gradients at the tuning scale ahead of
time (``lower().compile()``), then calls them alternately, ROUNDS times each,
and records each call's process CPU and wall time and the ratio within
each round.  On a shared machine whose load changes by the minute this is
the steadier comparison: both programs meet the same load.

``--baseline-rev REV`` runs every variant also on revision REV of this
repository (exported with ``git archive`` into a temporary folder, which the
workers import instead of this tree), in the same invocation; ``--rev REV``
runs on REV only.  A variant that runs past ``--timeout`` seconds is recorded
with ``"timed_out": true`` and the time it was given.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CONTROLLER = os.path.join(ROOT, "docs", "tuning", "swing_laws", "swing_feedback.json")

#: name -> (kind, friction, scale); scale "small" is 2 × 1 s, "tuning" the --tuning-* size
VARIANTS = {
    "forward_frictionless": ("forward", False, "small"),
    "forward_friction": ("forward", True, "small"),
    "gradient_frictionless": ("gradient", False, "small"),
    "gradient_friction": ("gradient", True, "small"),
    "tuning_forward_frictionless": ("forward", False, "tuning"),
    "tuning_forward_friction": ("forward", True, "tuning"),
    "tuning_gradient_frictionless": ("gradient", False, "tuning"),
    "tuning_gradient_friction": ("gradient", True, "tuning"),
    "window_primal": ("window", True, "window"),
    "window_jacfwd": ("jacfwd", True, "window"),
    # jax.vmap of jax.jvp over the first k unit tangents: how the jacfwd's cost grows with its directions
    "window_jvp1": ("jvp1", True, "window"),
    "window_jvp3": ("jvp3", True, "window"),
}

#: the replay window: control periods, plant steps per period, step (s)
WINDOW_PERIODS, WINDOW_SUBSTEPS, WINDOW_DT = 20, 5, 1e-3


def _peak_rss_gb() -> float:
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024**2  # KiB on Linux


def _scenarios(friction: bool, batch: int):
    """``batch`` moves from rest: the first is the paper's Exp. 1, the rest
    spread targets and cargo masses (seeded)."""
    import numpy as np

    import cranejax as cj

    plant = cj.CraneParams(friction=cj.PAPER_FRICTION if friction else None)
    rng = np.random.default_rng(24)
    target = np.column_stack([rng.uniform(-1.0, 1.0, batch), rng.uniform(0.2, 0.8, batch), rng.uniform(0.35, 0.7, batch)])
    mass = rng.uniform(0.6, 1.8, batch)
    target[0], mass[0] = (np.pi / 4, 0.5, 0.5), 1.0
    return cj.scenarios_from_arrays(plant=plant, m_c=mass, target=target)


def _rollout_case(kind: str, friction: bool, batch: int, duration: float):
    """(function, argument) of the closed-loop case: the cost or its gradient
    with respect to the swing-feedback law's gains."""
    import jax
    import jax.numpy as jnp

    import cranejax as cj

    ctrl = cj.load_controller(CONTROLLER)
    sc = _scenarios(friction, batch)
    target = jnp.asarray(sc.target, jnp.float32)

    def cost(gains):
        tr = cj.simulate(ctrl.replace(gains=gains), sc, duration=duration, record_every=0.01)
        swing = jnp.mean(tr.q[..., 3] ** 2 + tr.q[..., 4] ** 2)
        position = jnp.mean((tr.q[..., :3] - target[:, None, :]) ** 2)
        return swing + position

    gains = jax.tree.map(lambda x: jnp.asarray(x, jnp.float32), ctrl.gains)
    return jax.jit(cost if kind == "forward" else jax.grad(cost)), gains


def window_replay():
    """(replay, θ₀): ``replay(θ)`` the positions (20, 5) at the end of each
    control period of a logged window, θ (9,) = (f₁, f₂, f₃) of the three
    axes, θ₀ the paper's; the window starts mid-move (trolley and hoist
    sliding, the slew creeping) with inputs that stop the trolley, reverse
    the hoist and drive the slew through its friction (float32)."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    import cranejax as cj
    from cranejax.internal import plant_step

    base = cj.CraneParams(friction=cj.PAPER_FRICTION)
    t = np.arange(WINDOW_PERIODS) * WINDOW_SUBSTEPS * WINDOW_DT
    u = np.column_stack([40.0 * np.sin(40.0 * t), 30.0 - 1200.0 * t, -9.8 - 60.0 * np.cos(30.0 * t)])
    u = jnp.asarray(u, jnp.float32)
    q0 = jnp.asarray([0.1, 0.3, 0.4, 0.02, -0.01], jnp.float32)
    dq0 = jnp.asarray([0.001, 0.05, -0.02, 0.0, 0.0], jnp.float32)
    fr = base.friction
    theta0 = jnp.asarray(np.concatenate([fr.f1, fr.f2, fr.f3]), jnp.float32)
    leaves, tree = jax.tree.flatten(base.replace(friction=None))

    def replay(theta):
        friction = jax.tree.unflatten(jax.tree.structure(fr), [theta[:3], theta[3:6], theta[6:]])
        params = jax.tree.unflatten(tree, [jnp.asarray(x, jnp.float32) for x in leaves]).replace(friction=friction)

        def period(y, ui):
            def step(y, _):
                return plant_step(params, y[0], y[1], ui, WINDOW_DT), None

            y, _ = jax.lax.scan(step, y, None, length=WINDOW_SUBSTEPS)
            return y, y[0]

        _, qs = jax.lax.scan(period, (q0, dq0), u)
        return qs

    return replay, theta0


def worker(name: str, batch: int, duration: float, repeats: int, all_cores: bool = False) -> dict:
    import jax

    if all_cores:
        import cranejax as cj

        cj.use_all_cores()

    kind, friction, scale = VARIANTS[name]
    if scale == "window":
        replay, arg = window_replay()
        if kind.startswith("jvp"):
            tangents = jax.numpy.eye(9, dtype=arg.dtype)[:int(kind[3:])]
            fn = jax.jit(lambda t: jax.vmap(lambda v: jax.jvp(replay, (t,), (v,))[1])(tangents))
        else:
            fn = jax.jit(replay if kind == "window" else jax.jacfwd(replay))
        size = {"periods": WINDOW_PERIODS, "substeps": WINDOW_SUBSTEPS, "dt": WINDOW_DT, "parameters": 9}
    else:
        fn, arg = _rollout_case(kind, friction, batch, duration)
        size = {"batch": batch, "duration_s": duration}
    t0 = time.perf_counter()
    out = jax.block_until_ready(fn(arg))
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    out = jax.block_until_ready(fn(arg))
    second = time.perf_counter() - t0
    best, best_cpu = second, math.inf
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        jax.block_until_ready(fn(arg))
        best, best_cpu = min(best, time.perf_counter() - t0), min(best_cpu, time.process_time() - c0)
    leaves = [float(abs(x).max()) for x in jax.tree.leaves(out)]
    finite = all(math.isfinite(x) for x in leaves)
    return {"variant": name, "kind": kind, "friction": friction, **size, "first_call_s": first,
            "second_call_s": second, "best_call_s": best, "best_call_cpu_s": best_cpu,
            "peak_rss_gb": _peak_rss_gb(), "finite": finite,
            "max_abs_output": max(leaves), "backend": jax.default_backend(), "devices": jax.device_count(),
            "pjrt_nproc": os.environ.get("PJRT_NPROC")}


#: the XLA:CPU set-ups of ``--setups``: environment of the worker, and whether it calls ``use_all_cores``
SETUPS = {"default": ({}, False), "one-thread": ({"PJRT_NPROC": "1"}, False), "all-cores": ({}, True)}


def alternate_worker(batch: int, duration: float, rounds: int, all_cores: bool = False) -> dict:
    """The frictionless and the friction gradient at ``batch`` × ``duration``
    s, compiled ahead of time in this process, then called alternately
    ``rounds`` times each (see the module docstring)."""
    import jax

    if all_cores:
        import cranejax as cj

        cj.use_all_cores()
    from benchmarks.timing import time_alternating

    fns, compile_cpu = {}, {}
    for friction, name in ((False, "frictionless"), (True, "friction")):
        fn, arg = _rollout_case("gradient", friction, batch, duration)
        c0 = time.process_time()
        compiled = fn.lower(arg).compile()
        compile_cpu[name] = time.process_time() - c0
        fns[name] = lambda c=compiled, x=arg: jax.block_until_ready(c(x))
    t = time_alternating(fns, rounds)  # first calls, then the rounds in turn
    ratio = lambda k: [a / b for a, b in zip(t["friction"][k], t["frictionless"][k])]
    return {"batch": batch, "duration_s": duration, "rounds": rounds, "devices": jax.device_count(),
            "pjrt_nproc": os.environ.get("PJRT_NPROC"), "loadavg_end": os.getloadavg(),
            "compile_cpu_s": compile_cpu, "timings": t,
            "round_cpu_ratios": ratio("cpu_s"), "round_wall_ratios": ratio("times_s"),
            "best_cpu_ratio": min(t["friction"]["cpu_s"]) / min(t["frictionless"]["cpu_s"]),
            "best_wall_ratio": t["friction"]["min_s"] / t["frictionless"]["min_s"]}


def _run_worker(worker: str, tree: str, args, setup: str, extra_args: list, label: dict) -> dict:
    """``--worker worker`` in a fresh process importing cranejax from
    ``tree``, under the XLA:CPU set-up ``setup`` (``SETUPS``): its JSON line,
    or ``label`` with ``timed_out`` or ``error`` (and the wall time)."""
    env_extra, all_cores = SETUPS[setup]
    env = dict(os.environ, PYTHONPATH=tree, JAX_PLATFORMS=os.environ.get("JAX_PLATFORMS", "cpu"), **env_extra)
    cmd = [sys.executable, os.path.abspath(__file__), "--worker", worker, "--tree", tree,
           "--tuning-batch", str(args.tuning_batch), "--tuning-duration", str(args.tuning_duration),
           *extra_args] + (["--all-cores"] if all_cores else [])
    t0 = time.perf_counter()
    try:
        res = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=args.timeout, check=False)
    except subprocess.TimeoutExpired:
        return {**label, "timed_out": True, "timeout_s": args.timeout}
    lines = [ln for ln in res.stdout.splitlines() if ln.startswith("{")]
    if res.returncode != 0 or not lines:
        return {**label, "error": (res.stderr.strip().splitlines() or ["no output"])[-1],
                "wall_s": time.perf_counter() - t0}
    return {**label, **json.loads(lines[-1])}


def run_alternate(tree: str, args, setup: str) -> dict:
    """``alternate_worker`` in a fresh process under ``setup``."""
    return _run_worker("alternate", tree, args, setup, ["--alternate", str(args.alternate)], {"setup": setup})


def run_variant(name: str, tree: str, args, setup: str = "default") -> dict:
    """Variant ``name`` in a fresh process under ``setup``."""
    return _run_worker(name, tree, args, setup, ["--repeats", str(args.repeats)], {"variant": name})


def ratios(rows: dict) -> dict:
    """Friction over frictionless, per scale: first call, second call, best
    call, peak RSS; jacfwd over the window primal."""
    out = {}
    for prefix in ("", "tuning_"):
        for kind in ("forward", "gradient"):
            a, b = rows.get(f"{prefix}{kind}_friction"), rows.get(f"{prefix}{kind}_frictionless")
            if a and b and "first_call_s" in a and "first_call_s" in b:
                out[f"{prefix}{kind}"] = {k: a[k] / b[k] for k in ("first_call_s", "second_call_s", "best_call_s",
                                                                    "best_call_cpu_s", "peak_rss_gb") if k in a and k in b}
    b = rows.get("window_primal")
    for name in ("window_jacfwd", "window_jvp1", "window_jvp3"):
        a = rows.get(name)
        if a and b and "first_call_s" in a and "first_call_s" in b:
            out[f"{name}_over_primal"] = {k: a[k] / b[k] for k in ("first_call_s", "second_call_s", "best_call_s")}
    return out


def export_tree(rev: str, parent: str) -> str:
    """Revision ``rev`` of this repository's files in ``parent``/tree (git archive)."""
    path = os.path.join(parent, "tree")
    os.makedirs(path)
    arch = subprocess.run(["git", "-C", ROOT, "archive", "--format=tar", rev], capture_output=True, check=False)
    if arch.returncode != 0:
        print(f"friction_grad.py: error: --baseline-rev {rev}: not a revision of this repository", file=sys.stderr)
        raise SystemExit(2)
    subprocess.run(["tar", "-x", "-C", path], input=arch.stdout, check=True)
    return path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", help="JSON output path")
    ap.add_argument("--baseline-rev", metavar="REV", help="also run every variant on this revision")
    ap.add_argument("--rev", metavar="REV", help="run on this revision only (not this tree)")
    ap.add_argument("--tuning-batch", type=int, default=64)
    ap.add_argument("--tuning-duration", type=float, default=2.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--timeout", type=float, default=900.0, help="seconds per variant")
    ap.add_argument("--only", nargs="*", choices=sorted(VARIANTS), help="run these variants only")
    ap.add_argument("--setups", nargs="+", choices=sorted(SETUPS), default=["default"],
                    help="XLA:CPU set-ups to run every variant under (default: default)")
    ap.add_argument("--alternate", type=int, metavar="ROUNDS",
                    help="only the tuning-scale gradient pair, compiled in one process and called alternately")
    ap.add_argument("--worker", help=argparse.SUPPRESS)
    ap.add_argument("--all-cores", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--tree", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.worker:
        if a.tree:
            sys.path.insert(0, a.tree)
        if a.worker == "alternate":
            print(json.dumps(alternate_worker(a.tuning_batch, a.tuning_duration, a.alternate, a.all_cores)))
            return 0
        small = VARIANTS[a.worker][2] == "small"
        print(json.dumps(worker(a.worker, 2 if small else a.tuning_batch, 1.0 if small else a.tuning_duration,
                                a.repeats, a.all_cores)))
        return 0
    tmp = tempfile.mkdtemp(prefix="friction_grad_") if (a.baseline_rev or a.rev) else None
    trees = {}
    try:
        if a.rev:
            trees[a.rev] = export_tree(a.rev, tmp)
        else:
            trees["this tree"] = ROOT
            if a.baseline_rev:
                trees[a.baseline_rev] = export_tree(a.baseline_rev, tmp)
        names = a.only or list(VARIANTS)
        runs = {}
        if a.alternate:
            for (tree_label, tree), setup in [(t, st) for t in trees.items() for st in a.setups]:
                runs[f"{tree_label} / {setup}"] = r = run_alternate(tree, a, setup)
                print(f"[{tree_label} / {setup}] alternated: " + json.dumps(
                    {k: r.get(k) for k in ("round_cpu_ratios", "round_wall_ratios", "error")}), flush=True)
        for (tree_label, tree), setup in [] if a.alternate else [(t, st) for t in trees.items() for st in a.setups]:
            label = tree_label if a.setups == ["default"] else f"{tree_label} / {setup}"
            rows = {}
            for name in names:
                rows[name] = r = run_variant(name, tree, a, setup)
                print(f"[{label}] {name}: " + ", ".join(f"{k} {v:.3g}" if isinstance(v, float) else f"{k} {v}"
                                                       for k, v in r.items() if k != "variant"), flush=True)
            runs[label] = {"variants": rows, "ratios": ratios(rows)}
            print(f"[{label}] ratios: {json.dumps(runs[label]['ratios'])}", flush=True)
    finally:
        if tmp:
            shutil.rmtree(tmp, ignore_errors=True)
    res = {"runs": runs, "tuning_batch": a.tuning_batch, "tuning_duration_s": a.tuning_duration,
           "timeout_s": a.timeout, "loadavg_end": os.getloadavg(), "cpus": os.cpu_count()}
    if a.out:
        sys.path.insert(0, ROOT)
        from benchmarks import write_json

        write_json(a.out, res)
    return 0


if __name__ == "__main__":
    sys.exit(main())
