"""The per-period measurement and output sequence of a closed-loop run: what
an exported controller is checked against.

``closed_loop_sequences(controller, scenario, duration)`` simulates one
scenario sampled (record every control period) and returns, for every
control instant k = 0 … N−1 (N = duration / T_s):

- ``meas`` (N, 5) the positions the controller read at t_k (after the
  sensors' quantisation and seeded noise, by the simulator's own
  ``measurement`` stage), or (N, 10) with the velocities the LQR reads
  appended (the true q̇: the sampled LQR gets them unquantised);
- ``u`` (N, 3) the input the simulator applied from t_k (after saturation);
- ``q0`` (5,) and ``target`` (3,) for ``init``.

A run that fails (the simulator freezes it) is refused: its frozen samples
are not what a controller would have seen.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np


def closed_loop_sequences(controller, scenario, duration: float = 30.0, control_period: float = 5e-3,
                          dt: float = 1e-3, dtype=jnp.float64):
    """(meas, u, q0, target) as NumPy float64 (see the module docstring)."""
    from ..sim.rollout import measurement, simulate

    traj = simulate(controller, scenario, duration=duration, dt=dt, control_period=control_period,
                    record_every=control_period, dtype=dtype)
    if bool(np.asarray(traj.failed)):
        raise ValueError(f"closed_loop_sequences: the run failed at {float(traj.fail_time):.3f} s")
    reads_velocity = type(controller).reads_velocity
    sc = jax.tree.map(lambda x: jnp.asarray(x, dtype) if jnp.issubdtype(jnp.asarray(x).dtype, jnp.floating) else x,
                      scenario)
    n = traj.q.shape[0] - 1  # the last sample starts no period
    k = jnp.arange(n, dtype=jnp.int32)
    meas = jax.jit(jax.vmap(lambda q, dq, k: measurement(sc, q, dq, k, reads_velocity)))(traj.q[:n], traj.dq[:n], k)
    m = np.asarray(meas.q, dtype=np.float64)
    if reads_velocity:
        m = np.concatenate([m, np.asarray(meas.dq, dtype=np.float64)], axis=1)
    return m, np.asarray(traj.u[:n], dtype=np.float64), np.asarray(scenario.q0, float), np.asarray(scenario.target, float)
