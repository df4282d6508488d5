"""A fusion barrier: make XLA materialise a value once instead of recomputing it.

Why.  XLA:CPU fuses elementwise code into loop kernels with one output each
(it has no multi-output loop fusion unless an experimental backend option is
set).  A value with several consumers is therefore *recomputed inside every
consumer's kernel*: XLA:CPU counts sin/cos as cheap and duplicates them
freely.  In one RK4 stage of the crane, the five accelerations each need
sin θ1, cos θ1, sin θ2, cos θ2 and nearly all of the bias forces, so the
closed form was evaluated about five times per stage, and the stages of a step
compounded it (measured: 104 sin/cos per RK4 step instead of 16, and more
than 80 % of the run time spent in them).

How.  ``barrier(tree, token)`` returns ``tree`` unchanged through a
``lax.cond`` on a runtime predicate: a conditional is a hard boundary for
XLA's fusion passes, so its operands are computed once, written to memory, and
read by all consumers.  Both branches are the identity (the second multiplies
by one, which is exact for every float including inf, nan and −0, and keeps
JAX from forwarding the operands around the conditional), so the result never
depends on the predicate: the barrier cannot change a value, only where XLA
cuts its kernels.  Under ``vmap`` the predicate stays unbatched (``token`` is
a loop counter), so the conditional survives; under ``grad`` the transposed
program gets the same barriers.

When.  Only on the CPU backend: on a GPU XLA already fuses multi-output
kernels, and a conditional there costs a device-to-host synchronisation.
``enabled()`` decides at trace time.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

#: Smallest batch (per device) for which the simulator uses barriers: each
#: barrier adds a few kernel launches, which only the saved recomputation on
#: enough scenarios pays for (measured: a wash near 16, 3× faster at 4096).
MIN_BATCH = 16


def enabled() -> bool:
    """True when the default backend is XLA:CPU (where barriers pay off)."""
    return jax.default_backend() == "cpu"


def runtime_token():
    """A scalar bool (always true) that XLA cannot evaluate at compile time:
    a constant hidden behind ``lax.optimization_barrier``.  Its value never
    matters (both branches of the barrier are the identity), only that it is
    opaque: a predicate XLA could prove (a constant, a loop counter whose
    range it infers after autodiff) would let it delete the conditional and
    the barrier with it.  Should a future XLA see through it, the barriers
    vanish and the code gets slower, never wrong."""
    return jax.lax.optimization_barrier(jnp.zeros((), jnp.int32)) >= 0


def barrier(tree, token):
    """``tree`` unchanged, materialised once (see the module docstring).

    ``token``: the scalar bool of ``runtime_token`` (made once per rollout,
    outside any ``vmap`` over the batch); its value is irrelevant."""
    leaves = jax.tree.leaves(tree)
    if not leaves:
        return tree
    return jax.lax.cond(
        token,
        lambda t: t,
        lambda t: jax.tree.map(lambda a: a * jnp.ones((), a.dtype), t),
        tree,
    )


def make(token, on: bool):
    """A one-argument barrier bound to ``token``, or the identity when off."""
    if not on:
        return lambda tree: tree
    return lambda tree: barrier(tree, token)
