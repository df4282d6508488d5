"""The LQR baseline of the paper's Section IV.

Linearising the plant about a target (θ1 = θ2 = 0, at rest) gives three
decoupled subsystems; each gets its own continuous-time LQR:

- slew:    z = (e_θs, θ̇s, θ2, θ̇2), input τs, Q = diag(10, 14, 150, 0), R = 0.01
- trolley: z = (e_x,  ẋ,  θ1, θ̇1), input Fx, Q = diag(10, 14, 150, 0), R = 0.01
- cable:   z = (e_l,  l̇),          input Fl, Q = diag(10, 14),        R = 0.01

    τs = −k1 e_θs − k2 θ̇s − k3 θ2 − k4 θ̇2
    Fx = −k5 e_x  − k6 ẋ  − k7 θ1 − k8 θ̇1
    Fl = −k9 e_l  − k10 l̇ − m_nom g

The linearisation is ``jax.jacfwd`` of ``forward_dynamics`` and the Riccati
equations are solved by ``scipy.linalg.solve_continuous_are``.  It is a
full-state law: it reads velocities.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ..common.pytree import pytree_dataclass
from ..plant.dynamics import forward_dynamics
from ..plant.params import CraneParams

#: The gains printed in the paper (k1..k10), for comparison only.  Their signs
#: follow the paper's conventions; ours (``lqr_gains``) follow this package's
#: (l grows downward, so the cable pair is positive here).
PAPER_LQR_GAINS = np.array([31.6, 51.8, -109.9, -8.8, 31.6, 50.5, -112.1, -4.8, -31.6, -38.3])

Q_SWING = np.diag([10.0, 14.0, 150.0, 0.0])
Q_CABLE = np.diag([10.0, 14.0])
R_LQR = 0.01


def linearise(params: CraneParams, target):
    """(A, B) of the 10-state linearisation about the target at rest.

    State (q, q̇) with q = (θs, x, l, θ1, θ2); input (τs, Fx, Fl) about the
    hover input (0, 0, −m_c g).  Shapes (10, 10) and (10, 3), NumPy float64.
    """
    target = jnp.asarray(target, dtype=jnp.float64 if jax.config.jax_enable_x64 else jnp.float32)
    q0 = jnp.concatenate([target, jnp.zeros(2, target.dtype)])
    u0 = jnp.array([0.0, 0.0, -params.m_c * params.g], target.dtype)

    z0 = jnp.concatenate([q0, jnp.zeros_like(q0)])
    A, B = _jacobians(params, z0, u0)
    return np.asarray(A, dtype=float), np.asarray(B, dtype=float)


@jax.jit
def _jacobians(params, z0, u0):
    def f(z, u):
        return jnp.concatenate([z[5:], forward_dynamics(params, z[:5], z[5:], u)])

    return jax.jacfwd(f, argnums=0)(z0, u0), jax.jacfwd(f, argnums=1)(z0, u0)


def _lqr(A, B, Q, R):
    from scipy.linalg import solve_continuous_are

    P = solve_continuous_are(A, B, Q, np.atleast_2d(R))
    return (B.T @ P / R).ravel()


def lqr_gains(params: CraneParams = CraneParams(), target=(np.pi / 4, 0.5, 0.5)):
    """k1..k10 (shape (10,)) for the nominal plant ``params`` about ``target``
    = (θsd rad, x_d m, l_d m).  Default: the paper's Exp. 1 target."""
    A, B = linearise(params, target)
    sub = {
        "slew": ([0, 5, 4, 9], 0, Q_SWING),
        "trolley": ([1, 6, 3, 8], 1, Q_SWING),
        "cable": ([2, 7], 2, Q_CABLE),
    }
    k = []
    for idx, inp, Q in sub.values():
        As = A[np.ix_(idx, idx)]
        Bs = B[np.ix_(idx, [inp])]
        k.append(_lqr(As, Bs, Q, R_LQR))
    return np.concatenate(k)


def design_point(params: CraneParams, target, controller=None) -> dict:
    """The LQR's design point as plain data (for ``metrics.json``): the
    nominal plant (m_t kg, J kg·m², m_c kg, g m/s²), the linearisation point
    (q = (θsd, x_d, l_d, 0, 0) rad/m, q̇ = 0, u = (0, 0, −m_c g)), Q and R of
    each subsystem (state order as in the module docstring) and the gains
    k1..k10 (``controller.k`` when given, else ``lqr_gains``)."""
    t = [float(v) for v in np.asarray(target, dtype=float)]
    k = lqr_gains(params, t) if controller is None else np.asarray(controller.k)
    return {
        "plant": {"m_t_kg": float(params.m_t), "J_kg_m2": float(params.J), "m_c_nominal_kg": float(params.m_c),
                  "g_m_s2": float(params.g)},
        "linearisation_point": {"q": t + [0.0, 0.0], "dq": [0.0] * 5,
                                "u": [0.0, 0.0, -float(params.m_c) * float(params.g)]},
        "Q": {"slew (e_θs, θ̇s, θ2, θ̇2)": np.diag(Q_SWING).tolist(),
              "trolley (e_x, ẋ, θ1, θ̇1)": np.diag(Q_SWING).tolist(),
              "cable (e_l, l̇)": np.diag(Q_CABLE).tolist()},
        "R": {"slew": R_LQR, "trolley": R_LQR, "cable": R_LQR},
        "gains_k1_k10": [float(v) for v in k],
    }


@pytree_dataclass
class LQRState:
    """The LQR is static: an empty-ish state (a dummy scalar)."""

    dummy: jnp.ndarray


@pytree_dataclass
class LQRController:
    """Full-state LQR with nominal-mass gravity compensation.

    k: (10,) gains k1..k10 (``lqr_gains``); m_nominal: kg; g: m/s².
    Build with ``LQRController.design(params_nominal, target)``.
    """

    k: jnp.ndarray
    m_nominal: jnp.ndarray = 1.0
    g: jnp.ndarray = 9.8

    reads_velocity = True
    #: The tunable leaves and their sign rule, as for the adaptive laws (what
    #: a controller file's ``params`` holds; m_nominal and g are options).
    PARAMS = {"k": "signed"}

    @classmethod
    def design(cls, params: CraneParams = CraneParams(), target=(np.pi / 4, 0.5, 0.5)) -> "LQRController":
        """Gains from our own linearisation of ``params`` (nominal mass m_c) about ``target``."""
        return cls(k=jnp.asarray(lqr_gains(params, target)), m_nominal=params.m_c, g=params.g)

    def init(self, q0, target) -> LQRState:
        return LQRState(dummy=jnp.zeros_like(q0[0]))

    def rates(self, state, meas, target) -> LQRState:
        return LQRState(dummy=jnp.zeros_like(state.dummy))

    def advance(self, state, meas, target, period) -> LQRState:
        return state

    def mass_estimate(self, state, meas, target):
        return jnp.asarray(self.m_nominal, dtype=meas.q.dtype)

    def force(self, state, meas, target):
        q, dq, k = meas.q, meas.dq, self.k
        e = q[:3] - target
        tau = -k[0] * e[0] - k[1] * dq[0] - k[2] * q[4] - k[3] * dq[4]
        fx = -k[4] * e[1] - k[5] * dq[1] - k[6] * q[3] - k[7] * dq[3]
        fl = -k[8] * e[2] - k[9] * dq[2] - self.m_nominal * self.g
        return jnp.stack([tau, fx, fl])
