"""Lyapunov monitor of eq. (17) and metrics."""

import math

import jax.numpy as jnp
import numpy as np
import pytest

import cranejax as cj
from cranejax import metrics

DAMPED = cj.DAMPED_GAINS


def test_lyapunov_nonincreasing_when_mcs_negligible():
    """With k_m2 → 0 the I-dependence that eq. (18) ignores vanishes, so along
    a continuous-time trajectory V̇ = −Σ φ q̇_v² ≤ 0 up to integration error."""
    ctrl = cj.AdaptiveController(gains=DAMPED.replace(km2=np.asarray(1e-9)))
    sc = cj.scenario(start=(0.0, 0.0, 0.3, 0.1, -0.1))
    tr = cj.simulate(ctrl, sc, duration=3.0, continuous=True, dtype=jnp.float64, record_every=0.01)
    V = np.asarray(cj.lyapunov(ctrl, sc.plant, tr))
    assert V.shape == (301,) and np.all(V >= 0)
    assert V[-1] < 0.5 * V[0]
    assert np.diff(V).max() < 1e-7 * V[0]
    # ... and the monitor can detect an increase: a kick that speeds up both
    # swings at t = 1.5 s raises V there (by the kinetic energy it adds), and
    # only there
    kicked = cj.scenario(start=(0.0, 0.0, 0.3, 0.1, -0.1), kick_time=1.5, kick_dq=(0, 0, 0, -1.0, 1.0))
    tk = cj.simulate(ctrl, kicked, duration=3.0, continuous=True, dtype=jnp.float64, record_every=0.01)
    dV = np.diff(np.asarray(cj.lyapunov(ctrl, kicked.plant, tk)))
    assert int(np.argmax(dV)) == 150 and dV[150] > 1e-3 * V[0]
    assert np.delete(dV, 150).max() < 1e-7 * V[0]


def test_lyapunov_batched_shape():
    ctrl = cj.AdaptiveController(gains=DAMPED)
    batch = cj.stack_scenarios([cj.scenario(), cj.scenario(m_c=2.0)])
    tr = cj.simulate(ctrl, batch, duration=0.2, dtype=jnp.float64)
    assert cj.lyapunov(ctrl, batch.plant, tr).shape == (2, 21)


def _fake(q, t, target):
    T = len(t)
    return cj.Trajectory(t=np.asarray(t), q=np.asarray(q), dq=np.zeros((T, 5)), u=np.zeros((T, 3)),
                         m_hat=np.linspace(0, 1, T), controller_state=None, target=np.asarray(target),
                         failed=np.asarray(False), fail_time=np.asarray(np.inf))


def test_metrics_on_a_known_trajectory():
    t = np.arange(11) * 1.0
    q = np.zeros((11, 5))
    q[:, 0] = [0, 0.5, 0.81, 0.77, 0.786, 0.785, 0.785, 0.785, 0.785, 0.785, 0.785]
    q[:, 1] = 0.5
    q[:, 2] = 0.5
    q[:, 3] = [0, 0.2, -0.1, 0.05, 0.02, 0.005, 0.004, 0.0, 0.0, 0.0, 0.0]
    tr = _fake(q, t, (0.785, 0.5, 0.5))
    s = metrics.summary(tr)
    assert float(s["peak_swing"]) == pytest.approx(0.2)
    assert float(s["residual_swing"]) == pytest.approx(0.005)
    # θs band = max(2 % of 0.785, 0.5°) = 0.0157 rad: |e| ≤ band from t = 3 s on
    assert float(s["settling_time"][0]) == pytest.approx(3.0)
    assert float(s["swing_settling_time"]) == pytest.approx(5.0)  # below 0.5° = 0.0087 rad from 5 s
    assert float(s["final_m_hat"]) == pytest.approx(1.0)
    q2 = q.copy()
    q2[-1, 0] = 1.0  # leaves the band at the end: never settled
    assert math.isinf(float(metrics.settling_times(_fake(q2, t, (0.785, 0.5, 0.5)))[0]))


def test_summary_of_a_failed_run_has_no_final_or_settling_values():
    """A failed run is frozen at its last good state: metrics.AFTER_FAILURE are
    NaN (not available); failed, fail_time and the peak swing stay."""
    t = np.arange(11) * 1.0
    q = np.zeros((11, 5))
    q[:, 1:3] = 0.5
    q[:4, 3] = [0, 0.3, 0.9, 1.2]
    q[4:, 3] = 1.2  # frozen from the failure on
    tr = _fake(q, t, (0.0, 0.5, 0.5)).replace(failed=np.asarray(True), fail_time=np.asarray(3.5))
    s = metrics.summary(tr)
    assert set(metrics.AFTER_FAILURE) == {"final_error", "residual_swing", "settling_time", "swing_settling_time",
                                          "final_m_hat", "arrival_time", "sway_settling_after_arrival", "final_sway"}
    for key in metrics.AFTER_FAILURE:
        assert np.all(np.isnan(np.asarray(s[key]))), key
    assert float(s["peak_swing"]) == pytest.approx(1.2) and bool(s["failed"]) and float(s["fail_time"]) == 3.5
    ok = metrics.summary(_fake(q, t, (0.0, 0.5, 0.5)))  # the same record, not flagged: real values
    assert not any(np.any(np.isnan(np.asarray(ok[key]))) for key in metrics.AFTER_FAILURE)


def test_acceptance_measure_on_a_known_trajectory():
    """Arrival = the latest axis settling; sway = √((l sinθ1 cosθ2)² + (l sinθ2)²);
    the sway time counts from arrival; never arriving or never settling is inf."""
    t = np.arange(11) * 1.0
    q = np.zeros((11, 5))
    q[:, 0] = 0.785
    q[:, 1] = [0, 0.1, 0.3, 0.45, 0.49, 0.5, 0.5, 0.5, 0.5, 0.5, 0.5]  # x inside 5 mm from t = 4 s (0.49: 10 mm, out)
    q[:, 1][4] = 0.497  # 3 mm: inside from t = 4 s
    q[:, 2] = 0.5
    q[:, 3] = [0, 0.1, 0.1, 0.05, 0.04, 0.02, 0.012, 0.009, 0.002, 0.0, 0.0]
    q[:, 4] = [0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.006, 0.0, 0.0, 0.0]
    tr = _fake(q, t, (0.785, 0.5, 0.5))
    assert float(metrics.arrival_time(tr)) == 4.0
    sway = np.asarray(metrics.cargo_sway(tr))
    by_hand = np.hypot(0.5 * np.sin(q[:, 3]) * np.cos(q[:, 4]), 0.5 * np.sin(q[:, 4]))
    np.testing.assert_allclose(sway, by_hand, rtol=1e-12)
    assert sway[6] > 0.005 and sway[7] > 0.005 and sway[8] < 0.005  # 6.0 mm, 5.6 mm (θ2 adds), 1 mm
    assert float(metrics.sway_settling_after_arrival(tr)) == 8.0 - 4.0
    assert float(metrics.sway_settling_after_arrival(tr, tolerance=0.03)) == 0.0  # already inside at arrival
    s = metrics.summary(tr)
    assert float(s["arrival_time"]) == 4.0 and float(s["sway_settling_after_arrival"]) == 4.0
    assert float(s["final_sway"]) == 0.0
    never = q.copy()
    never[:, 1] = 0.4  # the trolley never arrives
    assert math.isinf(float(metrics.sway_settling_after_arrival(_fake(never, t, (0.785, 0.5, 0.5)))))
    swinging = q.copy()
    swinging[-1, 3] = 0.05  # sway out of tolerance at the end: never settles
    assert math.isinf(float(metrics.sway_settling_after_arrival(_fake(swinging, t, (0.785, 0.5, 0.5)))))


def test_the_metric_table_is_the_robustness_columns_for_any_batch():
    """``metrics.table``: one float64 column per metric of the robustness CSV (but ``success``),
    shape (...) per scenario; a single run gives scalars (simulate's metrics.json row)."""
    from cranejax.robustness import METRICS

    batch = cj.stack_scenarios([cj.scenario(), cj.scenario(m_c=2.0)])
    tr = cj.simulate(cj.AdaptiveController(gains=DAMPED), batch, duration=0.2, dtype=jnp.float64)
    t = metrics.table(tr, batch.plant.m_c)
    assert list(t) == [m for m in METRICS if m != "success"]
    assert all(v.shape == (2,) and v.dtype == np.float64 for v in t.values())
    s = metrics.summary(tr)
    np.testing.assert_array_equal(t["final_error_x_m"], np.asarray(s["final_error"])[:, 1])
    np.testing.assert_allclose(t["m_hat_error_kg"], np.asarray(s["final_m_hat"]) - [1.0, 2.0])
    np.testing.assert_array_equal(t["max_abs_F_l"], np.abs(np.asarray(tr.u))[:, :, 2].max(axis=1))
    one = metrics.table(cj.simulate(cj.AdaptiveController(gains=DAMPED), cj.scenario(), duration=0.2), 1.0)
    assert all(np.shape(v) == () for v in one.values())
