"""Frozen copy of the cranejax core as it was before the performance work
(issue 4): ``_dynamics.py``, ``_integrate.py`` and ``_simulate.py`` of commit
3088e87, concatenated, imports adjusted, logic unchanged.

``benchmarks/core_speed.py`` times this beside the current ``cranejax.simulate``
in the same run, so that speed-ups are measured as ratios on the same (shared,
noisy) machine.  Do not edit: it is the baseline.

Entry point: ``simulate(controller, scenarios, **same keywords)``.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from cranejax.control.base import Measurement
from cranejax.plant.params import CraneParams
from cranejax.common.pytree import pytree_dataclass
from cranejax.sim.scenario import HALF_PI, Scenario


# ---- _dynamics.py ----

def _trig(q):
    s1, c1 = jnp.sin(q[..., 3]), jnp.cos(q[..., 3])
    s2, c2 = jnp.sin(q[..., 4]), jnp.cos(q[..., 4])
    return s1, c1, s2, c2


def _cargo_jacobian(q, trig):
    """Columns of ∂(ρ, η, ζ)/∂q in the rotating frame: five 3-tuples."""
    x, l = q[..., 1], q[..., 2]
    s1, c1, s2, c2 = trig
    rho, eta, zeta = x + l * s1 * c2, l * s2, -l * c1 * c2
    zero, one = jnp.zeros_like(x), jnp.ones_like(x)
    return (
        (-eta, rho, zero),  # θs
        (one, zero, zero),  # x
        (s1 * c2, s2, -c1 * c2),  # l
        (l * c1 * c2, zero, l * s1 * c2),  # θ1
        (-l * s1 * s2, l * c2, l * c1 * s2),  # θ2
    ), (rho, eta, zeta)


def _dot3(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def mass_matrix(params: CraneParams, q):
    """Inertia matrix M(q), kg / kg·m / kg·m², shape (5, 5), symmetric positive
    definite for l·cosθ2 ≠ 0.  ``q`` has shape (5,)."""
    cols, _ = _cargo_jacobian(q, _trig(q))
    m_c, m_t, x = params.m_c, params.m_t, q[1]
    rows = [[m_c * _dot3(cols[i], cols[j]) for j in range(5)] for i in range(5)]
    rows[0][0] = rows[0][0] + params.J + m_t * x * x
    rows[1][1] = rows[1][1] + m_t
    return jnp.stack([jnp.stack(r) for r in rows])


def _cargo_bias_acceleration(q, dq, trig, p):
    """Rotating-frame cargo acceleration at q̈ = 0, m/s², a 3-tuple."""
    l = q[2]
    ds, dx, dl, dt1, dt2 = dq[0], dq[1], dq[2], dq[3], dq[4]
    s1, c1, s2, c2 = trig
    rho, eta, _ = p
    drho = dx + dl * s1 * c2 + l * c1 * c2 * dt1 - l * s1 * s2 * dt2
    deta = dl * s2 + l * c2 * dt2
    rho_b = 2 * dl * (c1 * c2 * dt1 - s1 * s2 * dt2) - l * (s1 * c2 * (dt1 * dt1 + dt2 * dt2) + 2 * c1 * s2 * dt1 * dt2)
    eta_b = 2 * dl * c2 * dt2 - l * s2 * dt2 * dt2
    zeta_b = 2 * dl * (s1 * c2 * dt1 + c1 * s2 * dt2) + l * (c1 * c2 * (dt1 * dt1 + dt2 * dt2) - 2 * s1 * s2 * dt1 * dt2)
    return (
        rho_b - 2 * deta * ds - rho * ds * ds,
        eta_b + 2 * drho * ds - eta * ds * ds,
        zeta_b,
    )


def _bias(params: CraneParams, q, dq, trig):
    cols, p = _cargo_jacobian(q, trig)
    a = _cargo_bias_acceleration(q, dq, trig, p)
    a = (a[0], a[1], a[2] + params.g)  # gravity enters as an upward acceleration of the frame
    h = [params.m_c * _dot3(c, a) for c in cols]
    x, ds, dx = q[1], dq[0], dq[1]
    # trolley: p = (x, 0, 0), a_b = (−x θ̇s², 2 ẋ θ̇s, 0); columns θs = (0, x, 0), x = (1, 0, 0)
    h[0] = h[0] + params.m_t * x * 2 * dx * ds
    h[1] = h[1] - params.m_t * x * ds * ds
    return h, cols


def bias_forces(params: CraneParams, q, dq):
    """h(q, q̇) = C(q, q̇) q̇ + G(q), N / N·m, shape (5,).  q, dq shape (5,)."""
    h, _ = _bias(params, q, dq, _trig(q))
    return jnp.stack(h)


def forward_dynamics(params: CraneParams, q, dq, u):
    """q̈ = M(q)⁻¹ (U − h(q, q̇)), shape (5,), with U = (u₀, u₁, u₂, 0, 0).

    ``u`` = (τs [N·m], Fx [N], Fl [N]), shape (3,): the net actuated generalised
    forces (friction, if any, already subtracted).  Solved by eliminating the
    diagonal cargo block (see the module docstring); singular at l = 0 or
    cosθ2 = 0.
    """
    trig = _trig(q)
    s1, c1, s2, c2 = trig
    h, cols = _bias(params, q, dq, trig)
    l = q[2]
    f = [u[0] - h[0], u[1] - h[1], u[2] - h[2], -h[3], -h[4]]
    # cargo block D = m_c diag(1, l² c2², l²); n2 = squared column norms
    inv_n2 = (1.0, 1.0 / (l * l * c2 * c2), 1.0 / (l * l))
    # F = Σ_j col_j f_j / n_j² (the cargo block's generalised forces mapped to a
    # rotating-frame vector, divided by m_c later cancels against m_c in B)
    F = [sum(cols[2 + j][k] * f[2 + j] * inv_n2[j] for j in range(3)) for k in range(3)]
    # a'' = S⁻¹ (f_a − B D⁻¹ f_b),  S = diag(J + m_t x², m_t),  B D⁻¹ f_b = J_aᵀ F
    x = q[1]
    dds = (f[0] - _dot3(cols[0], F)) / (params.J + params.m_t * x * x)
    ddx = (f[1] - _dot3(cols[1], F)) / params.m_t
    # b'' = D⁻¹ (f_b − Bᵀ a'') with Bᵀ a'' = m_c J_bᵀ (J_a a'')
    va = [cols[0][k] * dds + cols[1][k] * ddx for k in range(3)]
    m_c = params.m_c
    ddb = [(f[2 + j] / m_c - _dot3(cols[2 + j], va)) * inv_n2[j] for j in range(3)]
    return jnp.stack([dds, ddx, ddb[0], ddb[1], ddb[2]])


# ---- _integrate.py ----

def _axpy(a, x, y):
    return jax.tree.map(lambda xi, yi: yi + a * xi, x, y)


def rk4(f, y, h):
    """One classical RK4 step of dy/dt = f(y) (autonomous) on a pytree ``y``."""
    k1 = f(y)
    k2 = f(_axpy(h / 2, k1, y))
    k3 = f(_axpy(h / 2, k2, y))
    k4 = f(_axpy(h, k3, y))
    return jax.tree.map(lambda yi, a, b, c, d: yi + (h / 6) * (a + 2 * b + 2 * c + d), y, k1, k2, k3, k4)


def friction_step(params, q, dq, h):
    """Velocity after a linearly implicit Euler step of length ``h`` (s) of
    friction alone: M(q) dv/dt = −(f(v_a), 0, 0).  Shapes (5,)."""
    fr = params.friction
    va = dq[:3]
    f = jnp.concatenate([fr.force(va), jnp.zeros(2, dq.dtype)])
    d = jnp.concatenate([fr.slope(va), jnp.zeros(2, dq.dtype)])
    A = mass_matrix(params, q) + h * jnp.diag(d)
    return dq + jnp.linalg.solve(A, -h * f)


def plant_step(params, q, dq, u, h):
    """One plant step of length ``h`` (s) with the actuator input ``u`` (3,)
    held: RK4 for the smooth dynamics, Strang-split implicit friction if
    ``params.friction`` is set.  Returns (q, dq)."""
    if params.friction is not None:
        dq = friction_step(params, q, dq, h / 2)

    def f(y):
        q_, dq_ = y
        return dq_, forward_dynamics(params, q_, dq_, u)

    q, dq = rk4(f, (q, dq), h)
    if params.friction is not None:
        dq = friction_step(params, q, dq, h / 2)
    return q, dq


# ---- _simulate.py ----

@pytree_dataclass
class Trajectory:
    """A recorded closed-loop run.  Shapes for a batch of B scenarios and T
    samples (a single scenario drops the B axis):

    t: (T,) sample times, s.
    q, dq: (B, T, 5) positions (rad, m) and velocities (rad/s, m/s).
    u: (B, T, 3) applied actuator input held from that sample on (τs, Fx, Fl).
    m_hat: (B, T) the controller's cargo-mass estimate, kg.
    controller_state: the controller's state pytree, leaves (B, T, ...).
    target: (B, 3) (θsd, x_d, l_d).
    failed: (B,) bool, the scenario went non-finite or out of bounds.
    fail_time: (B,) s, time of the failure (inf when none); from then on the
      recorded state is frozen at its last good value.
    """

    t: jnp.ndarray
    q: jnp.ndarray
    dq: jnp.ndarray
    u: jnp.ndarray
    m_hat: jnp.ndarray
    controller_state: object
    target: jnp.ndarray
    failed: jnp.ndarray
    fail_time: jnp.ndarray


class SimConfig(NamedTuple):
    """Static (hashable) settings of one compiled rollout."""

    dt: float
    n_sub: int
    period: float
    n_per_record: int
    n_records: int
    continuous: bool


def _steps(name, value, unit):
    n = round(value / unit)
    if n < 1 or abs(n * unit - value) > 1e-9 * max(1.0, abs(value)):
        raise ValueError(f"{name}={value!r} s must be a positive whole multiple of {unit!r} s")
    return n


def make_config(duration=30.0, dt=1e-3, control_period=5e-3, record_every=0.01, continuous=False) -> SimConfig:
    """Validate the time settings (all s) and return the static config."""
    for name, v in (("duration", duration), ("dt", dt), ("record_every", record_every)):
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            raise ValueError(f"{name} must be a finite number > 0 s, got {v!r}")
    if continuous:
        period, n_sub = float(dt), 1
    else:
        if not (isinstance(control_period, (int, float)) and math.isfinite(control_period) and control_period > 0):
            raise ValueError(f"control_period must be a finite number > 0 s, got {control_period!r}")
        n_sub = _steps("control_period", control_period, dt)
        period = n_sub * float(dt)
    n_per_record = _steps("record_every", record_every, period)
    n_records = _steps("duration", duration, n_per_record * period)
    return SimConfig(float(dt), n_sub, period, n_per_record, n_records, bool(continuous))


@jax.custom_vjp
def _finite_grad(x):
    """Identity whose backward pass replaces non-finite cotangents by 0."""
    return x


def _finite_grad_fwd(x):
    return x, None


def _finite_grad_bwd(_, ct):
    return (jax.tree.map(lambda c: jnp.where(jnp.isfinite(c), c, jnp.zeros_like(c)), ct),)


_finite_grad.defvjp(_finite_grad_fwd, _finite_grad_bwd)


def _measure(sc: Scenario, q, dq, k, reads_velocity):
    res = sc.sensor_resolution
    safe = jnp.where(res > 0, res, 1.0)
    qm = jnp.where(res > 0, jnp.round(q / safe) * safe, q)
    if sc.sensor_noise_std is not None:
        key = jax.random.fold_in(jax.random.PRNGKey(sc.seed), k)
        qm = qm + sc.sensor_noise_std * jax.random.normal(key, q.shape, q.dtype)
    return Measurement(q=qm, dq=dq if reads_velocity else None)


def _healthy(sc: Scenario, q, dq, cs):
    leaves = [q, dq] + [jnp.ravel(x) for x in jax.tree.leaves(cs)]
    finite = jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in leaves]))
    p = sc.plant
    in_bounds = (q[2] > p.l_min) & (q[2] < p.l_max) & (jnp.abs(q[3]) < HALF_PI) & (jnp.abs(q[4]) < HALF_PI)
    return finite & in_bounds


def _single_rollout(controller, sc: Scenario, cfg: SimConfig):
    """Roll out one scenario; returns (records, final record, failed, fail_time)."""
    reads_v = type(controller).reads_velocity
    target = sc.target
    dtype = sc.q0.dtype

    def applied(ctrl, cs, meas):
        u = ctrl.force(cs, meas, target)
        return jnp.clip(u, -sc.u_max, sc.u_max)

    def sampled_tick(ctrl, q, dq, cs, k):
        meas = _measure(sc, q, dq, k, reads_v)
        u = applied(ctrl, cs, meas)
        cs = rk4(lambda s: ctrl.rates(s, meas, target), cs, cfg.period)

        def sub(y, _):
            return plant_step(sc.plant, y[0], y[1], u, cfg.dt), None

        (q, dq), _ = jax.lax.scan(sub, (q, dq), None, length=cfg.n_sub)
        return q, dq, cs

    def continuous_tick(ctrl, q, dq, cs, k):
        h = cfg.dt
        if sc.plant.friction is not None:
            dq = friction_step(sc.plant, q, dq, h / 2)

        def f(y):
            q_, dq_, cs_ = y
            meas = _measure(sc, q_, dq_, k, reads_v)
            u = applied(ctrl, cs_, meas)
            return dq_, forward_dynamics(sc.plant, q_, dq_, u), ctrl.rates(cs_, meas, target)

        q, dq, cs = rk4(f, (q, dq, cs), h)
        if sc.plant.friction is not None:
            dq = friction_step(sc.plant, q, dq, h / 2)
        return q, dq, cs

    tick_fn = continuous_tick if cfg.continuous else sampled_tick

    @jax.checkpoint
    def tick(carry, _):
        (q, dq, cs), k, failed, fail_t = carry
        ctrl, (q, dq, cs) = _finite_grad((controller, (q, dq, cs)))
        t = k.astype(dtype) * cfg.period
        kicked = (t >= sc.kick_time) & (t - cfg.period < sc.kick_time)
        dq = dq + jnp.where(kicked, sc.kick_dq, jnp.zeros_like(dq))
        new = tick_fn(ctrl, q, dq, cs, k)
        ok = _healthy(sc, *new)
        keep = failed | ~ok
        state = jax.tree.map(lambda old, nw: jnp.where(keep, old, nw), (q, dq, cs), new)
        fail_t = jnp.where(~failed & ~ok, t + cfg.period, fail_t)
        return (state, k + 1, keep, fail_t), None

    def record(carry):
        (q, dq, cs), k, _, _ = carry
        meas = _measure(sc, q, dq, k, reads_v)
        return q, dq, applied(controller, cs, meas), controller.mass_estimate(cs, meas, target), cs

    def chunk(carry, _):
        rec = record(carry)
        carry, _ = jax.lax.scan(tick, carry, None, length=cfg.n_per_record)
        return carry, rec

    cs0 = controller.init(sc.q0, target)
    ok0 = _healthy(sc, sc.q0, sc.dq0, cs0)
    carry0 = ((sc.q0, sc.dq0, cs0), jnp.zeros((), jnp.int32), ~ok0, jnp.where(ok0, jnp.inf, 0.0).astype(dtype))
    carry, recs = jax.lax.scan(chunk, carry0, None, length=cfg.n_records)
    last = record(carry)
    recs = jax.tree.map(lambda r, l: jnp.concatenate([r, l[None]], axis=0), recs, last)
    return recs, carry[2], carry[3]


def _cast(tree, dtype):
    def cast(x):
        x = jnp.asarray(x)
        return x.astype(dtype) if jnp.issubdtype(x.dtype, jnp.floating) else x

    return jax.tree.map(cast, tree)


def _rollout(controller, scenarios: Scenario, cfg: SimConfig, batched: bool):
    fn = lambda sc: _single_rollout(controller, sc, cfg)
    if batched:
        fn = jax.vmap(fn)
    recs, failed, fail_time = fn(scenarios)
    q, dq, u, m_hat, cs = recs
    t = jnp.arange(cfg.n_records + 1, dtype=scenarios.q0.dtype) * (cfg.n_per_record * cfg.period)
    return Trajectory(t=t, q=q, dq=dq, u=u, m_hat=m_hat, controller_state=cs, target=scenarios.target,
                      failed=failed, fail_time=fail_time)


_rollout_jit = jax.jit(_rollout, static_argnums=(2, 3))


def simulate(
    controller,
    scenarios: Scenario,
    *,
    duration: float = 30.0,
    dt: float = 1e-3,
    control_period: float = 5e-3,
    continuous: bool = False,
    record_every: float = 0.01,
    dtype=None,
) -> Trajectory:
    """Simulate one scenario or a batch of them in closed loop.

    Args:
      controller: an ``AdaptiveController``, ``LQRController`` or any object
        with the controller interface (see ``cranejax.control.base``).
      scenarios: a ``Scenario`` (from ``cranejax.scenario``) or a batch of them
        (``stack_scenarios``: every leaf with a leading axis B).
      duration: simulated time, s (a whole multiple of ``record_every``).
      dt: plant RK4 step, s.
      control_period: zero-order-hold sampling period Ts, s (a whole multiple
        of dt); ignored when ``continuous``.
      continuous: integrate controller and plant as one ODE (no sampling).
      record_every: recording interval, s (a whole multiple of the control
        period, or of dt when continuous).  Samples are at 0, record_every, …,
        duration.
      dtype: jnp.float32 (default) or jnp.float64 (needs
        ``jax.config.update("jax_enable_x64", True)`` first).

    Returns a ``Trajectory``.  One compilation per (controller type and
    options, scenario structure, time settings, batch shape); ``jax.grad``
    through ``simulate`` works (each control period is rematerialised).
    """
    cfg = make_config(duration, dt, control_period, record_every, continuous)
    dtype = jnp.dtype(jnp.float32 if dtype is None else dtype)
    if dtype == jnp.float64 and not jax.config.jax_enable_x64:
        raise ValueError('dtype=float64 needs jax.config.update("jax_enable_x64", True) before any JAX work')
    if dtype not in (jnp.dtype(jnp.float32), jnp.dtype(jnp.float64)):
        raise ValueError(f"dtype must be float32 or float64, got {dtype}")
    if not isinstance(scenarios, Scenario):
        raise TypeError(f"scenarios must be a cranejax.Scenario (see cranejax.scenario), got {type(scenarios).__name__}")
    if continuous and scenarios.sensor_noise_std is not None:
        raise ValueError("sensor_noise_std needs sampled control (continuous=False)")
    ndim = np.ndim(scenarios.q0)
    if ndim not in (1, 2):
        raise ValueError(f"scenario q0 must have shape (5,) or (B, 5), got {np.shape(scenarios.q0)}")
    traj = _rollout_jit(_cast(controller, dtype), _cast(scenarios, dtype), cfg, ndim == 2)
    # exact sample times (float64 on the host), e.g. whole seconds are exact
    interval = cfg.n_per_record * cfg.period
    return traj.replace(t=np.round(np.arange(cfg.n_records + 1) * interval, 12))
