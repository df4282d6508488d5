"""Smoke test of the benchmark harness (``python -m benchmarks --quick``) and its peers.

The harness runs in a subprocess (its own JAX flags and x64 state), at tiny sizes; the
checks read its bench.json.  Also: the hand-derived dynamics the NumPy peer uses equal the
autodiff Lagrangian of the reference.
"""

import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cranejax.common import jsonio

pytestmark = pytest.mark.bench

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

HAVE_MUJOCO = importlib.util.find_spec("mujoco") is not None
RECORD_KEYS = {"impl", "dtype", "batch"}
TIMED_KEYS = {"median_steps_per_s", "min_steps_per_s", "repeats", "compile_s", "note",
              "n_steps", "finite_fraction"}


@pytest.fixture(scope="module")
def bench(tmp_path_factory, strict_json):
    out = tmp_path_factory.mktemp("bench")
    # the harness's smoke run (--quick: "its timings are not meaningful")
    proc = subprocess.run([sys.executable, "-m", "benchmarks", "--quick", "--out", str(out)],
                          cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert (out / "throughput.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    strict_json(out / "bench.json")  # no NaN / Infinity written
    return jsonio.load(out / "bench.json")


@pytest.mark.slow
def test_machine_info(bench):
    m = bench["machine"]
    for key in ("cpu_model", "cores", "python", "date_utc", "versions"):
        assert m[key], key
    assert m["versions"]["jax"] and m["versions"]["numpy"]


@pytest.mark.slow
def test_records_have_required_keys(bench):
    recs = bench["records"]
    assert recs
    assert not [r for r in recs if "error" in r], [r for r in recs if "error" in r]
    for r in recs:
        assert RECORD_KEYS <= set(r), r
        if r.get("skipped"):
            assert r["reason"], r
        else:
            assert TIMED_KEYS <= set(r), r
            assert r["median_steps_per_s"] >= r["min_steps_per_s"] > 0
            assert r["repeats"] >= 2
            assert r["finite_fraction"] == 1.0
    timed = {r["impl"] for r in recs if not r.get("skipped")}
    assert {"reference_jax", "numpy", "scipy_solve_ivp"} <= timed
    assert "cranejax" in timed   # the simulator itself is never skipped


@pytest.mark.slow
def test_peers_agree_with_numpy_reference(bench):
    """Every sampled-data closed-loop peer ends where the float64 NumPy loop does."""
    for r in bench["records"]:
        if r.get("skipped") or not r["closed_loop"] or not r["sampled_data"]:
            continue
        tol = 1e-9 if r["dtype"] == "float64" else 1e-4
        assert r["max_abs_err_vs_numpy_f64"] < tol, r


#: Elementwise arithmetic primitives (XLA counts them as flops; sin, cos, sqrt, ... are its transcendentals).
ARITHMETIC = {"add", "sub", "mul", "div", "neg", "max", "min", "abs", "sign", "select_n", "integer_pow", "square"}


def jaxpr_arithmetic(jaxpr) -> int:
    """Elements computed by the arithmetic equations of ``jaxpr`` and its sub-jaxprs."""
    import math

    import jax.extend

    n = 0
    for eqn in jaxpr.eqns:
        if eqn.primitive.name in ARITHMETIC:
            n += max(math.prod(v.aval.shape) for v in eqn.outvars)
        for p in eqn.params.values():
            for sub in p if isinstance(p, (tuple, list)) else (p,):
                if isinstance(sub, (jax.extend.core.ClosedJaxpr, jax.extend.core.Jaxpr)):
                    n += jaxpr_arithmetic(getattr(sub, "jaxpr", sub))
    return n


def closed_form_period_arithmetic() -> float:
    """The closed-form control period's elementwise arithmetic per plant step, counted in its jaxpr
    (another count than XLA's cost analysis of the compiled program, which benchmarks/flops reads)."""
    import jax
    import jax.numpy as jnp

    from benchmarks import closed_form, flops
    from benchmarks import controller as ctl
    from benchmarks.scenario import Q0_EXP1, SUBSTEPS, TARGET_EXP1

    q = jnp.asarray(Q0_EXP1, "float32")
    args = (q, jnp.zeros_like(q), ctl.initial_ctrl_state(jnp, q), jnp.asarray(TARGET_EXP1, "float32"), q[2])
    period = flops._period_fn(lambda q_, dq_, u_: closed_form.accel(jnp, q_, dq_, u_))
    return jaxpr_arithmetic(jax.make_jaxpr(period)(*args).jaxpr) / SUBSTEPS


@pytest.mark.slow
def test_flops_ceiling(bench):
    """The ceiling's numbers against independent expectations: the closed-form step's flops within
    25 % of its jaxpr's arithmetic (XLA simplifies a little: 1819 against 2049 on jax 0.10), the peak
    cores × clock × 32 flop/cycle in float32 (16 in float64) with this machine's cores and a real
    clock, and each timed record's fraction of the peak its rate × those flops over its dtype's peak.
    Mutation that fails it: ``/ SUBSTEPS`` dropped from ``flops_per_step`` in ``flops.count_period``."""
    fl = bench["flops"]
    fps = fl["per_scenario_step"]["closed_form"]["flops_per_step"]
    ref = closed_form_period_arithmetic()
    assert 0.75 * ref < fps < 1.25 * ref, (fps, ref)
    peak = fl["peak"]
    for dtype, per_cycle in (("float32", 32), ("float64", 16)):
        p = peak[dtype]
        assert p["cores"] == os.cpu_count() and 0.5 < p["ghz"] < 6.0, p  # a CPU clock, GHz
        assert p["peak_flops"] == pytest.approx(os.cpu_count() * p["ghz"] * 1e9 * per_cycle, rel=1e-12), p
    timed = [r for r in bench["records"] if not r.get("skipped")]
    assert {r["dtype"] for r in timed} == {"float32", "float64"}
    for r in timed:
        assert r["flops_per_step"] == fps, r
        assert r["fraction_of_peak"] == pytest.approx(r["median_steps_per_s"] * fps / peak[r["dtype"]]["peak_flops"],
                                                      rel=1e-12), r
        assert r["fraction_of_peak"] < 1, r  # no machine runs above its peak


@pytest.mark.slow
def test_mujoco_reported(bench):
    recs = [r for r in bench["records"] if r["impl"].startswith("mujoco")]
    assert recs
    if not HAVE_MUJOCO:
        assert all(r.get("skipped") and "mujoco" in r["reason"] for r in recs)
        assert bench["checks"]["mujoco"]["skipped"]
        return
    assert not any(r.get("skipped") for r in recs if r["batch"] <= 4)
    chk = bench["checks"]["mujoco"]
    assert chk["cargo_position_max_abs_m"] < 1e-12
    assert chk["openloop_vs_lagrangian_max_abs"] < 1e-8


def test_closed_form_matches_autodiff_lagrangian():
    import jax
    import jax.numpy as jnp

    from benchmarks import closed_form, reference_jax

    rng = np.random.default_rng(1)
    q = rng.uniform(-1.2, 1.2, (16, 5))
    q[:, 2] = rng.uniform(0.05, 1.0, 16)
    dq, u = rng.normal(size=(16, 5)), rng.normal(size=(16, 5))
    def ref(q, dq, u):
        return (reference_jax.mass_matrix(q), reference_jax.bias_forces(q, dq),
                reference_jax.accel(q, dq, u))

    with jax.enable_x64(True):
        m_ref, b_ref, a_ref = jax.jit(jax.vmap(ref))(*(jnp.asarray(a) for a in (q, dq, u)))
    np.testing.assert_allclose(closed_form.mass_matrix(np, q), m_ref, rtol=0, atol=1e-12)
    np.testing.assert_allclose(closed_form.bias_forces(np, q, dq), b_ref, rtol=0, atol=1e-11)
    np.testing.assert_allclose(closed_form.accel(np, q, dq, u), a_ref, rtol=1e-10, atol=1e-10)
    # the hoist gravity term is -m_c g cos(th1) cos(th2)
    g_hoist = closed_form.bias_forces(np, q, np.zeros_like(q))[:, 2]
    np.testing.assert_allclose(g_hoist, -9.8 * np.cos(q[:, 3]) * np.cos(q[:, 4]), atol=1e-12)


def test_time_alternating_calls_each_first_then_in_turn():
    from benchmarks.timing import time_alternating, time_one

    calls = []
    t = time_alternating({"a": lambda: calls.append("a"), "b": lambda: calls.append("b")}, repeats=3)
    assert calls == ["a", "b"] * 4  # the first calls, then three rounds alternated
    assert len(t["a"]["times_s"]) == len(t["a"]["cpu_s"]) == 3 and t["a"]["first_s"] >= 0
    assert t["b"]["min_s"] <= t["b"]["median_s"] <= t["b"]["max_s"]
    calls.clear()
    s = time_one(lambda: calls.append("c"), repeats=2, first=False)
    assert calls == ["c", "c"] and s["first_s"] is None and len(s["times_s"]) == 2
    assert time_one(lambda: None, repeats=0)["median_s"] is None


def test_the_peers_run_the_cores_controller():
    """The NumPy and JAX peers advance the filter by the core's exact zero-order hold: in
    float64 they end where ``cranejax.simulate`` does to rounding (with one RK4 step of the
    filter per period instead, the core was 1.6e-10 away after 1 s)."""
    import jax

    from benchmarks import numpy_impl
    from benchmarks.registry import REGISTRY

    with jax.enable_x64(True):
        fn, args = REGISTRY["cranejax"].make(4, 1.0, "float64")
        core = np.asarray(fn(*args))
    fn, args = numpy_impl.make_rollout(4, 1.0, np.float64)
    assert np.abs(core - fn(*args)[0]).max() < 1e-12
