"""What an exported controller holds: a ``Spec`` of plain float64 numbers.

Every target language (``c99``, ``python``) and the data sheet (``sheet``)
are written from a ``Spec`` alone, never from the JAX controller, so each law
is described in exactly one place: its entry in ``SPECS`` (law name ->
``spec builder(controller, period) -> Spec``).  Two families exist:

- ``"adaptive"``: the paper's law and every law built on it (``proposed``,
  ``swing_feedback``, ``enhanced_coupling``, ``scheduled``).  One sampling
  instant with measured positions q (5,) and target q_d (3,):

      s   = (θs + λ₁θ2, x + λ₂θ1, l)              composite signals (λ = 0 but for
                                                  enhanced coupling)
      m̂_c = m̂_cp(0) + g(l − l(0))/k_m1 + k_m2 I²/(1 + I²)(l − l_d)   (eq. 14)
            or m̂_cp(0) + k_m2 I                   (the "integral" estimator)
      gains = scheduled at (l, m̂_c) when a schedule W is given, else fixed
      u   = −k_p (s − q_d) + k_v1 (q_v − s) + (k_sw,1 θ2, k_sw,2 θ1, 0)
            + (0, 0, −y(l) − m̂_c g) [+ friction feed-forward f(q̇_v)]
            [− f_c tanh((q − q_d)/ε) − (k_i I_a, 0)]   (``friction_swing`` only)
            [+ w·d·s, s = 0 if c = 0, +1 if c ≤ N, else −1,
             w = min(1, E/g) for a gate g > 0, else 1]  (``friction_swing`` with a dither d ≠ 0)
      (q_v, ξ) ← the exact zero-order-hold step over the period (eq. 6),
      I ← I + T_s (l − l_d)
      [I_a ← clip(I_a + T_s (q − q_d)[θs, x], ∓ i_limit/k_i)]   (``friction_swing`` only)
      [c ← (c mod 2N) + 1  (c(0) = 0); E ← max(|θ1|, |θ2|, E·exp(−T_s/τ))  (E(0) = max(|θ1(0)|, |θ2(0)|))]
                                                (``friction_swing`` with a dither d ≠ 0)

  For fixed gains the 2×2 transition matrix of each axis's filter is
  evaluated here, once, with the very code the simulator uses
  (``AdaptiveController.advance``'s ``_expm_terms``) and stored in ``zoh``;
  with a schedule it depends on the sample and the exported code evaluates it
  at run time by the same formula.
- ``"lqr"``: the static full-state law of Section IV; it reads the measured
  velocities (the simulator hands the sampled LQR the plant's true q̇, neither
  quantised nor noisy; a rig must supply them).

A new law: add a builder to ``SPECS`` (from the controller's fields to a
``Spec``); if it needs a term the family's code lacks, add that term to
``c99`` and ``python`` (both are short templates over the same ``Spec``)
and the export tests compare it with the simulator at once.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np

from ..common.config import ConfigError


@dataclasses.dataclass(frozen=True)
class Spec:
    """An exported controller in plain numbers (float64 NumPy, SI units).

    law: the ``cranejax.LAWS`` name; family: "adaptive" or "lqr".
    period: control period T_s, s.
    u_max: (3,) actuator limits |u_i| ≤ u_max_i (N·m, N, N), inf for none.
    values: name -> float or array (see ``adaptive_values``, ``lqr_values``).
    flags: name -> str or bool (estimator, filter_init, scheduled, friction_ff,
    coulomb_integral, dither).
    """

    law: str
    family: str
    period: float
    u_max: np.ndarray
    values: dict
    flags: dict


def _f(x):
    return np.asarray(x, dtype=np.float64)


def zoh_matrix(gains, period):
    """Per axis the exact ZOH transition of the filter deviation (eq. 6),
    shape (3, 2, 2): (q_v, ξ)(T_s) − (q*, φq*) = Φ [(q_v, ξ)(0) − (q*, φq*)],
    q* = w/(k_v1 + k_v2).  Evaluated in float64 by the simulator's own
    ``_expm_terms`` and the same expressions as ``AdaptiveController.advance``."""
    import jax
    import jax.numpy as jnp

    from ..control.adaptive import _expm_terms

    with jax.enable_x64(True):
        phi, mv = jnp.asarray(_f(gains.phi)), jnp.asarray(_f(gains.mv))
        K = jnp.asarray(_f(gains.kv1)) + jnp.asarray(_f(gains.kv2))
        h = jnp.asarray(float(period), jnp.float64)
        tau = -0.5 * phi / mv
        d2 = (tau * tau - K / mv) * h * h
        e_c, e_s = _expm_terms(tau * h, d2)
        m = jnp.stack([jnp.stack([e_c + h * e_s * tau, h * e_s / mv], -1),
                       jnp.stack([-h * e_s * K, e_c - h * e_s * tau], -1)], -2)
        return np.asarray(m, dtype=np.float64)


def adaptive_values(c, period):
    """(values, flags) of an adaptive-family controller ``c``."""
    g = c.gains
    values = {name: _f(getattr(g, name)) for name in ("kp", "kv1", "kv2", "phi", "mv", "km1", "km2", "kl")}
    values.update(g_c=_f(c.g), l_min=_f(c.l_min), l_max=_f(c.l_max), mcp0=_f(c.mcp0),
                  lam=_f(getattr(c, "lam", (0.0, 0.0))), k_swing=_f(getattr(c, "k_swing", (0.0, 0.0))))
    schedule = getattr(c, "schedule", None)
    scheduled = schedule is not None
    if scheduled:
        values.update(schedule=_f(schedule), l_center=_f(c.l_center), l_scale=_f(c.l_scale),
                      m_center=_f(c.m_center), m_scale=_f(c.m_scale))
    else:
        values["zoh"] = zoh_matrix(g, period)
    ff = c.friction_feedforward
    if ff is not None:
        values.update(ff_f1=_f(ff.f1), ff_f2=_f(ff.f2), ff_f3=_f(ff.f3))
    flags = {"estimator": c.estimator, "filter_init": c.filter_init, "scheduled": scheduled,
             "friction_ff": ff is not None, "coulomb_integral": False}
    return values, flags


def friction_swing_values(c, period):
    """(values, flags) of a ``FrictionSwingController``: the adaptive family's
    plus the Coulomb compensation (f_c, eps on θs, x, l) and the clamped
    integral (k_i, i_limit on θs, x); flag ``coulomb_integral``; and, when any
    amplitude is nonzero, the dither (``dither`` on θs, x, l; flag ``dither``:
    the exported state then carries the dither's phase counter; ``dither_periods`` N)."""
    values, flags = adaptive_values(c, period)
    values.update(f_c=_f(c.f_c), eps=_f(c.eps), k_i=_f(c.k_i), i_limit=_f(c.i_limit))
    flags["coulomb_integral"] = True
    dither = _f(getattr(c, "dither", (0.0, 0.0, 0.0)))
    flags["dither"] = bool(np.any(dither != 0))
    if flags["dither"]:
        values["dither"] = dither
        values["dither_periods"] = _f(float(c.dither_periods))
        values["dither_gate"] = _f(c.dither_gate)
        values["dither_tau"] = _f(c.dither_tau)
    return values, flags


def lqr_values(c, period):
    """(values, flags) of an ``LQRController``."""
    return {"k": _f(c.k), "m_nominal": _f(c.m_nominal), "g_c": _f(c.g)}, {}


#: law name -> (family, values builder).  The one place a law enters the exporter.
SPECS: dict[str, tuple[str, Callable]] = {
    "proposed": ("adaptive", adaptive_values),
    "swing_feedback": ("adaptive", adaptive_values),
    "enhanced_coupling": ("adaptive", adaptive_values),
    "scheduled": ("adaptive", adaptive_values),
    "friction_swing": ("adaptive", friction_swing_values),
    "lqr": ("lqr", lqr_values),
}


def spec_of(controller, period: float = 5e-3, u_max=None) -> Spec:
    """The ``Spec`` of ``controller`` for control period ``period`` (s) and
    actuator limits ``u_max`` ((3,), default none).  Raises ``ConfigError``
    for a law the exporter does not know or a bad period/limit."""
    from ..control.files import law_of

    law = law_of(controller)
    if law not in SPECS:
        raise ConfigError(f"law: the exporter knows {sorted(SPECS)}, not {law!r} (add it to cranejax.export.spec.SPECS)")
    if not (np.isfinite(period) and period > 0):
        raise ConfigError(f"period must be a finite number > 0 s, got {period!r}")
    u_max = np.full(3, np.inf) if u_max is None else _f(u_max)
    if u_max.shape != (3,) or np.any(np.isnan(u_max)) or np.any(u_max <= 0):
        raise ConfigError(f"u_max must be 3 numbers > 0 (inf for none), got {np.asarray(u_max).tolist()}")
    family, build = SPECS[law]
    values, flags = build(controller, period)
    return Spec(law=law, family=family, period=float(period), u_max=u_max, values=values, flags=flags)
