"""Scalar metrics of recorded trajectories (batch-friendly, plain jnp).

Every function takes a ``Trajectory`` whose arrays have shape (..., T, n) and
returns arrays of shape (...) (or (..., 3) per actuated axis).  Angles in rad,
lengths in m, times in s.

Failed runs.  The simulator freezes a failed scenario at its last good state
(``Trajectory.failed``, ``fail_time``), so anything read from the end of the
record or from how the run settles would describe that frozen state, not the
run.  ``summary`` therefore reports the keys of ``AFTER_FAILURE`` as NaN
("not available") for a failed scenario; ``failed``, ``fail_time`` and the
peak swing (the largest swing up to the failure) stay.  This is the one place
that rule lives: ``cranejax simulate`` (metrics.json: null), the robustness
studies (metrics.csv: nan; their percentiles skip failed scenarios) and the
tuning evaluation (evaluation.md: —) all read it from here.

The table.  ``table`` flattens ``summary`` once, under one naming, into one
float64 NumPy column per metric (units in the names: ``peak_swing_deg``,
``settling_time_x_s``, ``final_error_l_m``, ``max_abs_F_x`` …).  The
robustness studies write it as metrics.csv (its columns and their meaning:
``cranejax.robustness.METRICS``), ``cranejax simulate`` builds
metrics.json from its one row and the tuning evaluation its statistics.

Acceptance (the crane buyer's test; docs/acceptance.md).  A container-crane
tender accepts an anti-sway system when, with rated load and 10 m of rope,
the load's sway settles within ±50 mm in under 5 s after the trolley stops.
Here:

- ``arrival_time``: when every actuated axis is inside its settling band for
  good (the latest of ``settling_times``: max(2 % of the move, 0.5° / 5 mm));
  inf if some axis never arrives;
- ``cargo_sway``: the cargo's horizontal offset from the hook (the trolley),
  from the kinematics c − x·e_r = (l sinθ1 cosθ2)·e_r + (l sinθ2)·e_t (+ a
  vertical part), so sway = √((l sinθ1 cosθ2)² + (l sinθ2)²), m;
- ``sway_settling_after_arrival``: from the arrival until the sway stays
  ≤ the tolerance for good, s (0 when it already does at arrival); inf when
  the run never arrives or the sway never settles; NaN for a failed run.

Default tolerance ``SWAY_TOLERANCE`` = 5 mm: the tender's ±50 mm at 10 m of
rope scaled by rope length to the rig's 1 m (l_M); by swing angle the same
tender is 0.29° (asin(0.05/10)), i.e. 2.5 mm at the paper's l_d = 0.5 m.
The 5 s window is kept unscaled (``ACCEPTANCE_WINDOW``; Froude scaling
√(1/10) would make it 1.6 s).
"""

from __future__ import annotations

from types import SimpleNamespace

import jax
import jax.numpy as jnp
import numpy as np

from ..common import stored
from ..common.units import DEG_PER_RAD, RAD_PER_DEG

#: Settling bands: max(SETTLE_FRACTION·|commanded move|, floor) per axis (θs rad, x m, l m).
SETTLE_FRACTION = 0.02
SETTLE_FLOOR = (0.5 * RAD_PER_DEG, 0.005, 0.005)
#: Swing is settled once max(|θ1|, |θ2|) stays below this, rad (0.5°).
SWING_BAND = 0.5 * RAD_PER_DEG
#: ``summary`` keys that a failed run does not have (NaN there): they read the
#: final (frozen) state or the settling of the run.
AFTER_FAILURE = ("final_error", "residual_swing", "settling_time", "swing_settling_time", "final_m_hat",
                 "arrival_time", "sway_settling_after_arrival", "final_sway")
#: Acceptance: sway tolerance, m (the tender's ±50 mm at 10 m rope, scaled by
#: rope length to the rig's 1 m), and the window after arrival it must settle in, s.
SWAY_TOLERANCE = 0.005
ACCEPTANCE_WINDOW = 5.0


def swing(traj):
    """max(|θ1|, |θ2|) at each sample, rad, shape (..., T)."""
    return jnp.max(jnp.abs(traj.q[..., 3:5]), axis=-1)


def errors(traj):
    """Positioning errors q_i − q_di for (θs, x, l), shape (..., T, 3)."""
    return traj.q[..., :3] - traj.target[..., None, :]


def final_error(traj):
    """Errors at the last sample, shape (..., 3)."""
    return errors(traj)[..., -1, :]


def peak_swing(traj):
    """Largest max(|θ1|, |θ2|) over the run, rad, shape (...)."""
    return jnp.max(swing(traj), axis=-1)


def residual_swing(traj, after: float = 5.0):
    """Largest max(|θ1|, |θ2|) for t ≥ ``after`` s, rad, shape (...); NaN
    when the run ends before ``after`` (no sample to judge, not a zero)."""
    mask = traj.t >= after
    return jnp.where(jnp.any(mask), jnp.max(jnp.where(mask, swing(traj), 0.0), axis=-1), jnp.nan)


def _settling(signal, band, t):
    """Time after which |signal| ≤ band for good (inf if it never settles).
    signal (..., T), band (...) or scalar, t (T,)."""
    outside = jnp.abs(signal) > band[..., None] if jnp.ndim(band) else jnp.abs(signal) > band
    # index of the last sample outside the band; settled from the next sample on
    T = t.shape[0]
    idx = jnp.arange(T)
    last_out = jnp.max(jnp.where(outside, idx, -1), axis=-1)
    settled_at = jnp.where(last_out + 1 < T, t[jnp.clip(last_out + 1, 0, T - 1)], jnp.inf)
    return jnp.where(outside[..., -1], jnp.inf, settled_at)


def settling_times(traj):
    """Settling time per axis (θs, x, l), s, shape (..., 3): when |e_i| enters
    max(2 % of the commanded move, floor) for good; inf if it never does."""
    e = errors(traj)
    move = jnp.abs(traj.target - traj.q[..., 0, :3])
    band = jnp.maximum(SETTLE_FRACTION * move, jnp.asarray(SETTLE_FLOOR, e.dtype))
    return jnp.stack([_settling(e[..., i], band[..., i], traj.t) for i in range(3)], axis=-1)


def swing_settling_time(traj):
    """When max(|θ1|, |θ2|) drops below 0.5° for good, s, shape (...)."""
    return _settling(swing(traj), jnp.asarray(SWING_BAND, traj.q.dtype), traj.t)


def arrival_time(traj):
    """When every actuated axis (θs, x, l) is inside its settling band for
    good: the latest of ``settling_times``, s, shape (...); inf if never."""
    return jnp.max(settling_times(traj), axis=-1)


def cargo_sway(traj):
    """The cargo's horizontal offset from the hook, m, shape (..., T):
    √((l sinθ1 cosθ2)² + (l sinθ2)²) (radial and tangential components)."""
    l, t1, t2 = traj.q[..., 2], traj.q[..., 3], traj.q[..., 4]
    radial, tangential = l * jnp.sin(t1) * jnp.cos(t2), l * jnp.sin(t2)
    return jnp.sqrt(radial * radial + tangential * tangential)


def sway_settling_after_arrival(traj, tolerance: float = SWAY_TOLERANCE):
    """Time from ``arrival_time`` until ``cargo_sway`` stays ≤ ``tolerance``
    (m) for good, s, shape (...): 0 if it already does at arrival, inf if the
    run never arrives or the sway never settles."""
    arrive = arrival_time(traj)
    settle = _settling(cargo_sway(traj), jnp.asarray(tolerance, traj.q.dtype), traj.t)
    return jnp.where(jnp.isinf(arrive), jnp.inf, jnp.maximum(settle - arrive, 0.0))


def not_available_after_failure(metrics: dict, failed) -> dict:
    """``metrics`` (a dict of arrays of shape (...) or (..., k)) with the keys of
    ``AFTER_FAILURE`` set to NaN where ``failed`` (shape (...)) is true."""
    failed = jnp.asarray(failed, bool)
    out = dict(metrics)
    for key in AFTER_FAILURE:
        v = jnp.asarray(out[key])
        mask = failed.reshape(failed.shape + (1,) * (v.ndim - failed.ndim))
        out[key] = jnp.where(mask, jnp.nan, v)
    return out


def summary(traj, residual_after: float = 5.0, sway_tolerance: float = SWAY_TOLERANCE) -> dict:
    """The standard metrics as a dict of arrays (shape (...) or (..., 3)):
    final_error, peak_swing, residual_swing, settling_time (θs, x, l),
    swing_settling_time, final_m_hat, failed, fail_time, and the acceptance
    measure: arrival_time, sway_settling_after_arrival (for ``sway_tolerance``
    m), final_sway (m).  For a failed scenario the keys of ``AFTER_FAILURE``
    are NaN (see the module doc).

    Computed as one compiled program (``_summary_program``) rather than op by
    op: called on a concrete trajectory, its ≈ 60 small operations would each
    be traced, compiled (or loaded from the compilation cache) and
    dispatched, most of 2 s of a ``cranejax simulate`` run's start-up;
    with the compilation cache on, a later process loads it without tracing
    (``cranejax.common.stored``).  Inside a traced function (tuning's cost)
    it is inlined as before."""
    return stored.call(_summary_program, "summary", (traj.t, traj.q, traj.target, traj.m_hat, traj.failed,
                                                     traj.fail_time, residual_after, sway_tolerance))


@jax.jit
def _summary_program(t, q, target, m_hat, failed, fail_time, residual_after, sway_tolerance) -> dict:
    traj = SimpleNamespace(t=t, q=q, target=target, m_hat=m_hat, failed=failed, fail_time=fail_time)
    return not_available_after_failure({
        "final_error": final_error(traj),
        "peak_swing": peak_swing(traj),
        "residual_swing": residual_swing(traj, residual_after),
        "settling_time": settling_times(traj),
        "swing_settling_time": swing_settling_time(traj),
        "final_m_hat": traj.m_hat[..., -1],
        "arrival_time": arrival_time(traj),
        "sway_settling_after_arrival": sway_settling_after_arrival(traj, sway_tolerance),
        "final_sway": cargo_sway(traj)[..., -1],
        "failed": traj.failed,
        "fail_time": traj.fail_time,
    }, traj.failed)


#: ``Trajectory.fail_reason`` code of a non-finite state (``cranejax.FAIL_REASONS[1]``).
FAIL_NONFINITE = 1


def table(traj, m_c, residual_after: float = 5.0, sway_tolerance: float | None = None) -> dict:
    """``summary`` as one table: {column: float64 NumPy array of shape (...)},
    one entry per scenario (see the module doc).  ``m_c``: the true cargo mass(es), kg, for
    ``m_hat_error_kg`` (final m̂_c − m_c); ``sway_tolerance`` m (None: ``SWAY_TOLERANCE``).
    ``failed`` and ``nonfinite`` (the state went non-finite, ``Trajectory.fail_reason``) are 0/1;
    the keys of ``AFTER_FAILURE`` are NaN for a failed scenario, as in ``summary``."""
    tol = SWAY_TOLERANCE if sway_tolerance is None else sway_tolerance
    s = {k: np.asarray(v, dtype=float) for k, v in summary(traj, residual_after, tol).items()}
    fe, st = s["final_error"], s["settling_time"]
    peak_u = np.max(np.abs(np.asarray(traj.u, dtype=float)), axis=-2)  # over time: (..., 3)
    return {
        "failed": s["failed"],
        "fail_time_s": s["fail_time"],
        # failed runs are frozen at their last finite state, so the records stay
        # finite; the simulator's failure reason says whether the state went non-finite
        "nonfinite": (np.asarray(traj.fail_reason) == FAIL_NONFINITE).astype(float),
        "peak_swing_deg": s["peak_swing"] * DEG_PER_RAD,
        "residual_swing_deg": s["residual_swing"] * DEG_PER_RAD,
        "swing_settling_time_s": s["swing_settling_time"],
        "settling_time_theta_s_s": st[..., 0],
        "settling_time_x_s": st[..., 1],
        "settling_time_l_s": st[..., 2],
        "final_error_theta_s_deg": fe[..., 0] * DEG_PER_RAD,
        "final_error_x_m": fe[..., 1],
        "final_error_l_m": fe[..., 2],
        "final_m_hat_kg": s["final_m_hat"],
        "m_hat_error_kg": s["final_m_hat"] - np.asarray(m_c, dtype=float),
        "max_abs_tau_s": peak_u[..., 0],
        "max_abs_F_x": peak_u[..., 1],
        "max_abs_F_l": peak_u[..., 2],
        "arrival_time_s": s["arrival_time"],
        "sway_settling_after_arrival_s": s["sway_settling_after_arrival"],
        "final_sway_m": s["final_sway"],
    }
