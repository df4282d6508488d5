"""Synthetic logs from a "true" crane: the project's simulator under the LQR, with sensor quantisation and noise.

``make_log`` runs one log: a sequence of set-point moves (each the next
target after the previous one's time is up, the state carried over; the LQR
is a static state feedback, so the chained run is one run), recorded every
control period, so that the logged input is held exactly from one row to
the next.  The logged positions are what the sensors read:
round(q / resolution)·resolution + N(0, noise_std²) per coordinate (a noise
draw of its own, seeded); the logged velocities are the true ones (a fit
does not use them).  ``write_log`` writes it with ``trajectory.csv``'s
column names.
"""

from __future__ import annotations

import numpy as np

from ..common.io import write_table

#: The logged columns, as ``cranejax simulate`` names them in trajectory.csv.
POSITION_COLUMNS = ("theta_s", "x", "l", "theta_1", "theta_2")
VELOCITY_COLUMNS = ("dtheta_s", "dx", "dl", "dtheta_1", "dtheta_2")
INPUT_COLUMNS = ("tau_s", "F_x", "F_l")


def make_log(plant, targets, move_time: float, *, start=(0.0, 0.3, 0.3, 0.0, 0.0), resolution=(0.0,) * 5,
             noise_std=None, seed: int = 0, control_period: float = 0.005, dt: float = 0.001, lqr_mass=None):
    """One log of the crane ``plant`` (``CraneParams``) under the LQR
    (designed on the same plant, nominal cargo ``lqr_mass`` or the plant's),
    moving to each of ``targets`` ((θsd rad, x_d m, l_d m) each) for
    ``move_time`` s.  Returns {"t": (T,), "q": (T, 5) measured, "q_true",
    "dq": (T, 5) true, "u": (T, 3)} (NumPy float64)."""
    import jax

    jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp

    import cranejax as cj

    ctrl = cj.build_controller("lqr", params=plant, nominal_m_c=lqr_mass, design_target=tuple(targets[0]))
    q0, dq0 = np.asarray(start, float), np.zeros(5)
    ts, qs, dqs, us = [], [], [], []
    for k, target in enumerate(targets):
        sc = cj.scenario(plant=plant, start=tuple(q0), start_velocity=tuple(dq0), target=tuple(target))
        tr = cj.simulate(ctrl, sc, duration=move_time, dt=dt, control_period=control_period,
                         record_every=control_period, dtype=jnp.float64)
        if bool(tr.failed):
            raise RuntimeError(f"synthetic move {k} to {target} failed ({cj.FAIL_REASONS[int(tr.fail_reason)]})")
        t, q, dq, u = (np.asarray(a, float) for a in (tr.t, tr.q, tr.dq, tr.u))
        # a move's last row is the next move's first: same state, but its recorded input is the one the old
        # target asks for, not the one applied over the next period (the next move's first row has that one)
        cut = slice(None, -1 if k < len(targets) - 1 else None)
        ts.append(t[cut] + k * move_time)
        qs.append(q[cut])
        dqs.append(dq[cut])
        us.append(u[cut])
        q0, dq0 = q[-1], dq[-1]
    t, q, dq, u = (np.concatenate(a) for a in (ts, qs, dqs, us))
    meas = quantise(q, resolution)
    if noise_std is not None and any(noise_std):
        meas = meas + np.random.default_rng(seed).normal(size=q.shape) * np.asarray(noise_std, float)
    return {"t": t, "q": meas, "q_true": q, "dq": dq, "u": u}


def quantise(q, resolution):
    """round(q / r)·r per coordinate (r = 0: exact)."""
    r = np.asarray(resolution, float)
    safe = np.where(r > 0, r, 1.0)
    return np.where(r > 0, np.round(q / safe) * safe, q)


def write_log(path, log) -> None:
    """Write ``log`` as a CSV with trajectory.csv's column names (t,
    positions, velocities, inputs), 17 significant digits."""
    cols = ["t", *POSITION_COLUMNS, *VELOCITY_COLUMNS, *INPUT_COLUMNS]
    write_table(path, cols, np.concatenate([log["t"][:, None], log["q"], log["dq"], log["u"]], axis=1))
