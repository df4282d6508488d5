"""Leading batch axes for the public equations of motion.

``mass_matrix(params, q)`` and friends are written for one state, q of shape
(5,).  The public versions accept q (and dq, u) with any leading batch shape
(..., 5) and map over it; ``params`` may be shared or carry the same leading
shape on its scalar fields (and (..., 3) on friction coefficients).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from . import dynamics as _dynamics
from .params import CraneParams


def _broadcast_params(params: CraneParams, lead: tuple) -> CraneParams:
    def scalar(x):
        return jnp.broadcast_to(jnp.asarray(x), lead)

    fr = params.friction
    if fr is not None:
        fr = jax.tree.map(lambda x: jnp.broadcast_to(jnp.asarray(x), lead + (3,)), fr)
    leaves = [scalar(x) for x in (params.m_c, params.m_t, params.J, params.g, params.l_min, params.l_max)]
    leaves += [] if fr is None else jax.tree.leaves(fr)
    return jax.tree_util.tree_unflatten(jax.tree_util.tree_structure(params), leaves)


def _batched(fn):
    @functools.wraps(fn)
    def wrapper(params, q, *rest):
        q = jnp.asarray(q)
        if q.ndim == 1:
            return fn(params, q, *(jnp.asarray(r) for r in rest))
        lead = q.shape[:-1]
        flat = lambda x: jnp.reshape(jnp.broadcast_to(jnp.asarray(x), lead + jnp.shape(x)[-1:]), (-1,) + jnp.shape(x)[-1:])
        p = jax.tree.map(lambda x: jnp.reshape(x, (-1,) + x.shape[len(lead):]), _broadcast_params(params, lead))
        out = jax.vmap(fn)(p, flat(q), *(flat(r) for r in rest))
        return jnp.reshape(out, lead + out.shape[1:])

    return wrapper


mass_matrix = _batched(_dynamics.mass_matrix)
bias_forces = _batched(_dynamics.bias_forces)
forward_dynamics = _batched(_dynamics.forward_dynamics)
