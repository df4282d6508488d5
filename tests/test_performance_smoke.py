"""The fast paths of the core (issue 4) compute what the plain code computes.

No timings here: the speed is measured by ``benchmarks/core_speed.py``.  These
tests pin down that every performance device is exact — the cable-force form
of the closed-form dynamics, the hand-written adjoints, the rotated stage
sines/cosines, the fusion barriers, the static
feature switches and the sharding over devices — and that the benchmark runs.
"""

import math
import os
import subprocess
import sys
import textwrap
import time

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import cranejax as cj
from cranejax import internal
from cranejax.common import jsonio
from cranejax.internal import accelerations, accelerations_vjp, fusion, rk4
from cranejax.internal import rotate as _rotate
from cranejax.internal import smooth_step as _smooth_step
from cranejax.internal import trig as _trig

pytestmark = pytest.mark.bench

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
F64 = jnp.float64
DAMPED = cj.DAMPED_GAINS


def _rows_batch(n, seed, scale=1.0):
    rng = np.random.default_rng(seed)
    q = rng.uniform([-1, -1, 0.1, -1.3, -1.3], [1, 1.5, 1, 1.3, 1.3], size=(n, 5))
    dq = rng.normal(size=(n, 5)) * scale
    u = rng.normal(size=(n, 3)) * np.array([20.0, 20.0, 10.0])
    p = jax.tree.map(lambda x: jnp.asarray(rng.uniform(0.5, 2.0, n) * x), cj.CraneParams())
    rows = lambda a: tuple(jnp.asarray(c) for c in a.T)
    return p, rows(q), rows(dq), rows(u)


def _rel(a, b):
    return max(float(jnp.max(jnp.abs(x - y) / (1 + jnp.abs(y)))) for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)))


def test_accelerations_vjp_equals_autodiff():
    p, q, dq, u = _rows_batch(200, 0)
    trig = _trig(q)
    g = _rows_batch(200, 1)[2]

    def f(x, l, dq_, u_, trig_, m_c, m_t, J, grav):
        return accelerations(p.replace(m_c=m_c, m_t=m_t, J=J, g=grav), (None, x, l), dq_, u_, trig_)

    _, vjp = jax.vjp(f, q[1], q[2], dq, u, trig, p.m_c, p.m_t, p.J, p.g)
    assert _rel(accelerations_vjp(p, q, dq, u, trig, g), vjp(g)) < 1e-12


@pytest.mark.parametrize("barriers", [False, True])
def test_step_adjoint_equals_autodiff_of_plain_rk4(barriers):
    """The custom-VJP plant step (rotated stage trig, kept cores, discrete
    adjoint) against jax.vjp of textbook RK4 on the exact closed form."""
    p, q, dq, u = _rows_batch(100, 2, scale=3.0)
    h = 1e-3
    token = fusion.runtime_token() if barriers else None
    G = (_rows_batch(100, 3)[1], _rows_batch(100, 4)[2])

    def plain(p_, q_, dq_, u_):
        return rk4(lambda y: (y[1], accelerations(p_, y[0], y[1], u_)), (q_, dq_), h)

    out_ref, vjp_ref = jax.vjp(plain, p, q, dq, u)
    out, vjp = jax.vjp(lambda *a: _smooth_step(*a, token, h), p, q, dq, u)
    assert _rel(out, out_ref) < 1e-14
    assert _rel(vjp(G), vjp_ref(G)) < 1e-12


def test_rotated_trig_is_exact_to_rounding():
    rng = np.random.default_rng(5)
    th = jnp.asarray(rng.uniform(-1.5, 1.5, (2, 1000)))
    d = jnp.asarray(rng.uniform(-0.5, 0.5, (2, 1000)))
    got = _rotate(_trig((None, None, None, th[0], th[1])), d[0], d[1])
    want = _trig((None, None, None, th[0] + d[0], th[1] + d[1]))
    assert max(float(jnp.abs(a - b).max()) for a, b in zip(got, want)) < 2e-15


def _mixed_batch(n=40):
    scs = [cj.scenario(m_c=1.0 + 0.05 * i, start=(0.01 * i, 0.05, 0.3 + 0.005 * i, 0.02 * (i % 3), -0.01 * (i % 4)),
                       kick_time=0.3 if i % 7 == 0 else math.inf, kick_dq=(0, 0, 0, 0.5, 0.2),
                       u_max=(50, 50, 60) if i % 5 == 0 else (math.inf,) * 3,
                       sensor_resolution=(1e-4,) * 5 if i % 6 == 0 else (0,) * 5) for i in range(n)]
    scs[3] = cj.scenario(m_c=1.7, target=(0.3, 0.4, 0.6), kick_time=0.2, kick_dq=(0, 0, 0, 25.0, 0))  # fails
    return scs, cj.stack_scenarios(scs)


#: the two tests below share the whole batch's program and run (one compilation, several seconds): the
#: mixed batch of 40 over this duration, whole (barriers on: 40 >= fusion.MIN_BATCH)
MIXED_DURATION = 0.5


@pytest.fixture(scope="module")
def mixed_whole():
    """(batch, controller, trajectory): the mixed batch (quantisation, saturation, kicks and one failure)
    simulated whole, float64."""
    _, batch = _mixed_batch()
    ctrl = cj.AdaptiveController(gains=DAMPED)
    assert internal.sharding.tile_size(40) == 0 and internal.features_of(batch, 40).barriers
    return batch, ctrl, cj.simulate(ctrl, batch, duration=MIXED_DURATION, dtype=F64)


def test_barriers_do_not_change_results(mixed_whole, monkeypatch):
    batch, ctrl, on = mixed_whole
    monkeypatch.setattr(fusion, "MIN_BATCH", 10**9)
    assert not internal.features_of(batch, 40).barriers
    off = cj.simulate(ctrl, batch, duration=MIXED_DURATION, dtype=F64)
    # two programs built differently: equal to round-off (with the suite's flags, helpers.LOOP_PASSES off,
    # one value of 6120 differed by 2e-13; 1e-13 held with XLA's loop passes on)
    for a, b in zip(jax.tree.leaves(on), jax.tree.leaves(off)):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-12, atol=1e-12)


def test_tiled_batch_equals_whole_batch(mixed_whole, monkeypatch):
    """Cache blocking (the batch simulated tile by tile, padded) changes
    nothing: the same results as the whole batch at once, failures included."""
    batch, ctrl, whole = mixed_whole
    monkeypatch.setattr(internal.sharding, "TILE_MAX", 16)
    assert internal.sharding.tile_size(40) == 16
    tiled = cj.simulate(ctrl, batch, duration=MIXED_DURATION, dtype=F64)
    assert bool(tiled.failed[3]) and int(tiled.failed.sum()) == 1
    for a, b in zip(jax.tree.leaves(tiled), jax.tree.leaves(whole)):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-13, atol=1e-13)


@pytest.mark.default_xla  # bit equality of the programs with and without the switched-off work
def test_static_feature_switches_match_general_path():
    """A batch with no quantisation, saturation or kick skips that work; the
    result equals the general path (forced on) exactly."""
    S = internal
    batch = cj.stack_scenarios([cj.scenario(m_c=m) for m in (0.8, 1.0, 1.3)])
    assert S.features_of(batch)[:3] == (False, False, False)
    ctrl = cj.AdaptiveController(gains=DAMPED)
    cfg = S.make_config(0.5)
    args = (S.cast(ctrl, F64), S.cast(batch, F64), cfg, True)
    fast = S.rollout_jit(*args, S.features_of(batch), 1)
    general = S.rollout_jit(*args, S.Features(True, True, True, False), 1)
    np.testing.assert_array_equal(np.asarray(fast.q), np.asarray(general.q))
    np.testing.assert_array_equal(np.asarray(fast.u), np.asarray(general.u))


_TWO_DEVICES = textwrap.dedent("""
    import json, sys
    import numpy as np, jax, jax.numpy as jnp
    import cranejax as cj
    n = len(jax.devices())
    scs = [cj.scenario(m_c=0.6 + 0.02 * i, start=(0, 0, 0.3 + 0.004 * i, 0.01 * (i % 5), 0)) for i in range(67)]
    scs[5] = cj.scenario(m_c=1.7, target=(0.3, 0.4, 0.6), kick_time=0.2, kick_dq=(0, 0, 0, 25.0, 0))
    batch = cj.stack_scenarios(scs)
    ctrl = cj.AdaptiveController(gains=cj.DAMPED_GAINS)
    tr = cj.simulate(ctrl, batch, duration=1.0)
    def loss(g):
        t = cj.simulate(cj.AdaptiveController(gains=g), batch, duration=0.2, record_every=0.05)
        return jnp.mean(jnp.where(t.failed[:, None], 0.0, t.q[..., 3] ** 2 + t.q[..., 4] ** 2))
    g32 = jax.tree.map(lambda x: jnp.asarray(x, jnp.float32), ctrl.gains)
    grad = jax.jit(jax.grad(loss)).lower(g32).compile()  # one compile: the gradient and its HLO
    g = grad(g32)
    hlo = grad.as_text()
    in_loop = sum(" all-reduce(" in l and "/while/" in l for l in hlo.splitlines())
    np.savez(sys.argv[1], devices=n, sharded=str(tr.q.sharding), q=np.asarray(tr.q), dq=np.asarray(tr.dq),
             allreduce_in_loop=in_loop,
             u=np.asarray(tr.u), m_hat=np.asarray(tr.m_hat), failed=np.asarray(tr.failed),
             fail_time=np.asarray(tr.fail_time), I=np.asarray(tr.controller_state.I),
             grad=np.concatenate([np.ravel(x) for x in jax.tree.leaves(g)]))
""")


@pytest.mark.slow
def test_two_host_devices_equal_one(tmp_path):
    """The batch split over 2 CPU devices (odd size: padded, then stripped)
    gives the 1-device result, failure flags and gradient included, and its
    gradient has no all-reduce inside the time loop; each run in its own
    process with the flag."""
    out = {}
    for n in (1, 2):
        env = dict(os.environ, XLA_FLAGS=f"--xla_force_host_platform_device_count={n}", PYTHONPATH=ROOT)
        path = tmp_path / f"d{n}.npz"
        res = subprocess.run([sys.executable, "-c", _TWO_DEVICES, str(path)], env=env, capture_output=True, text=True)
        assert res.returncode == 0, res.stderr[-3000:]
        out[n] = np.load(path)
    assert int(out[1]["devices"]) == 1 and int(out[2]["devices"]) == 2
    # the gradient sums the controller's cotangent over devices once, not in the time loop
    assert int(out[2]["allreduce_in_loop"]) == 0
    assert "batch" in str(out[2]["sharded"]) or "Named" in str(out[2]["sharded"])
    assert out[1]["failed"][5] and out[1]["failed"].sum() == 1
    np.testing.assert_array_equal(out[1]["failed"], out[2]["failed"])
    np.testing.assert_array_equal(out[1]["fail_time"], out[2]["fail_time"])
    # the same arithmetic per scenario; XLA compiles the 67- and the 34-wide
    # programs separately, which may round a fused expression differently by
    # an ulp (seen once, in the final record's m̂), hence 1e-6 rather than ==
    for key in ("q", "dq", "u", "m_hat", "I"):
        np.testing.assert_allclose(out[1][key], out[2][key], rtol=1e-6, atol=1e-6, err_msg=key)
    # the gradient sums over the batch in another order: equal to float32 rounding
    np.testing.assert_allclose(out[1]["grad"], out[2]["grad"], rtol=1e-4, atol=1e-9)


@pytest.mark.slow
def test_core_speed_benchmark_runs_at_tiny_sizes(tmp_path, strict_json):
    """benchmarks/core_speed --quick, its numbers against expectations from
    outside the record: the steps of B scenarios over the duration at 1 ms,
    rates that are those steps over the times, times that fit in the wall time
    this test measured around the run, a first call that compiles, XLA's flop
    count within a factor of the jaxpr's count, and this machine's cores.
    Mutation that fails it: ``"median_steps_per_s": steps / t["min_s"]`` in ``core_speed._stats``."""
    t0 = time.perf_counter()
    res = subprocess.run([sys.executable, os.path.join(ROOT, "benchmarks", "core_speed.py"), "--quick",
                          "--skip", "gradient,compile,devices", "--out", str(tmp_path)],
                         capture_output=True, text=True, cwd=ROOT, env=dict(os.environ, PYTHONPATH=ROOT))
    wall = time.perf_counter() - t0
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-3000:]
    strict_json(tmp_path / "core_speed.json")  # no NaN / Infinity written
    data = jsonio.load(tmp_path / "core_speed.json")
    assert {r["impl"] for r in data["forward"]} == {"new"}  # no --baseline-rev: no baseline rows
    assert {(r["batch"], r["duration_s"]) for r in data["forward"]} == {(1, 0.1), (64, 0.05)}  # the quick sizes
    for r in data["forward"]:
        steps = r["batch"] * round(r["duration_s"] / 1e-3)  # B scenarios × the 1 ms steps of the duration
        assert r["steps"] == steps and r["repeats"] == 2, r
        assert r["median_steps_per_s"] == pytest.approx(steps / r["median_s"], rel=1e-12), r
        assert r["max_steps_per_s"] == pytest.approx(steps / r["min_s"], rel=1e-12), r
        assert r["min_s"] <= r["median_s"] < r["first_call_s"], r  # the first call compiles (seconds, not ms)
    # every call the records time ran inside the subprocess this test timed
    assert sum(r["first_call_s"] + r["repeats"] * r["min_s"] for r in data["forward"]) < wall
    fl = data["flops"]
    # XLA's cost analysis of the compiled step against another count of the same functions, the
    # elementwise arithmetic of their jaxprs (docs/performance.md: 1.24e3 executed, 0.88e3 intrinsic, 1.41x;
    # without the division of the controller's share by the 5 substeps of a period it would be 1.9x)
    assert 0.8 < fl["executed_flops_per_step"] / fl["intrinsic_flops_per_step"] < 1.7, fl
    assert fl["executed_plant_step_flops"] < fl["executed_flops_per_step"], fl  # the controller's share adds
    assert data["machine"]["cores"] == os.cpu_count()


#: the core before the performance work of issue 4 (the README's historical numbers)
BASELINE_REV = "3088e87"


@pytest.mark.slow
def test_core_speed_times_a_pinned_baseline_revision(tmp_path):
    """``--baseline-rev`` checks the revision out in a temporary git worktree,
    times its core in a subprocess beside the current one, and removes the
    worktree afterwards."""
    if subprocess.run(["git", "-C", ROOT, "cat-file", "-e", BASELINE_REV + "^{commit}"]).returncode != 0:
        pytest.skip(f"revision {BASELINE_REV} not in this clone")
    worktrees = lambda: {line.split()[0] for line in subprocess.run(
        ["git", "-C", ROOT, "worktree", "list"], capture_output=True, text=True).stdout.splitlines()}
    before = worktrees()
    res = subprocess.run([sys.executable, os.path.join(ROOT, "benchmarks", "core_speed.py"), "--quick",
                          "--skip", "gradient,compile,devices,flops", "--baseline-rev", BASELINE_REV,
                          "--out", str(tmp_path)],
                         capture_output=True, text=True, cwd=ROOT, env=dict(os.environ, PYTHONPATH=ROOT))
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-3000:]
    data = jsonio.load(tmp_path / "core_speed.json")
    rows = {(r["impl"], r["batch"]): r for r in data["forward"]}
    assert set(rows) == {("new", 1), ("new", 64), ("baseline", 1), ("baseline", 64)}
    assert all(r["median_steps_per_s"] > 0 for r in rows.values())
    assert data["baseline_rev"] == BASELINE_REV
    assert worktrees() == before  # the temporary worktree is gone


@pytest.mark.slow
def test_hlo_op_count_of_forward_and_gradient():
    """benchmarks/hlo_ops at a tiny size: the executed work per plant step is
    the order of the closed form (≈ 1.2·10³ elementwise ops), and the
    gradient's is a few times that (4.28× when this was last measured, at
    B = 1024; the upper bound catches a gradient that recomputes more,
    e.g. without the barriers inside ``accelerations_vjp``: 5.33×, 5.34× at
    B = 16).  B = 16 and 0.02 s, as in the grad_breakdown test below: the
    same forward and gradient programs (counts per step and scenario, the
    same at B = 32), which that test then loads from the session's cache."""
    from benchmarks import hlo_ops

    res = hlo_ops.measure(16, 0.02)
    assert 500 < res["forward_ops_per_step"] < 3000
    assert 2.5 < res["ops_ratio"] < 5.0, res
    assert res["gradient_kernels_per_step"] > res["forward_kernels_per_step"] > 10


@pytest.mark.slow
def test_grad_breakdown_probes_change_only_the_plant_adjoint():
    """benchmarks/grad_breakdown at a tiny size: its probes swap the plant
    step's adjoint for their trace only (the simulator's own gradient has the
    same value afterwards), and every timed program ran."""
    from benchmarks import grad_breakdown
    from benchmarks.core_speed import _batch, _objective

    gains = jax.tree.map(lambda x: jnp.asarray(x, jnp.float32), cj.PAPER_GAINS)
    _, g = _objective(cj.simulate, _batch(16), 0.02)
    before = g(gains)
    res = grad_breakdown.measure(16, 0.02, 1)  # clears JAX's caches: g is traced anew below
    after = g(gains)  # with the simulator's own adjoint again, or it would differ
    for a, b in zip(jax.tree.leaves(before), jax.tree.leaves(after)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert res["probe_changed_gradient"] == {"no_adjoint": True, "no_residuals": True}
    assert set(res["median_s"]) == {"forward", "gradient", "no_adjoint", "no_residuals"}
    # each part is the difference of the two programs its name says (the
    # docstring of benchmarks/grad_breakdown): swapping no_adjoint and
    # no_residuals in a formula, or reading min_s for median_s, fails here
    m, parts = res["median_s"], res["parts_s"]
    assert parts == {"primal": m["forward"], "bookkeeping": m["no_residuals"] - m["forward"],
                     "remat_and_residuals": m["no_adjoint"] - m["no_residuals"],
                     "plant_adjoint": m["gradient"] - m["no_adjoint"]}
    assert all(res["min_s"][k] <= m[k] for k in m)
    assert res["ratio_gradient_over_forward"] == m["gradient"] / m["forward"]
