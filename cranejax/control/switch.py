"""Several control laws in one pytree, so that they share one compiled rollout.

``LawSwitch(laws, active)`` behaves as ``laws[active]``: every law runs at
every step and a select keeps the active law's input and mass estimate; the
inactive laws' states stay at their initial values.  Controllers of different
laws (e.g. the adaptive law and the LQR) then have one pytree structure (all
the laws, one integer leaf saying which acts), and ``simulate`` compiles one
program for all of them instead of one per law.  The robustness runner uses it
(``cranejax.robustness``, "Programs per study" in docs/startup.md).

The simulation is that of ``laws[active]`` alone: a select copies the chosen
value, the laws' own operations are unchanged, and a law that does not read
velocities still receives none.  Positions, velocities, mass estimates and
failures came out bit-identical to separate runs on every batch of
``configs/robustness_broad.toml``; XLA may still compile an operation
differently in the larger program, and the one difference found there is in
the input recorded at the last sample of some runs frozen near the cable
bound: F_l of 8 of 3072 runs, by 1-4 float32 units in the last place (hence
their ``max_abs_F_l``; docs/startup.md, "Programs per study"); there the
switch program's last sample equals the samples before it, the single law's
does not.  The price is the
inactive laws' work: on the broad study's batches (256 x 30 s) the adaptive
law's batch took about 4 % more CPU, the LQR's about 25 %, since it then also
computes the adaptive law.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ..common.pytree import pytree_dataclass
from .base import Measurement


@pytree_dataclass
class LawSwitch:
    """``laws``: a tuple of controllers (any ``Controller``); ``active``: int32
    scalar, the index of the law that acts.  The state is the tuple of the
    laws' states."""

    laws: tuple
    active: jnp.ndarray

    reads_velocity = True  # the measurement then carries dq; laws that do not read it get dq=None

    @staticmethod
    def of(laws, active: int) -> "LawSwitch":
        return LawSwitch(laws=tuple(laws), active=jnp.asarray(active, jnp.int32))

    def _meas(self, law, meas):
        return meas if type(law).reads_velocity else Measurement(q=meas.q, dq=None)

    def _pick(self, values):
        out = values[0]
        for i, v in enumerate(values[1:], start=1):
            out = jax.tree.map(lambda a, b, i=i: jnp.where(self.active == i, a, b), v, out)
        return out

    def _keep_inactive(self, new, old):
        return tuple(jax.tree.map(lambda n, o, i=i: jnp.where(self.active == i, n, o), ni, oi)
                     for i, (ni, oi) in enumerate(zip(new, old)))

    def init(self, q0, target):
        return tuple(law.init(q0, target) for law in self.laws)

    def force(self, state, meas, target):
        return self._pick([law.force(s, self._meas(law, meas), target) for law, s in zip(self.laws, state)])

    def advance(self, state, meas, target, period):
        new = tuple(law.advance(s, self._meas(law, meas), target, period) for law, s in zip(self.laws, state))
        return self._keep_inactive(new, state)

    def rates(self, state, meas, target):
        new = tuple(law.rates(s, self._meas(law, meas), target) for law, s in zip(self.laws, state))
        zero = tuple(jax.tree.map(jnp.zeros_like, s) for s in state)
        return self._keep_inactive(new, zero)

    def mass_estimate(self, state, meas, target):
        return self._pick([law.mass_estimate(s, self._meas(law, meas), target) for law, s in zip(self.laws, state)])
