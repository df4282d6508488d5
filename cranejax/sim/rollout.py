"""Closed-loop simulation: sampled-data (zero-order hold) or continuous control.

Sampled mode (default, the paper's setting).  Every control period Ts
(default 5 ms) the controller reads the (quantised, optionally noisy)
measurement, computes u, and u is held while the plant takes Ts/dt RK4 steps
of dt (default 1 ms).  The controller's own states (filter, estimator
integral) advance over the period by one RK4 step of length Ts with the
sampled measurement held, i.e. the filter is discretised exactly as a
zero-order-hold system to 4th order.

Continuous mode.  The plant and the controller states form one ODE,
integrated by RK4 at dt with the control recomputed at every stage.

Failures.  After every period a scenario whose state is non-finite, whose
cable left (l_min, l_max), or whose swing reached ±π/2 is flagged, and its
state is frozen at the last good value; the rest of the batch is unaffected.
The backward pass zeroes non-finite cotangents per scenario and per period,
so one failed scenario cannot turn a batch gradient into NaN.

Memory.  Each control period is rematerialised (``jax.checkpoint``) in the
backward pass: a gradient stores one carry per period, not the RK4 stages,
plus the period's failure mask (one bool per scenario), which spares the
backward pass the failure test and hence the period's end state (4 % less
gradient time, measured with ``benchmarks/grad_breakdown.py``).

Performance (issue 4; measured by ``benchmarks/core_speed.py``).

- Layout: inside the loop the batch is the minor (last) axis of every array
  (states (5, B), controller states (3, B) and (B,), the controller itself
  broadcast to (…, B) once), so each coordinate is a contiguous row; the
  per-scenario code is mapped with ``vmap(in_axes=-1, out_axes=-1)`` and the
  records are transposed once at the end to the (B, T, …) ``Trajectory``.
- Plant: rows, fusion barriers, rotated stage sines/cosines and a hand-written
  adjoint (``_integrate``); barriers only for batches of at least
  ``_fusion.MIN_BATCH`` per device, and only on XLA:CPU.
- Static switches (``Features``): sensor quantisation, actuator saturation and
  the kick are compiled in only when some scenario of the batch uses them
  (decided from concrete values; always on for traced inputs).
- Devices: a batch is split over all devices with ``jax.sharding``
  (``_sharding``); on a CPU that means one thread per forced host device.
"""

from __future__ import annotations

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.ad_checkpoint import checkpoint_name

from . import fusion as _fusion
from . import sharding as _sharding
from ..control.base import Measurement
from ..plant.dynamics import _rows, forward_dynamics
from .friction import closed_loop_step
from .integrate import plant_steps_rows, rk4
from ..common.pytree import pytree_dataclass
from .scenario import HALF_PI, Scenario
from .timing import TimeSettings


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
    fail_reason: (B,) int32, why it failed, an index into ``FAIL_REASONS``:
      0 none, 1 non-finite state, 2 cable length left (l_min, l_max),
      3 a swing angle reached ±90° (the first that applies, in this order).
      None in a ``Trajectory`` built by hand.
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
    fail_reason: jnp.ndarray = None


#: Text of each ``Trajectory.fail_reason`` code.
FAIL_REASONS = ("", "non-finite state", "cable length out of (l_min, l_max)", "swing angle reached ±90°")


class SimConfig(NamedTuple):
    """Static (hashable) settings of one compiled rollout."""

    dt: float
    n_sub: int
    period: float
    n_per_record: int
    n_records: int
    continuous: bool


def make_config(duration=30.0, dt=1e-3, control_period=5e-3, record_every=0.01, continuous=False) -> SimConfig:
    """Validate the time settings (all s) and return the static config."""
    return _sim_config(TimeSettings(duration=duration, dt=dt, control_period=control_period,
                                    record_every=record_every, continuous=continuous))


def _sim_config(time: TimeSettings) -> SimConfig:
    n_sub, n_per_record, n_records = time.steps()
    return SimConfig(time.dt, n_sub, n_sub * time.dt, n_per_record, n_records, time.continuous)


@jax.custom_vjp
def _finite_grad(x):
    """Identity whose backward pass replaces non-finite cotangents by 0."""
    return x


def _finite_grad_fwd(x):
    return x, None


def _finite_grad_bwd(_, ct):
    return (jax.tree.map(lambda c: jnp.where(jnp.isfinite(c), c, jnp.zeros_like(c)), ct),)


_finite_grad.defvjp(_finite_grad_fwd, _finite_grad_bwd)


class Features(NamedTuple):
    """Static (hashable) compile settings of one rollout, decided before
    tracing (``features_of``).  The first three switch off optional
    per-period work that would be the identity for every scenario of the
    batch (so results and gradients are unchanged), decided from concrete
    scenario values; a traced batch (``simulate`` called under the user's
    ``jit``) keeps them on.  The last two are performance settings from the
    backend and the batch size per device; neither changes a result."""

    quantise: bool = True  # some sensor_resolution > 0
    saturate: bool = True  # some u_max < inf
    kick: bool = True  # some kick_time < inf
    barriers: bool = False  # fusion barriers in the plant steps (XLA:CPU, see ``_fusion``)
    tile: int = 0  # scenarios per cache-sized tile of the batch (``_sharding.tile_size``), 0: whole


def _concrete(x):
    try:
        return np.asarray(x)
    except (TypeError, jax.errors.TracerArrayConversionError, jax.errors.ConcretizationTypeError):
        return None


def features_of(sc: Scenario, per_device_batch: int | None = None) -> Features:
    """The ``Features`` a (batch of) scenario(s) needs; all on when traced.
    ``per_device_batch`` sets the compile settings: the tile of the batch
    simulated at a time (``_sharding.tile_size``) and the fusion barriers,
    which only pay off for a large enough tile (``_fusion.MIN_BATCH``: below
    it the kernel count, not recomputation, sets the time)."""
    res, umax, kick = (_concrete(x) for x in (sc.sensor_resolution, sc.u_max, sc.kick_time))
    n = 1 if per_device_batch is None else per_device_batch
    tile = _sharding.tile_size(n)
    return Features(
        quantise=res is None or bool(np.any(res != 0)),
        saturate=umax is None or bool(np.any(umax < np.inf)),
        kick=kick is None or bool(np.any(kick < np.inf)),
        barriers=_fusion.enabled() and (tile or n) >= _fusion.MIN_BATCH,
        tile=tile,
    )


def _measure(sc: Scenario, q, dq, k, reads_velocity, quantise=True):
    qm = q
    if quantise:
        res = sc.sensor_resolution
        safe = jnp.where(res > 0, res, 1.0)
        qm = jnp.where(res > 0, jnp.round(q / safe) * safe, q)
    if sc.sensor_noise_std is not None:
        key = jax.random.fold_in(jax.random.PRNGKey(sc.seed), k)
        qm = qm + sc.sensor_noise_std * jax.random.normal(key, q.shape, q.dtype)
    return Measurement(q=qm, dq=dq if reads_velocity else None)


def _failure(sc: Scenario, q, dq, cs):
    """The ``FAIL_REASONS`` code of a state (int32 scalar; 0: healthy)."""
    leaves = [q, dq] + [jnp.ravel(x) for x in jax.tree.leaves(cs)]
    finite = jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in leaves]))
    p = sc.plant
    cable = (q[2] > p.l_min) & (q[2] < p.l_max)
    swing = (jnp.abs(q[3]) < HALF_PI) & (jnp.abs(q[4]) < HALF_PI)
    return jnp.where(~finite, 1, jnp.where(~cable, 2, jnp.where(~swing, 3, 0))).astype(jnp.int32)


def _applied(ctrl, sc, cs, meas, feats):
    u = ctrl.force(cs, meas, sc.target)
    return jnp.clip(u, -sc.u_max, sc.u_max) if feats.saturate else u


def _tick_one(ctrl, sc: Scenario, state, k, reason, fail_t, token, cfg: SimConfig, feats: Features):
    """One control period of one scenario (unbatched view; ``_rollout`` maps
    it over the batch on the minor axis).  ``reason``: the ``FAIL_REASONS``
    code so far (0: not failed).  Returns (state, reason, fail_t)."""
    reads_v = type(ctrl).reads_velocity
    target = sc.target
    dtype = sc.q0.dtype
    ctrl, (q, dq, cs) = _finite_grad((ctrl, state))
    t = k.astype(dtype) * cfg.period
    if feats.kick:
        # the first control instant at or after kick_time; t_{k-1} by the same
        # formula as t_k (not t_k − Ts), so that in float32 exactly one k qualifies
        t_prev = (k - 1).astype(dtype) * cfg.period
        kicked = (t >= sc.kick_time) & (t_prev < sc.kick_time)
        dq = dq + jnp.where(kicked, sc.kick_dq, jnp.zeros_like(dq))
    if cfg.continuous:
        fr = sc.plant.friction

        def f(y):
            qs, dqs, css = y
            meas = _measure(sc, qs, dqs, k, reads_v, feats.quantise)
            u = _applied(ctrl, sc, css, meas, feats)
            return dqs, forward_dynamics(sc.plant, qs, dqs, u), ctrl.rates(css, meas, target)

        if fr is None:
            new = rk4(f, (q, dq, cs), cfg.dt)
        else:
            new = closed_loop_step(f, sc.plant, (q, dq, cs), cfg.dt)
    else:
        meas = _measure(sc, q, dq, k, reads_v, feats.quantise)
        u = _applied(ctrl, sc, cs, meas, feats)
        cs_ = rk4(lambda s: ctrl.rates(s, meas, target), cs, cfg.period)
        q_, dq_ = plant_steps_rows(sc.plant, _rows(q, 5), _rows(dq, 5), _rows(u, 3), cfg.dt, cfg.n_sub, token)
        new = (jnp.stack(q_), jnp.stack(dq_), cs_)
    new_reason = jnp.where(reason != 0, reason, _failure(sc, *new))
    # saved by the rematerialisation policy of ``_rollout_tile``: the backward
    # pass then needs neither the period's end state nor the failure test
    keep = checkpoint_name(new_reason != 0, "freeze")
    state = jax.tree.map(lambda old, nw: jnp.where(keep, old, nw), (q, dq, cs), new)
    fail_t = jnp.where(keep & (reason == 0), t + cfg.period, fail_t)
    return state, new_reason, fail_t


def _record_one(ctrl, sc: Scenario, state, k, feats: Features):
    q, dq, cs = state
    meas = _measure(sc, q, dq, k, type(ctrl).reads_velocity, feats.quantise)
    return q, dq, _applied(ctrl, sc, cs, meas, feats), ctrl.mass_estimate(cs, meas, sc.target), cs


def _init_one(ctrl, sc: Scenario):
    cs0 = ctrl.init(sc.q0, sc.target)
    code = _failure(sc, sc.q0, sc.dq0, cs0)
    return (sc.q0, sc.dq0, cs0), code, jnp.where(code == 0, jnp.inf, 0.0).astype(sc.q0.dtype)


def _cast(tree, dtype):
    def cast(x):
        x = jnp.asarray(x)
        return x.astype(dtype) if jnp.issubdtype(x.dtype, jnp.floating) else x

    return jax.tree.map(cast, tree)


def _rollout(controller, scenarios: Scenario, cfg: SimConfig, batched: bool, feats: Features = Features(),
             n_shards: int = 1):
    """The compiled rollout, split over ``n_shards`` devices (``_sharding``)."""
    if not batched or n_shards <= 1:
        return _rollout_local(controller, scenarios, cfg, batched, feats)

    def local(ctrl, sc):
        tr = _rollout_local(ctrl, sc, cfg, True, feats)
        return tr.t, tr.replace(t=None)

    t, tr = _sharding.shard_batch(local, n_shards, scenarios.q0.shape[0])(controller, scenarios)
    return tr.replace(t=t)


def _rollout_local(controller, scenarios: Scenario, cfg: SimConfig, batched: bool, feats: Features):
    """The rollout on one device: the batch in tiles of ``feats.tile``
    scenarios, one after the other (``_sharding.tile_batch``), or whole."""
    sc = scenarios if batched else jax.tree.map(lambda x: jnp.asarray(x)[None], scenarios)
    B = sc.q0.shape[0]
    run = partial(_rollout_tile, controller, cfg=cfg, feats=feats)
    recs, reason, fail_time = _sharding.tile_batch(run, B, feats.tile)(sc)
    if not batched:
        recs, reason, fail_time = jax.tree.map(lambda x: x[0], (recs, reason, fail_time))
    q, dq, u, m_hat, cs = recs
    t = jnp.arange(cfg.n_records + 1, dtype=sc.q0.dtype) * (cfg.n_per_record * cfg.period)
    return Trajectory(t=t, q=q, dq=dq, u=u, m_hat=m_hat, controller_state=cs, target=scenarios.target,
                      failed=reason != 0, fail_time=fail_time, fail_reason=reason)


def _rollout_tile(controller, sc: Scenario, cfg: SimConfig, feats: Features):
    """Roll out a batch of scenarios (leaves with a leading axis B); returns
    (records (q, dq, u, m_hat, cs) with leaves (B, T, ...), fail_reason (B,),
    fail_time (B,)).  Layout: the batch is the minor (last) axis of every
    array inside the loop (states (5, B), controller states (3, B) and (B,)),
    so that each coordinate is a contiguous row and the per-scenario code
    (``_tick_one``, written for (5,) vectors) vectorises along the batch after
    ``vmap(in_axes=-1, out_axes=-1)``.  The records are transposed once at the
    end to the (B, T, ...) layout of ``Trajectory``."""
    sc = jax.tree.map(lambda x: jnp.moveaxis(x, 0, -1), sc)
    B = sc.q0.shape[-1]
    # The controller is shared by the batch; broadcasting it once to the same
    # batch-minor layout keeps its per-scenario cotangents (zeroed per scenario
    # and period by ``_finite_grad``) contiguous (.., B) accumulators inside the
    # loop, summed over the batch once at the end instead of every period.
    controller = jax.tree.map(lambda x: jnp.broadcast_to(jnp.asarray(x)[..., None], jnp.shape(x) + (B,)), controller)
    state0, reason0, fail_t0 = jax.vmap(_init_one, in_axes=(-1, -1), out_axes=-1)(controller, sc)
    tick_b = jax.vmap(partial(_tick_one, cfg=cfg, feats=feats), in_axes=(-1, -1, -1, None, -1, -1, None), out_axes=-1)
    token = _fusion.runtime_token() if feats.barriers else None
    record_b = jax.vmap(partial(_record_one, feats=feats), in_axes=(-1, -1, -1, None), out_axes=-1)

    @partial(jax.checkpoint, policy=jax.checkpoint_policies.save_only_these_names("freeze"))
    def tick(carry, _):
        state, k, reason, fail_t = carry
        state, reason, fail_t = tick_b(controller, sc, state, k, reason, fail_t, token)
        return (state, k + 1, reason, fail_t), None

    def record(carry):
        return record_b(controller, sc, carry[0], carry[1])

    def chunk(carry, _):
        rec = record(carry)
        carry, _ = jax.lax.scan(tick, carry, None, length=cfg.n_per_record)
        return carry, rec

    carry0 = (state0, jnp.zeros((), jnp.int32), reason0, fail_t0)
    carry, recs = jax.lax.scan(chunk, carry0, None, length=cfg.n_records)
    last = record(carry)
    # (T, ..., B) -> (B, T, ...)
    recs = jax.tree.map(lambda r, l: jnp.moveaxis(jnp.concatenate([r, l[None]], axis=0), -1, 0), recs, last)
    return recs, carry[2], carry[3]


_rollout_jit = jax.jit(_rollout, static_argnums=(2, 3, 4, 5))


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
    time: TimeSettings | None = None,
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
      time: a ``TimeSettings`` instead of the five time keywords above
        (which must then keep their defaults).

    Returns a ``Trajectory``.  One compilation per (controller type and
    options, scenario structure, time settings, batch shape, ``Features``);
    ``jax.grad`` through ``simulate`` works (each control period is
    rematerialised).  With several devices (e.g.
    ``XLA_FLAGS=--xla_force_host_platform_device_count=2`` on a CPU) a batch of
    at least 32 scenarios per device is split over them (``_sharding``); the
    returned arrays are then sharded along the batch.
    """
    if time is None:
        cfg = make_config(duration, dt, control_period, record_every, continuous)
    elif (duration, dt, control_period, continuous, record_every) != (30.0, 1e-3, 5e-3, False, 0.01):
        raise ValueError("simulate: give the time settings either as time=TimeSettings(...) or as keywords, not both")
    else:
        cfg = _sim_config(time)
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
    batch = np.shape(scenarios.q0)[0] if ndim == 2 else 1
    n_shards = _sharding.shard_count(batch) if ndim == 2 else 1
    feats = features_of(scenarios, -(-batch // n_shards))
    traj = _rollout_jit(_cast(controller, dtype), _cast(scenarios, dtype), cfg, ndim == 2, feats, n_shards)
    # exact sample times (float64 on the host), e.g. whole seconds are exact
    interval = cfg.n_per_record * cfg.period
    return traj.replace(t=np.round(np.arange(cfg.n_records + 1) * interval, 12))
