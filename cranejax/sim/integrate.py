"""Fixed-step integrators: classical RK4 on pytrees and the plant step.

Without friction a plant step is classical RK4 (fast path below).  With the
paper's friction, which is stiff, it is the IMEX scheme of ``friction.py``
(friction implicit, the rest explicit; issue 10).

Performance (issue 4; ``benchmarks/core_speed.py`` measures it).

- Layout: the simulator calls the ``*_rows`` functions, whose positions and
  velocities are tuples of five rows (one array per coordinate, the batch
  along the array): every coordinate is contiguous and the arithmetic is
  plain elementwise code that XLA vectorises along the batch.
- Fusion: XLA:CPU has no multi-output loop fusion, so a value used by several
  results is recomputed inside each result's kernel.  Each RK4 stage therefore
  passes its sines/cosines and then its ``acceleration_core`` (θ̈s, ẍ and the
  residual acceleration r) through a fusion barrier (``_fusion``); the five
  accelerations follow from the core in a few flops wherever they are used.
- Transcendentals: the swing angles enter the dynamics only through their
  sines and cosines, so the stages 2–4 rotate the step's exact sin/cos by the
  stage offsets (``_rotate``, polynomials) instead of calling sin/cos again:
  4 instead of 16 per step.
- Reverse mode: the frictionless step is a ``jax.custom_vjp``
  (``_smooth_step``) whose forward rule keeps the stage sines/cosines it
  already computed and the stage cores, and whose backward rule is the
  discrete adjoint of RK4 with the hand-written ``accelerations_vjp``.  Both
  equal ``jax.vjp`` of the plain code to rounding (tests).  The friction path
  (``friction.py``) is differentiated by JAX, except its implicit stages,
  whose derivative is the implicit function theorem's (``friction.py``).
- Loops: the plant steps of one control period run as a ``lax.scan``
  (measured faster than unrolling them, and much quicker to compile).
"""

from __future__ import annotations

import contextlib

import jax
import jax.numpy as jnp

from ..common.rk4 import axpy as _axpy
from ..common.rk4 import rk4  # noqa: F401 (re-exported: cranejax.internal.rk4)
from ..plant.dynamics import (
    _rows,
    _trig,
    acceleration_core,
    accelerations_from_core,
    accelerations_vjp,
)
from ..plant.trig import rotate as _rotate
from ..plant.trig import rotate_vjp as _rotate_vjp
from . import friction as _friction
from . import fusion as _fusion


def _identity(tree):
    return tree


def _rk4_stages(params, q, dq, u, h, barrier):
    """Classical RK4 of the frictionless plant on rows, k = (q̇_stage, q̈_stage);
    the arithmetic of ``rk4``.  The swing angles enter the dynamics only
    through their sines and cosines: exact at the step's start, rotated by the
    stage offsets after (``_rotate``).  ``barrier`` materialises each stage's
    sines and cosines and its ``acceleration_core`` rows (module docstring).
    Returns ((q', dq'), per-stage (trig, core)) — the latter is what the
    adjoint needs."""
    stages = []

    def acc(q_, dq_, trig):
        trig = barrier(trig)
        core = barrier(acceleration_core(params, q_, dq_, u, trig))
        stages.append((trig, core))
        return accelerations_from_core(q_, trig, core)

    trig = _trig(q)
    a1 = acc(q, dq, trig)
    trig = stages[0][0]
    q2, v2 = _axpy(h / 2, dq, q), _axpy(h / 2, a1, dq)
    a2 = acc(q2, v2, _rotate(trig, h / 2 * dq[3], h / 2 * dq[4]))
    q3, v3 = _axpy(h / 2, v2, q), _axpy(h / 2, a2, dq)
    a3 = acc(q3, v3, _rotate(trig, h / 2 * v2[3], h / 2 * v2[4]))
    q4, v4 = _axpy(h, v3, q), _axpy(h, a3, dq)
    a4 = acc(q4, v4, _rotate(trig, h * v3[3], h * v3[4]))
    comb = lambda y, a, b, c, d: y + (h / 6) * (a + 2 * b + 2 * c + d)
    return (tuple(map(comb, q, dq, v2, v3, v4)), tuple(map(comb, dq, a1, a2, a3, a4))), tuple(stages)


def _rk4_smooth(params, q, dq, u, h, barrier):
    """One RK4 step of the frictionless plant (rows in, rows out); see ``_rk4_stages``."""
    return _rk4_stages(params, q, dq, u, h, barrier)[0]


def _sum_to(g, like):
    """Reduce a cotangent ``g`` to the shape of its primal ``like`` (an input
    that was broadcast, e.g. scalar plant parameters against batch rows)."""
    like = jnp.asarray(like)
    g = jnp.asarray(g)
    while g.ndim > like.ndim:
        g = g.sum(axis=0)
    axes = tuple(i for i, (a, b) in enumerate(zip(like.shape, g.shape)) if a == 1 and b != 1)
    if axes:
        g = g.sum(axis=axes, keepdims=True)
    return jnp.broadcast_to(g, like.shape).astype(like.dtype)


def _smooth_primal(params, q, dq, u, token, h):
    """``_rk4_smooth`` with barriers bound to ``token`` (None: none)."""
    return _rk4_smooth(params, q, dq, u, h, _fusion.make(token, token is not None))


#: ``_smooth_primal`` with a hand-written reverse mode: the forward rule keeps
#: each stage's sines, cosines and ``acceleration_core`` rows (36 rows per
#: step, inside one control period when rematerialised), the backward rule
#: runs the discrete adjoint of RK4 through them (``_smooth_step_bwd``).
_smooth_step = jax.custom_vjp(_smooth_primal, nondiff_argnums=(5,))


def _smooth_step_fwd(params, q, dq, u, token, h):
    out, stages = _rk4_stages(params, q, dq, u, h, _fusion.make(token, token is not None))
    # keep the exact start-of-step sines/cosines and the four stages' cores;
    # the rotated stage sines/cosines are cheap to redo in the backward pass
    return out, (params, q, dq, u, token, stages[0][0], tuple(core for _, core in stages))


def _smooth_step_bwd(h, res, g):
    """Discrete adjoint of one RK4 step, run back through the stages with
    ``accelerations_vjp`` and ``_rotate_vjp``.  Barriers materialise each
    stage's cotangents, so XLA:CPU evaluates every term once.  Matches
    ``jax.vjp`` of ``_rk4_smooth`` to rounding (tested)."""
    params, q, dq, u, token, T1, cores = res
    barrier = _fusion.make(token, token is not None)
    gq, gdq = g
    # stage states from the kept cores: v_i = dq + c_i a_{i-1}, (x, l)_i = (x, l) + c_i v_{i-1},
    # T_i = rotate(T_1, d_i) with d_i = c_i · (swing rates of v_{i-1})
    c = (None, h / 2, h / 2, h)  # stage i's state is y + c_i k_{i-1}
    vs, qs, Ts, ds = [tuple(dq)], [tuple(q)], [T1], [None]
    for i in range(3):
        a_i = accelerations_from_core(qs[i], Ts[i], cores[i])
        vs.append(_axpy(c[i + 1], a_i, dq))
        qs.append(_axpy(c[i + 1], vs[i], q))
        ds.append((c[i + 1] * vs[i][3], c[i + 1] * vs[i][4]))
        Ts.append(barrier(_rotate(T1, *ds[i + 1])))
    stages = tuple(zip(Ts, cores))
    # output map: q' = q + h/6 (v1 + 2 v2 + 2 v3 + v4), dq' = dq + h/6 (a1 + 2 a2 + 2 a3 + a4)
    w = (h / 6, h / 3, h / 3, h / 6)
    G_q, G_dq = list(gq), list(gdq)
    G_T1, G_u, G_p = [0.0] * 4, [0.0] * 3, [0.0] * 4
    G_v = [[wi * gi for gi in gq] for wi in w]  # ∂L/∂v_i from the q' map (v_1 = dq)
    G_a = [[wi * gi for gi in gdq] for wi in w]  # ∂L/∂a_i from the dq' map
    for i in (3, 2, 1, 0):
        Ti, core = stages[i]
        (gx, gl), gv, gu, gT, gp = accelerations_vjp(params, qs[i], vs[i], u, Ti, G_a[i], core, barrier)
        # materialise what the next stages consume; the plant-parameter
        # cotangents stay outside the barrier so that XLA drops them when no
        # one differentiates with respect to the plant
        (gx, gl), gv, gu, gT = barrier(((gx, gl), gv, gu, gT))
        G_v[i] = [a + b for a, b in zip(G_v[i], gv)]
        G_u = [a + b for a, b in zip(G_u, gu)]
        G_p = [a + b for a, b in zip(G_p, gp)]
        G_q[1], G_q[2] = G_q[1] + gx, G_q[2] + gl
        if i == 0:
            G_T1 = [a + b for a, b in zip(G_T1, gT)]
            continue
        # T_i = rotate(T_1, d_i), d_i = c_i · (swing rates of v_{i-1})
        gT1, gd1, gd2 = barrier(_rotate_vjp(T1, *ds[i], gT))
        G_T1 = [a + b for a, b in zip(G_T1, gT1)]
        prev = G_v[i - 1]
        prev[1], prev[2] = prev[1] + c[i] * gx, prev[2] + c[i] * gl
        prev[3], prev[4] = prev[3] + c[i] * gd1, prev[4] + c[i] * gd2
        G_dq = [a + b for a, b in zip(G_dq, G_v[i])]
        G_a[i - 1] = [a + c[i] * b for a, b in zip(G_a[i - 1], G_v[i])]
        if i > 1:
            G_a[i - 1] = barrier(G_a[i - 1])
            G_v[i - 1] = barrier(prev)
    G_dq = [a + b for a, b in zip(G_dq, G_v[0])]
    s1, c1, s2, c2 = T1
    G_q[3] = G_q[3] + G_T1[0] * c1 - G_T1[1] * s1
    G_q[4] = G_q[4] + G_T1[2] * c2 - G_T1[3] * s2
    G_q = tuple(_sum_to(gi, qi) for gi, qi in zip(G_q, q))
    G_dq = tuple(_sum_to(gi, vi) for gi, vi in zip(G_dq, dq))
    G_u = tuple(_sum_to(gi, ui) for gi, ui in zip(G_u, u))
    by_name = dict(zip(("m_c", "m_t", "J", "g"), G_p))

    def param_ct(path, leaf):
        name = path[0].name if path else None
        return _sum_to(by_name[name], leaf) if name in by_name else jnp.zeros_like(leaf)

    G_params = jax.tree_util.tree_map_with_path(param_ct, params)
    return G_params, G_q, G_dq, G_u, None


_smooth_step.defvjp(_smooth_step_fwd, _smooth_step_bwd)

#: Stand-ins for ``_smooth_step`` entered by ``swapped_adjoint`` (innermost last).
_swapped = []


@contextlib.contextmanager
def swapped_adjoint(bwd):
    """Within the block, the frictionless plant step is traced with the
    backward rule ``bwd(h, residuals, cotangents)`` instead of the discrete
    adjoint ``_smooth_step_bwd``; forward and residuals are unchanged
    (``residuals`` = (params, q, dq, u, token, start-of-step trig 4-tuple,
    the four stages' ``acceleration_core`` 5-tuples), ``cotangents`` =
    (q̄', dq̄') rows; it returns cotangents of (params, q, dq, u, token)).
    For timing probes (``benchmarks/grad_breakdown.py``): programs traced
    inside compute wrong gradients on purpose.  JAX's caches are cleared on
    entry and exit, so nothing traced inside is reused outside, nor the
    reverse.  Yields the stand-in step."""
    step = jax.custom_vjp(_smooth_primal, nondiff_argnums=(5,))
    step.defvjp(_smooth_step_fwd, bwd)
    jax.clear_caches()
    _swapped.append(step)
    try:
        yield step
    finally:
        _swapped.remove(step)
        jax.clear_caches()


def plant_step_rows(params, q, dq, u, h, token=None, adjoint=True):
    """One plant step on rows (``q``, ``dq``: 5-tuples, ``u``: 3-tuple held):
    RK4 without friction, the IMEX step of ``friction.py`` if
    ``params.friction`` is set.  ``token`` (``_fusion.runtime_token``) turns
    the fusion barriers on; None leaves them off.  The frictionless step has a
    hand-written adjoint (``_smooth_step``, a ``jax.custom_vjp``, which
    forward mode cannot differentiate); ``adjoint=False`` takes the same
    arithmetic without it, which JAX differentiates in both modes (the fit's
    forward-mode Jacobians).  With friction JAX differentiates the step in
    both modes, each implicit stage by the implicit function theorem."""
    barrier = _fusion.make(token, token is not None)
    if params.friction is None:
        if not adjoint:
            return _smooth_primal(params, tuple(q), tuple(dq), tuple(u), token, h)
        step = _swapped[-1] if _swapped else _smooth_step
        return step(params, tuple(q), tuple(dq), tuple(u), token, h)
    return _friction.imex_plant_step_rows(params, q, dq, u, h, barrier)


def plant_step(params, q, dq, u, h):
    """One plant step of length ``h`` (s) with the actuator input ``u`` (3,)
    held: RK4 without friction, the IMEX step of ``friction.py`` (friction
    implicit) if ``params.friction`` is set.  Returns (q, dq), shapes (5,) (or (..., 5))."""
    q, dq = plant_step_rows(params, _rows(q, 5), _rows(dq, 5), _rows(u, 3), h)
    return jnp.stack(q, axis=-1), jnp.stack(dq, axis=-1)


def plant_steps_rows(params, q, dq, u, h, n, token=None, adjoint=True):
    """``n`` plant steps of length ``h`` with ``u`` held (one zero-order-hold
    period), as a ``lax.scan`` over the steps (rows in, rows out);
    ``adjoint`` as in ``plant_step_rows``."""
    if n == 1:
        return plant_step_rows(params, q, dq, u, h, token, adjoint)

    def body(y, _):
        return plant_step_rows(params, y[0], y[1], u, h, token, adjoint), None

    (q, dq), _ = jax.lax.scan(body, (tuple(q), tuple(dq)), None, length=n)
    return q, dq
