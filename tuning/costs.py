"""Differentiable costs of closed-loop trajectories and the tuning objective.

Every cost term is a function ``term(traj, scenarios, settings) -> (B,)`` of a
batched ``cranejax.Trajectory`` (arrays (B, T, ...)) and the ``cranejax.Scenario``
batch it was simulated from (for the true cargo mass and the cable bounds).
Integrals ∫·dt use the trapezoidal rule on the recorded samples (so a coarse
``record_every`` such as 0.02–0.05 s is enough for tuning).  Everything is
plain ``jnp`` and differentiable with respect to the gains (max() terms are
differentiable almost everywhere: the gradient goes to the arg-max sample).

Terms (name: definition [unit] — default weight, and why that weight):

=================  ==========================================================  ==========
swing_ise          ∫₀ᵀ (θ1² + θ2²) dt  [rad²·s]                                    10
swing_peak         max_t max(|θ1|, |θ2|)  [rad]                                     1
swing_residual     mean over t ≥ t_s of (θ1² + θ2²)  [rad²]                       1e4
position_ise       ∫₀ᵀ Σ_i w_i e_i² dt, e = q − q_d, w = position_axis_weights
                   (θs rad, x m, l m)  [rad²·s, m²·s]                                1
final_error        Σ_i w_i e_i(T)²  [rad², m²]                                     100
effort             ∫₀ᵀ (τs² + Fx² + (Fl + m_c g)²) dt  [N²·s] (hover force removed) 1e-4
effort_peak        max_t max_i |u_i − u_hover,i|  [N, N·m]                           0
saturation         ∫₀ᵀ Σ_i relu(|u_i| − u_limit,i)² dt  [N²·s]                    1e-2
mass_error         mean over t ≥ t_s of (m̂_c − m_c)²  [kg²]                          0
cable_margin       ∫₀ᵀ relu(margin − min(l − l_min, l_max − l))² dt  [m²·s]       1e3
acceptance         ∫₀ᵀ a(t − t_w)·relu(sway − tol)²/tol² dt  [s]                      0
=================  ==========================================================  ==========

``acceptance`` is the differentiable surrogate of the acceptance measure
(``cranejax.metrics``: sway within ``sway_tolerance`` in ``acceptance_window``
t_w after arrival; docs/acceptance.md).  sway = √((l sinθ1 cosθ2)² +
(l sinθ2)²) is the cargo's horizontal offset from the hook, m;
a(t) = Π_i σ((b_i − |e_i(t)|)/(0.2 b_i)) a soft "every axis inside its
settling band b_i" (b_i = max(2 % of the move, 0.5° / 5 mm), as the metric),
taken t_w earlier (0 before t_w).  It is 0 for a run whose sway is inside the
tolerance from t_w after arrival on, and grows with the sway beyond it and
with how early the axes arrived; opt in with a weight (e.g. 1).

(There is no filter-step term: the controller's virtual filter is advanced by
its exact zero-order-hold discretisation, ``AdaptiveController.advance``,
stable at any Ts·|λ|; the former ``filter_margin`` term and
``cost.filter_radius`` kept an RK4 update below Ts·|λ| ≈ 2.6.)

t_s is ``settle_time`` (default 10 s; a term over an empty window is 0).  With
the defaults a good Exp. 1 run scores O(1): the transfer itself costs
position_ise ≈ 0.5–1 (θs 45° and x 0.5 m reached in ~2–3 s), a 10° peak swing
that decays in ~3 s costs swing_ise·10 ≈ 0.5, a residual swing of 0.5° RMS after
t_s costs 0.76, a 1 cm final hoist error 0.01.  A scenario that fails
(non-finite, cable out of bounds, swing ≥ 90°; the simulator freezes it) keeps
its frozen-state costs (huge: a frozen 90° swing costs swing_ise·10 ≈ 25 per
second) plus ``failure_penalty`` (default 100, no gradient); with
``failed="mask"`` its gradient is dropped as well.

Aggregation over the batch: ``"mean"`` (default), ``"cvar"`` (mean of the worst
⌈α·B⌉ scenarios, α = ``cvar_alpha``) or ``"worst"`` (the maximum).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import jax
import jax.numpy as jnp

import cranejax

TERMS = (
    "swing_ise", "swing_peak", "swing_residual", "position_ise", "final_error", "effort", "effort_peak",
    "saturation", "mass_error", "cable_margin", "acceptance",
)
AGGREGATES = ("mean", "cvar", "worst")
FAILED_MODES = ("penalize", "mask")

DEFAULT_WEIGHTS = {
    "swing_ise": 10.0,
    "swing_peak": 1.0,
    "swing_residual": 1e4,
    "position_ise": 1.0,
    "final_error": 100.0,
    "effort": 1e-4,
    "effort_peak": 0.0,
    "saturation": 1e-2,
    "mass_error": 0.0,
    "cable_margin": 1e3,
    "acceptance": 0.0,
}


@dataclass(frozen=True)
class CostSettings:
    """Settings of the cost terms (all SI).

    settle_time: t_s, s: start of the residual-swing and mass-error windows.
    position_axis_weights: w for (θs, x, l) in position_ise and final_error.
    u_limit: soft actuator limits (τs N·m, Fx N, Fl N) of ``saturation``
      (|F_l| includes the hover force m_c g).
    cable_margin: m, distance to l_min / l_max below which ``cable_margin`` grows.
    sway_tolerance: m, acceptance_window: s, of the ``acceptance`` term.
    """

    settle_time: float = 10.0
    position_axis_weights: tuple = (1.0, 1.0, 1.0)
    u_limit: tuple = (60.0, 60.0, 80.0)
    cable_margin: float = 0.05
    sway_tolerance: float = cranejax.metrics.SWAY_TOLERANCE
    acceptance_window: float = cranejax.metrics.ACCEPTANCE_WINDOW


def _trapz(y, t):
    """∫ y dt over the last axis of ``y`` (..., T) with sample times t (T,)."""
    dt = jnp.diff(t)
    return jnp.sum(0.5 * (y[..., 1:] + y[..., :-1]) * dt, axis=-1)


def _window_mean(y, t, t0):
    """Mean of y (..., T) over samples with t ≥ t0 (0 if there are none)."""
    mask = (t >= t0 - 1e-9).astype(y.dtype)
    n = jnp.sum(mask)
    return jnp.sum(y * mask, axis=-1) / jnp.maximum(n, 1.0)


def _swing_sq(traj):
    return traj.q[..., 3] ** 2 + traj.q[..., 4] ** 2


def _errors(traj):
    return traj.q[..., :3] - traj.target[..., None, :]


def _hover(traj, scenarios):
    """u_hover (B, 1, 3) = (0, 0, −m_c g) with the true mass and gravity."""
    p = scenarios.plant
    m_g = jnp.asarray(p.m_c, traj.u.dtype) * jnp.asarray(p.g, traj.u.dtype)
    m_g = jnp.broadcast_to(m_g, traj.u.shape[:-2])
    zeros = jnp.zeros_like(m_g)
    return jnp.stack([zeros, zeros, -m_g], axis=-1)[..., None, :]


def swing_ise(traj, scenarios, s: CostSettings):
    """∫ (θ1² + θ2²) dt, rad²·s, shape (B,)."""
    return _trapz(_swing_sq(traj), traj.t)


def swing_peak(traj, scenarios, s: CostSettings):
    """max over t of max(|θ1|, |θ2|), rad, shape (B,)."""
    return jnp.max(jnp.max(jnp.abs(traj.q[..., 3:5]), axis=-1), axis=-1)


def swing_residual(traj, scenarios, s: CostSettings):
    """Mean of θ1² + θ2² over t ≥ settle_time, rad², shape (B,)."""
    return _window_mean(_swing_sq(traj), traj.t, s.settle_time)


def position_ise(traj, scenarios, s: CostSettings):
    """∫ Σ_i w_i e_i² dt over (θs, x, l), shape (B,)."""
    w = jnp.asarray(s.position_axis_weights, traj.q.dtype)
    return _trapz(jnp.sum(w * _errors(traj) ** 2, axis=-1), traj.t)


def final_error(traj, scenarios, s: CostSettings):
    """Σ_i w_i e_i(T)² at the last sample, shape (B,)."""
    w = jnp.asarray(s.position_axis_weights, traj.q.dtype)
    return jnp.sum(w * _errors(traj)[..., -1, :] ** 2, axis=-1)


def effort(traj, scenarios, s: CostSettings):
    """∫ |u − u_hover|² dt, N²·s, with u_hover = (0, 0, −m_c g), shape (B,)."""
    du = traj.u - _hover(traj, scenarios)
    return _trapz(jnp.sum(du**2, axis=-1), traj.t)


def effort_peak(traj, scenarios, s: CostSettings):
    """max over t and axes of |u − u_hover|, N or N·m, shape (B,)."""
    return jnp.max(jnp.abs(traj.u - _hover(traj, scenarios)), axis=(-2, -1))


def saturation(traj, scenarios, s: CostSettings):
    """∫ Σ_i relu(|u_i| − u_limit_i)² dt, N²·s, shape (B,)."""
    lim = jnp.asarray(s.u_limit, traj.u.dtype)
    return _trapz(jnp.sum(jax.nn.relu(jnp.abs(traj.u) - lim) ** 2, axis=-1), traj.t)


def mass_error(traj, scenarios, s: CostSettings):
    """Mean of (m̂_c − m_c)² over t ≥ settle_time, kg², shape (B,)."""
    m = jnp.asarray(scenarios.plant.m_c, traj.m_hat.dtype)
    m = jnp.broadcast_to(m, traj.m_hat.shape[:-1])[..., None]
    return _window_mean((traj.m_hat - m) ** 2, traj.t, s.settle_time)


def cable_margin(traj, scenarios, s: CostSettings):
    """∫ relu(margin − distance of l to the nearer bound)² dt, m²·s, shape (B,)."""
    p = scenarios.plant
    dt_ = traj.q.dtype
    lmin = jnp.broadcast_to(jnp.asarray(p.l_min, dt_), traj.q.shape[:-2])[..., None]
    lmax = jnp.broadcast_to(jnp.asarray(p.l_max, dt_), traj.q.shape[:-2])[..., None]
    l = traj.q[..., 2]
    d = jnp.minimum(l - lmin, lmax - l)
    return _trapz(jax.nn.relu(s.cable_margin - d) ** 2, traj.t)


def acceptance(traj, scenarios, s: CostSettings):
    """The acceptance surrogate (module docstring), s, shape (B,)."""
    m = cranejax.metrics
    e = _errors(traj)
    move = jnp.abs(traj.target - traj.q[..., 0, :3])
    band = jnp.maximum(m.SETTLE_FRACTION * move, jnp.asarray(m.SETTLE_FLOOR, e.dtype))[..., None, :]
    arrived = jnp.prod(jax.nn.sigmoid((band - jnp.abs(e)) / (0.2 * band)), axis=-1)  # (B, T)
    dt = traj.t[1] - traj.t[0]
    shift = int(round(s.acceptance_window / float(dt)))
    T = arrived.shape[-1]
    late = jnp.zeros_like(arrived) if shift >= T else \
        jnp.concatenate([jnp.zeros_like(arrived[..., :shift]), arrived[..., :T - shift]], axis=-1)
    over = jax.nn.relu(cranejax.metrics.cargo_sway(traj) - s.sway_tolerance) / s.sway_tolerance
    return _trapz(late * over * over, traj.t)


TERM_FUNCTIONS = {
    "swing_ise": swing_ise,
    "swing_peak": swing_peak,
    "swing_residual": swing_residual,
    "position_ise": position_ise,
    "final_error": final_error,
    "effort": effort,
    "effort_peak": effort_peak,
    "saturation": saturation,
    "mass_error": mass_error,
    "cable_margin": cable_margin,
    "acceptance": acceptance,
}


def cost_terms(traj, scenarios, settings: CostSettings = CostSettings(), names=TERMS) -> dict:
    """{term name: (B,) array} for the terms in ``names``."""
    return {n: TERM_FUNCTIONS[n](traj, scenarios, settings) for n in names}


def aggregate(costs, how: str = "mean", alpha: float = 0.1):
    """Reduce per-scenario costs (B,) to a scalar: ``"mean"``; ``"cvar"``, the
    mean of the worst ⌈α·B⌉ costs (α in (0, 1]); ``"worst"``, the maximum."""
    if how == "mean":
        return jnp.mean(costs)
    if how == "worst":
        return jnp.max(costs)
    if how == "cvar":
        if not (0.0 < alpha <= 1.0):
            raise ValueError(f"cvar_alpha must lie in (0, 1], got {alpha}")
        k = max(1, math.ceil(alpha * costs.shape[0]))
        return jnp.mean(jax.lax.top_k(costs, k)[0])
    raise ValueError(f"aggregate must be one of {list(AGGREGATES)}, got {how!r}")


@dataclass(frozen=True)
class Objective:
    """The tuning objective: simulate a scenario batch with a controller whose
    gains are given, weight the cost terms, aggregate over the batch.

    weights: {term: weight}; terms missing take ``DEFAULT_WEIGHTS``; weight 0
      drops a term (it is still reported with ``report_all``).
    settings: ``CostSettings``.
    aggregate: "mean" | "cvar" | "worst";  cvar_alpha: α of CVaR.
    failure_penalty: added to the cost of a failed scenario (no gradient).
    failed: "penalize" (keep the frozen-trajectory gradient) or "mask"
      (stop the gradient of failed scenarios).
    duration, dt, control_period, continuous, record_every, dtype: passed to
      ``cranejax.simulate`` (dtype default float32).
    max_delay: the longest measurement delay of any batch, control periods
      (``cranejax.simulate``'s ``max_delay``: the jitted gradient sees a
      traced batch); 0 for none.
    """

    weights: dict = field(default_factory=lambda: dict(DEFAULT_WEIGHTS))
    settings: CostSettings = CostSettings()
    aggregate: str = "mean"
    cvar_alpha: float = 0.1
    failure_penalty: float = 100.0
    failed: str = "penalize"
    duration: float = 15.0
    dt: float = 1e-3
    control_period: float = 5e-3
    continuous: bool = False
    record_every: float = 0.05
    dtype: str = "float32"
    max_delay: int = 0

    def __post_init__(self):
        unknown = sorted(set(self.weights) - set(TERMS))
        if unknown:
            raise ValueError(f"unknown cost term(s) {unknown}; allowed: {list(TERMS)}")
        full = dict(DEFAULT_WEIGHTS)
        full.update({k: float(v) for k, v in self.weights.items()})
        for k, v in full.items():
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"cost weight {k} must be a finite number >= 0, got {v}")
        object.__setattr__(self, "weights", full)
        if self.aggregate not in AGGREGATES:
            raise ValueError(f"aggregate must be one of {list(AGGREGATES)}, got {self.aggregate!r}")
        if self.aggregate == "cvar" and not (0.0 < self.cvar_alpha <= 1.0):
            raise ValueError(f"cvar_alpha must lie in (0, 1], got {self.cvar_alpha}")
        if self.failed not in FAILED_MODES:
            raise ValueError(f"failed must be one of {list(FAILED_MODES)}, got {self.failed!r}")
        if not (math.isfinite(self.failure_penalty) and self.failure_penalty >= 0):
            raise ValueError(f"failure_penalty must be a finite number >= 0, got {self.failure_penalty}")

    def replace(self, **changes) -> "Objective":
        return dataclasses.replace(self, **changes)

    @property
    def jnp_dtype(self):
        return jnp.float64 if self.dtype == "float64" else jnp.float32

    def simulate(self, controller, scenarios):
        """``cranejax.simulate`` with this objective's time settings."""
        return cranejax.simulate(
            controller, scenarios, duration=self.duration, dt=self.dt, control_period=self.control_period,
            continuous=self.continuous, record_every=self.record_every, dtype=self.jnp_dtype,
            max_delay=self.max_delay or None,
        )

    def scenario_costs(self, traj, scenarios, report_all: bool = False):
        """(per-scenario cost (B,), {term: (B,)}) for a simulated batch."""
        names = TERMS if report_all else tuple(n for n in TERMS if self.weights[n] != 0)
        terms = cost_terms(traj, scenarios, self.settings, names)
        total = sum(self.weights[n] * terms[n] for n in names if self.weights[n] != 0)
        if not names or isinstance(total, int):
            total = jnp.zeros(traj.failed.shape, traj.q.dtype)
        failed = traj.failed
        if self.failed == "mask":
            total = jnp.where(failed, jax.lax.stop_gradient(total), total)
        total = total + self.failure_penalty * failed.astype(total.dtype)
        return total, terms

    def evaluate(self, controller, scenarios, report_all: bool = False):
        """(J, aux) for ``controller`` on the batch; aux = dict(costs (B,),
        terms {name: (B,)}, failed (B,)).  Differentiable in the controller's leaves."""
        traj = self.simulate(controller, scenarios)
        costs, terms = self.scenario_costs(traj, scenarios, report_all)
        J = aggregate(costs, self.aggregate, self.cvar_alpha)
        return J, {"costs": costs, "terms": terms, "failed": traj.failed}
