"""MJX peer (``mujoco-mjx``, MuJoCo in JAX) on the JAX CPU backend.

The MJCF model of ``mujoco_impl`` (RK4, 1 ms), the same controller in ``jax.numpy``, the
same sampled-data loop: ``vmap`` over scenarios, ``lax.scan`` over 5 ms periods, 5
``mjx.step`` calls per period with ``ctrl`` held.  Optional: ``IMPORT_ERROR`` says why not.
"""

from __future__ import annotations

import numpy as np

from . import controller as ctl
from .mujoco_impl import Q_FROM_QPOS, QPOS_FROM_Q, load_model
from .scenario import SUBSTEPS, TS, exp1_batch, n_periods

try:
    import logging

    logging.getLogger().setLevel(logging.ERROR)   # mjx logs a warp import failure
    import jax
    import jax.numpy as jnp
    from mujoco import mjx
    IMPORT_ERROR = None
except Exception as exc:  # pragma: no cover - depends on the environment
    mjx = None
    IMPORT_ERROR = f"{type(exc).__name__}: {exc}"


def make_rollout(batch: int, duration_s: float, dtype=np.float32):
    """(fn, args): jitted batched MJX closed loop of Exp. 1; fn(*args) returns final q (B, 5).

    float64 needs x64 enabled (MJX follows JAX's default float type).
    """
    if mjx is None:
        raise RuntimeError(f"mujoco-mjx not importable: {IMPORT_ERROR}")
    m = load_model()
    mx = mjx.put_model(m)
    n = n_periods(duration_s)
    to_qpos, to_q = jnp.asarray(QPOS_FROM_Q), jnp.asarray(Q_FROM_QPOS)

    def one(q0, target):
        d = mjx.make_data(mx).replace(qpos=q0[to_qpos])

        def period(carry, _):
            d, c = carry
            q_act = d.qpos[to_q][:3]
            u = ctl.control_law(jnp, q_act, target, q0[2], c)
            c = ctl.ctrl_zoh(jnp, c, q_act, target, TS)
            d = d.replace(ctrl=u[:3])
            d = jax.lax.fori_loop(0, SUBSTEPS, lambda _, dd: mjx.step(mx, dd), d)
            return (d, c), None

        (d, _), _ = jax.lax.scan(period, (d, ctl.initial_ctrl_state(jnp, q0)), None, length=n)
        return d.qpos[to_q]

    q0, _, target = exp1_batch(batch, dtype)
    return jax.jit(jax.vmap(one)), (jnp.asarray(q0), jnp.asarray(target))
