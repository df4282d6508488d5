"""Gradients through quantised sensors (``cranejax.sim.rollout.measurement``).

Rounding has derivative 0 almost everywhere, so a plain ``jnp.round`` cuts
every sensor path out of ``jax.grad``: the gradient of a quantised closed loop
then disagrees with finite differences, even in sign (measured: dJ/dk_swing[0]
= +0.014 against −0.075 by central differences).  The simulator takes the
rounding's derivative as the identity (straight-through) while keeping the
value exactly round(q/step)·step."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import cranejax
from cranejax.sim.rollout import measurement

# Table II of the paper: θs 0.036°, x 0.013 mm, l 0.006 mm, θ1 = θ2 0.045°
RES = (math.radians(0.036), 0.013e-3, 0.006e-3, math.radians(0.045), math.radians(0.045))


@pytest.mark.parametrize("dtype", [jnp.float32, jnp.float64])
def test_value_is_exactly_the_rounded_position_and_derivative_the_identity(dtype):
    sc = jax.tree.map(lambda x: jnp.asarray(x, dtype) if jnp.issubdtype(jnp.asarray(x).dtype, jnp.floating) else x,
                      cranejax.scenario(sensor_resolution=RES))
    res = jnp.asarray(RES, dtype)
    rng = np.random.default_rng(0)
    for scale in (1e-6, 1e-3, 1.0):
        q = jnp.asarray(rng.normal(0.0, scale, (64, 5)), dtype)
        got = jax.vmap(lambda x: measurement(sc, x, None, jnp.int32(0), False).q)(q)
        np.testing.assert_array_equal(np.asarray(got), np.asarray(jnp.round(q / res) * res))
    jac = jax.jacfwd(lambda x: measurement(sc, x, None, jnp.int32(0), False).q)(q[0])
    np.testing.assert_array_equal(np.asarray(jac), np.eye(5))


@pytest.mark.slow  # 45-94 s under -n 2 on the loaded 2-core machine (2026-12-21): out of the quick subset
def test_closed_loop_gradient_through_quantised_sensors():
    """d/d(k_swing, kp) of a swing + error integral, 2 s, swing feedback: with Table II quantisation
    within 2 % of the exact-sensor gradient (whose loop is a 0.045° perturbation of it)."""
    ctrl = cranejax.build_controller("swing_feedback", gains={"phi": [25.0, 40.0, 30.0], "mv": [0.1, 0.1, 0.1],
                                                              "kp": [35.0, 86.0, 400.0], "kv1": [200.0, 300.0, 1000.0]},
                                     estimator="integral", mcp0=1.0, filter_init="plant", k_swing=[20.0, 20.0])
    start = (0.0, 0.0, 0.3, math.radians(10.0), math.radians(-12.0))
    scen = {name: cranejax.stack_scenarios([cranejax.scenario(m_c=m, start=start, sensor_resolution=r)
                                            for m in (0.7, 2.5)])
            for name, r in (("quantised", RES), ("exact", (0.0,) * 5))}

    def J(c, sc):
        tr = cranejax.simulate(c, sc, duration=2.0, record_every=0.05, dtype=jnp.float64)
        e = tr.q[:, :, :3] - tr.target[:, None, :]
        return jnp.mean(jnp.sum(tr.q[:, :, 3:] ** 2, axis=-1)) + jnp.mean(jnp.sum(e ** 2, axis=-1))

    dJ = jax.jit(jax.grad(J))  # one trace and one compilation for both batches (their structure and shapes agree)
    grads = {n: dJ(ctrl, sc) for n, sc in scen.items()}
    for leaf in (lambda g: g.k_swing, lambda g: g.gains.kp[:2]):
        q, e = np.asarray(leaf(grads["quantised"])), np.asarray(leaf(grads["exact"]))
        np.testing.assert_allclose(q, e, rtol=0.02)
