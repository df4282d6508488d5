"""Swing feedback that reaches the target under Coulomb friction (law ``"friction_swing"``).

**Why the other laws stall.**  Under Coulomb friction f1·tanh(f2·v) (trolley
and hoist: f2 ≥ 2000 s/m, a sign function in practice) an axis stays stuck
while its static input is below f1.  For the adaptive family at rest the
virtual filter (eq. 6) sits at q_v = (k_v1 q + k_v2 q_d)/(k_v1 + k_v2), so the
static input is −k_s e with the *static stiffness*

    k_s = k_p + k_v1 k_v2 / (k_v1 + k_v2)

and the axis can stop anywhere in |e| ≤ f1 / k_s (the paper's gains, trolley:
35.77 N / 86.4 N/m = 0.41 m).  ``FrictionSwingController`` is
``SwingFeedbackController`` (eqs. 10–12 + k_swing·(θ2, θ1)) with two more
position-only terms on the actuated axes a ∈ (θs, x, l), e_a = q_a − q_da:

1. **Error-driven Coulomb compensation** (a nonlinear spring)::

       u_a += −f_c[a] · tanh(e_a / eps[a])        (f_c: N·m, N, N; eps: rad, m, m)

   It is the gradient of the potential P_a(e) = f_c ε log cosh(e/ε), so it
   adds P_a to the energy (Lyapunov) function of the loop and does no net
   work over a closed path: it cannot pump energy in, and friction and the
   virtual damping φ still only dissipate.  It shrinks the stall band: an
   axis can only stop where f_c tanh(|e|/ε) + k_s |e| ≤ f1, i.e. for
   f_c > f1 at |e| ≤ ε·atanh(f1/f_c) (e.g. ≤ 0.80 ε for f_c = 1.5 f1), for any
   f1 < f_c — no friction model, no velocity, no plant parameter is used.

2. **Clamped integral action** on θs and x (the hoist has integral action
   through the "integral" mass estimator)::

       I_a' = e_a,  u_a += −k_i[a] I_a,   |k_i[a] I_a| ≤ i_limit[a]     (a ∈ θs, x)

   Anti-windup by the clamp: in continuous mode the integrator stops when it
   sits at the clamp and e_a pushes it further out (conditional
   integration); in sampled mode the one-period step is
   I_a(t + T) = clip(I_a(t) + T e_a(t), ∓ i_limit[a]/k_i[a]).  Under
   friction the integrator lets an axis creep on at the rate k_i/k_s once it
   no longer sticks; after an overshoot it must unwind 2 f1 at the rate
   k_i |e|, which is why (1) carries the friction and (2) only trims.

3. **Stiction-breaking dither** (sampled mode only; default 0: off)::

       u_a += d[a] · s_k,   s_0 = 0,  s_{k+1} = 1 if s_k = 0 else −s_k   (d: N·m, N, N)

   a square wave of amplitude d[a] at half the sampling rate, 1/(2T)
   (100 Hz at T = 5 ms), open loop: s_k is the law's own state, no
   measurement enters it.  With d[a] above the axis's Coulomb level f1 the
   axis never sticks: it vibrates by about d·T²/(8 m) (≈ 0.03 mm on the
   trolley) and, on the slow time scale, its Coulomb friction f1·sign(v)
   averages to a viscous one, ≈ f1·v/v_d (v_d the dither's velocity
   amplitude).  Friction then still dissipates (unlike a friction
   compensation, which removes that dissipation), and the swing force
   k_swing[1]·θ1 moves the trolley at every amplitude instead of only above
   the stall level f1/k_swing[1].  In continuous mode (``rates``) s stays 0:
   the term is absent (a Nyquist-rate square wave has no continuous-time
   counterpart), and the law is the one with d = 0.

**Sampled step** (what an export runs every period T, with q the 5 measured
positions): u = force(state, q) = eqs. (10)–(12) + k_swing·(θ2, θ1)
− f_c tanh(e/ε) − (k_i I, 0) + d·s; then state ← advance(state, q, T): the
exact ZOH filter step of ``AdaptiveController.advance``, ∫e_l += T e_l, the
clamped I_a step above and the dither's sign step.  Only positions enter:
the law is velocity-free.  With f_c → 0, k_i → 0 and d = 0 it is
``SwingFeedbackController``.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from ..common.pytree import pytree_dataclass
from ..common.validate import check_finite, check_positive, check_shape
from .adaptive import AdaptiveState
from .swing import SwingFeedbackController


@pytree_dataclass
class IntegralState(AdaptiveState):
    """``AdaptiveState`` plus Ia: shape (2,), ∫e_θs dt (rad·s) and ∫e_x dt (m·s), clamped;
    and ds: shape (), the dither's sign s_k (0 before the first step, then ±1)."""

    Ia: jnp.ndarray = None
    ds: jnp.ndarray = None


def _positive(name, value, n):
    if isinstance(value, (list, tuple)):
        value = np.asarray(value, dtype=float)
    check_shape(name, value, (n,))
    check_finite(name, value)
    check_positive(name, value)
    return value


@pytree_dataclass
class FrictionSwingController(SwingFeedbackController):
    """Swing feedback + Coulomb compensation + clamped integral (module docstring).

    f_c: (3,) compensation levels (N·m, N, N) on (θs, x, l), positive.
    eps: (3,) error widths of the compensation (rad, m, m), positive.
    k_i: (2,) integral gains (N·m/(rad·s) on θs, N/(m·s) on x), positive.
    i_limit: (2,) anti-windup clamp of the integral input (N·m, N), positive.
    dither: (3,) amplitudes d of the stiction-breaking dither (N·m, N, N) on
    (θs, x, l), any sign (the sign is the dither's phase); default 0: none.
    Every other field as in ``SwingFeedbackController`` (estimator="integral"
    gives the hoist integral action too).
    """

    f_c: jnp.ndarray = (1.0, 60.0, 60.0)
    eps: jnp.ndarray = (0.005, 0.005, 0.005)
    k_i: jnp.ndarray = (1.0, 5.0)
    i_limit: jnp.ndarray = (20.0, 20.0)
    dither: jnp.ndarray = (0.0, 0.0, 0.0)

    PARAMS = {"gains": "positive", "k_swing": "signed", "f_c": "positive", "eps": "positive",
              "k_i": "positive", "i_limit": "positive", "dither": "signed"}

    def __post_init__(self):
        super().__post_init__()
        for name, n in (("f_c", 3), ("eps", 3), ("k_i", 2), ("i_limit", 2)):
            object.__setattr__(self, name, _positive(f"FrictionSwingController.{name}", getattr(self, name), n))
        d = self.dither
        if isinstance(d, (list, tuple)):
            d = np.asarray(d, dtype=float)
        check_shape("FrictionSwingController.dither", d, (3,))
        check_finite("FrictionSwingController.dither", d)
        object.__setattr__(self, "dither", d)

    def _bound(self, dtype):
        """The clamp of I_a, i_limit / k_i, shape (2,)."""
        return jnp.asarray(self.i_limit, dtype) / jnp.asarray(self.k_i, dtype)

    def init(self, q0, target) -> IntegralState:
        s = super().init(q0, target)
        return IntegralState(qv=s.qv, xi=s.xi, I=s.I, l0=s.l0, Ia=jnp.zeros_like(s.qv[:2]), ds=jnp.zeros_like(s.I))

    def rates(self, state: IntegralState, meas, target) -> IntegralState:
        r = super().rates(state, meas, target)
        e = meas.q[:2] - target[:2]
        lim = self._bound(e.dtype)
        outward = ((state.Ia >= lim) & (e > 0)) | ((state.Ia <= -lim) & (e < 0))
        return IntegralState(qv=r.qv, xi=r.xi, I=r.I, l0=r.l0, Ia=jnp.where(outward, 0.0, e),
                             ds=jnp.zeros_like(state.ds))  # no dither in continuous mode

    def advance(self, state: IntegralState, meas, target, period) -> IntegralState:
        s = super().advance(state, meas, target, period)
        h = jnp.asarray(period, dtype=state.Ia.dtype)
        lim = self._bound(state.Ia.dtype)
        Ia = jnp.clip(state.Ia + h * (meas.q[:2] - target[:2]), -lim, lim)
        ds = jnp.where(state.ds == 0, jnp.ones_like(state.ds), -state.ds)
        return IntegralState(qv=s.qv, xi=s.xi, I=s.I, l0=s.l0, Ia=Ia, ds=ds)

    def friction_compensation(self, meas, target):
        """−f_c · tanh(e / eps), shape (3,) (τs N·m, Fx N, Fl N)."""
        e = meas.q[:3] - target
        return -jnp.asarray(self.f_c, e.dtype) * jnp.tanh(e / jnp.asarray(self.eps, e.dtype))

    def force(self, state: IntegralState, meas, target):
        """``SwingFeedbackController.force`` + ``friction_compensation`` − (k_i I_a, 0) + d·s,
        shape (3,)."""
        u = super().force(state, meas, target) + self.friction_compensation(meas, target)
        ki = jnp.asarray(self.k_i, u.dtype)
        u = u - jnp.concatenate([ki * state.Ia, jnp.zeros_like(u[:1])])
        return u + jnp.asarray(self.dither, u.dtype) * state.ds


def static_stiffness(gains):
    """k_s = k_p + k_v1 k_v2 / (k_v1 + k_v2) per axis, shape (3,) (N·m/rad, N/m, N/m):
    the input −k_s·e an adaptive-family law applies at rest with its filter settled."""
    kp, kv1, kv2 = (np.asarray(getattr(gains, f), float) for f in ("kp", "kv1", "kv2"))
    return kp + kv1 * kv2 / (kv1 + kv2)


def stall_band(gains, f1, f_c=None, eps=None):
    """The largest |e| per axis, shape (3,), at which an axis can stay stuck
    under Coulomb friction of level f1 (3,): the root of
    f_c tanh(e/ε) + k_s e = f1 (``static_stiffness``; without compensation
    simply f1 / k_s).  Swing terms and integral action are left out (zero at
    rest with the swing settled; the integral only shrinks the band)."""
    ks = static_stiffness(gains)
    f1 = np.broadcast_to(np.asarray(f1, float), (3,))
    if f_c is None:
        return f1 / ks
    f_c, eps = np.asarray(f_c, float), np.asarray(eps, float)
    lo, hi = np.zeros(3), f1 / ks  # the left side grows with e and equals f1·(≥1) at f1/k_s
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        below = f_c * np.tanh(mid / eps) + ks * mid < f1
        lo, hi = np.where(below, mid, lo), np.where(below, hi, mid)
    return 0.5 * (lo + hi)
