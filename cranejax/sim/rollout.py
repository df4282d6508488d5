"""Closed-loop simulation: sampled-data (zero-order hold) or continuous control.

Sampled mode (default, the paper's setting).  Every control period Ts
(default 5 ms) the controller reads the (quantised, optionally noisy)
measurement, computes u, and u is held while the plant takes Ts/dt RK4 steps
of dt (default 1 ms).  The controller's own states (filter, estimator
integral) advance over the period with the sampled measurement held, exactly (``Controller.advance``: the adaptive
laws' filter is linear with the sample held, so a matrix exponential per axis
gives its zero-order-hold discretisation at any Ts·|λ|).

Delay and actuator dynamics (sampled mode only; off by default, and then
the carry and every result are exactly those without them).  A measurement
delay of d periods (``Scenario.delay``): the controller at instant k reads
the sample of instant max(k − d, 0), from a buffer of the last D samples in
the carry (D the batch's largest delay, ``Features.delay``;
``delayed_measure``).  Actuator lag and rate limit (``Scenario.actuator_lag``,
``rate_limit``): the command is held, the applied input follows
u̇_a = clip((u_cmd − u_a)/τ, −r, r) from u_a(0) = the first command, solved
exactly (``actuator_response``) at every RK4 stage of the plant
(``lagged_plant_steps``); the carry holds u_a.

Continuous mode.  The plant and the controller states form one ODE,
integrated by RK4 at dt with the control recomputed at every stage; with
friction by the IMEX step of ``friction.py``, and a step that takes an axis
through its friction's knee (and the step after it) is redone in substeps,
for the rows that need it only (``redo_knee_passages``).

Loop.  The scan carry is a ``SimState`` (q, dq, controller state, held
input, period index, failure reason and time).  One control period
(``period``) is the sequence of stages ``guard_gradients`` → ``apply_kick``
→ ``control`` → ``plant_steps`` (sampled) or ``continuous_step`` →
``check_failure_and_freeze`` (then, over the batch, ``redo_knee_passages``
in continuous friction runs), each a pure function of the ``Loop`` (the
controller, any object satisfying ``control.base.Controller``; the scenario;
the static settings) and the state, written for one scenario.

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

import dataclasses
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.ad_checkpoint import checkpoint_name

from ..common import stored as _stored
from ..common.pytree import pytree_dataclass, static_field
from ..control.base import Measurement
from ..plant.dynamics import _rows, forward_dynamics
from . import fusion as _fusion
from . import sharding as _sharding
from .friction import closed_loop_step, knee_passage, passage_substeps
from .integrate import plant_steps_rows, rk4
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
    delay: int = 0  # the measurement buffer's length: the batch's largest ``Scenario.delay`` (0: no buffer)


def _concrete(x):
    try:
        return np.asarray(x)
    except (TypeError, jax.errors.TracerArrayConversionError, jax.errors.ConcretizationTypeError):
        return None


def features_of(sc: Scenario, per_device_batch: int | None = None, max_delay: int | None = None) -> Features:
    """The ``Features`` a (batch of) scenario(s) needs; all on when traced.
    ``per_device_batch`` sets the compile settings: the tile of the batch
    simulated at a time (``_sharding.tile_size``) and the fusion barriers,
    which only pay off for a large enough tile (``_fusion.MIN_BATCH``: below
    it the kernel count, not recomputation, sets the time).  The delay
    buffer's length is ``max_delay`` when given (a concrete batch must not
    exceed it), else the batch's largest delay, which must then be concrete."""
    res, umax, kick = (_concrete(x) for x in (sc.sensor_resolution, sc.u_max, sc.kick_time))
    n = 1 if per_device_batch is None else per_device_batch
    tile = _sharding.tile_size(n)
    delay = 0
    if sc.delay is not None:
        d = _concrete(sc.delay)
        if d is None and max_delay is None:
            raise ValueError("Scenario.delay is traced (simulate under your jit or grad): give simulate(max_delay=D), "
                             "the longest delay any batch may have, in control periods (it sizes the measurement buffer)")
        delay = int(max_delay) if d is None else int(np.max(d, initial=0))
        if max_delay is not None:
            if delay > max_delay:
                raise ValueError(f"Scenario.delay: {delay} control periods exceeds max_delay = {max_delay}")
            delay = int(max_delay)
    return Features(
        quantise=res is None or bool(np.any(res != 0)),
        saturate=umax is None or bool(np.any(umax < np.inf)),
        kick=kick is None or bool(np.any(kick < np.inf)),
        barriers=_fusion.enabled() and (tile or n) >= _fusion.MIN_BATCH,
        tile=tile,
        delay=delay,
    )


def measurement(sc: Scenario, q, dq, k, reads_velocity, quantise=True) -> Measurement:
    """What the sensors report at control instant ``k`` (int32) for the true
    state ``q``, ``dq`` (5,): positions rounded to ``sc.sensor_resolution``
    (when ``quantise``), plus seeded Gaussian noise; ``dq`` only for a
    controller that ``reads_velocity``.

    The rounding's derivative is taken as the identity (a straight-through
    estimator): the true one is 0 almost everywhere, which would cut every
    sensor path out of ``jax.grad`` through a quantised loop (the gradient
    then disagrees with finite differences even in sign).  The value is
    exactly round(q/step)·step: q + (r − q) = r in floating point, since
    |r − q| ≤ |q| makes the difference exact (Sterbenz)."""
    qm = q
    if quantise:
        res = sc.sensor_resolution
        safe = jnp.where(res > 0, res, 1.0)
        rounded = jnp.round(q / safe) * safe
        qm = jnp.where(res > 0, q + jax.lax.stop_gradient(rounded - q), q)
    if sc.sensor_noise_std is not None:
        key = jax.random.fold_in(jax.random.PRNGKey(sc.seed), k)
        qm = qm + sc.sensor_noise_std * jax.random.normal(key, q.shape, q.dtype)
    return Measurement(q=qm, dq=dq if reads_velocity else None)


def failure_code(sc: Scenario, q, dq, cs):
    """The ``FAIL_REASONS`` code of a state (int32 scalar; 0: healthy)."""
    leaves = [q, dq] + [jnp.ravel(x) for x in jax.tree.leaves(cs)]
    finite = jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in leaves]))
    p = sc.plant
    cable = (q[2] > p.l_min) & (q[2] < p.l_max)
    swing = (jnp.abs(q[3]) < HALF_PI) & (jnp.abs(q[4]) < HALF_PI)
    return jnp.where(~finite, 1, jnp.where(~cable, 2, jnp.where(~swing, 3, 0))).astype(jnp.int32)


@pytree_dataclass
class SimState:
    """The loop's carry: everything one scenario's rollout holds from one
    control period to the next (the unbatched view; inside the loop every
    leaf but ``k`` has the batch as its minor axis, ``STATE_AXES``).

    q, dq: (5,) plant positions (rad, m) and velocities (rad/s, m/s).
    ctrl: the controller's state pytree (``Controller.init``).
    u: (3,) the input (τs N·m, Fx N, Fl N) held over the last sampled period
      (zero before the first period, and in continuous mode; not frozen).
    k: int32 scalar, the index of the next control period, shared by the batch.
    reason: int32, the ``FAIL_REASONS`` code so far (0: not failed).
    fail_time: s, the end of the period in which it failed (inf: none).
    buf: with a measurement delay (``Features.delay`` = D > 0), the last D
      measurements, newest first (a ``Measurement`` with leaves (D, 5)); else
      None (the carry is then exactly the delay-free one).
    ua: with actuator dynamics (``Scenario.actuator_lag`` given), the applied
      input (3,) at the end of the last period (``u`` is then the command);
      else None.
    """

    q: jnp.ndarray
    dq: jnp.ndarray
    ctrl: object
    u: jnp.ndarray
    k: jnp.ndarray
    reason: jnp.ndarray
    fail_time: jnp.ndarray
    buf: object = None
    ua: jnp.ndarray | None = None


#: ``vmap`` axes of a ``SimState`` inside the loop: the batch minor, ``k`` shared.
STATE_AXES = SimState(q=-1, dq=-1, ctrl=-1, u=-1, k=None, reason=-1, fail_time=-1, buf=-1, ua=-1)


@pytree_dataclass
class Loop:
    """What a period of one scenario reads besides its ``SimState``: the first
    argument of every stage.  ``controller`` and ``scenario`` are batched like
    the state (``loop_axes``); ``token`` is the fusion-barrier token
    (``fusion.runtime_token``, shared) or None; ``cfg`` and ``feats`` are the
    static time and compile settings."""

    controller: object
    scenario: Scenario
    token: object = None
    cfg: SimConfig = static_field(default=None)
    feats: Features = static_field(default=Features())


def loop_axes(loop: Loop) -> Loop:
    """``vmap`` axes of ``loop`` inside the loop: controller and scenario
    batch-minor, the token shared."""
    return loop.replace(controller=-1, scenario=-1, token=None)


def over_batch(stage, loop: Loop, *states: SimState, out_axes=-1):
    """``stage(loop, *states)`` (written for one scenario) mapped over the
    batch-minor axis of ``loop`` and ``states``."""
    return jax.vmap(stage, in_axes=(loop_axes(loop),) + (STATE_AXES,) * len(states), out_axes=out_axes)(loop, *states)


def init_state(loop: Loop) -> SimState:
    """The state at t = 0: ``scenario.q0``, ``dq0``, the controller's
    ``init``, failed at once (fail_time 0) if the start itself is bad."""
    sc = loop.scenario
    cs0 = loop.controller.init(sc.q0, sc.target)
    code = failure_code(sc, sc.q0, sc.dq0, cs0)
    s = SimState(q=sc.q0, dq=sc.dq0, ctrl=cs0, u=jnp.zeros_like(sc.q0[:3]), k=jnp.zeros((), jnp.int32),
                 reason=code, fail_time=jnp.where(code == 0, jnp.inf, 0.0).astype(sc.q0.dtype))
    if loop.feats.delay:  # before t = 0 the sensors read what they read at t = 0
        m0 = measure(loop, s)
        s = s.replace(buf=jax.tree.map(lambda x: jnp.broadcast_to(x, (loop.feats.delay,) + x.shape), m0))
    if sc.actuator_lag is not None:  # set to the first command at k = 0 (``control``)
        s = s.replace(ua=jnp.zeros_like(sc.q0[:3]))
    return s


def _time(loop: Loop, k):
    return k.astype(loop.scenario.q0.dtype) * loop.cfg.period


def measure(loop: Loop, s: SimState) -> Measurement:
    """The sensors' ``Measurement`` of ``s`` at its control instant."""
    return measurement(loop.scenario, s.q, s.dq, s.k, type(loop.controller).reads_velocity, loop.feats.quantise)


def delayed_measure(loop: Loop, s: SimState):
    """(what the controller reads at instant k, the new buffer): the sample
    of instant max(k − delay, 0), from ``s.buf`` and this instant's
    measurement; without a buffer (``Features.delay`` 0) this instant's
    measurement and None."""
    now = measure(loop, s)
    if not loop.feats.delay:
        return now, None
    stack = jax.tree.map(lambda n, b: jnp.concatenate([n[None], b], axis=0), now, s.buf)
    d = jnp.clip(loop.scenario.delay, 0, loop.feats.delay)
    return jax.tree.map(lambda x: x[d], stack), jax.tree.map(lambda x: x[:-1], stack)


def _applied(loop: Loop, cs, meas):
    sc = loop.scenario
    u = loop.controller.force(cs, meas, sc.target)
    return jnp.clip(u, -sc.u_max, sc.u_max) if loop.feats.saturate else u


def guard_gradients(loop: Loop, s: SimState):
    """(loop, s) unchanged; in the backward pass the cotangents of the
    controller and of q, dq, the controller state (and the delay buffer and
    applied input, when on) are zeroed where not finite, per scenario and
    per period."""
    ctrl, (q, dq, cs, buf, ua) = _finite_grad((loop.controller, (s.q, s.dq, s.ctrl, s.buf, s.ua)))
    return loop.replace(controller=ctrl), s.replace(q=q, dq=dq, ctrl=cs, buf=buf, ua=ua)


def apply_kick(loop: Loop, s: SimState) -> SimState:
    """Add ``kick_dq`` to dq at the first control instant at or after
    ``kick_time`` (compiled only with ``feats.kick``)."""
    if not loop.feats.kick:
        return s
    sc = loop.scenario
    # t_{k-1} by the same formula as t_k (not t_k − Ts), so that in float32 exactly one k qualifies
    kicked = (_time(loop, s.k) >= sc.kick_time) & (_time(loop, s.k - 1) < sc.kick_time)
    return s.replace(dq=s.dq + jnp.where(kicked, sc.kick_dq, jnp.zeros_like(s.dq)))


def control(loop: Loop, s: SimState) -> SimState:
    """Sampled control: measure, compute the input to hold (saturated), and
    advance the controller's state over the period with that measurement held
    (``Controller.advance``: exact for the adaptive laws)."""
    meas, buf = delayed_measure(loop, s)
    target = loop.scenario.target
    u = _applied(loop, s.ctrl, meas)
    cs = loop.controller.advance(s.ctrl, meas, target, loop.cfg.period)
    s = s.replace(u=u, ctrl=cs, buf=buf)
    if s.ua is not None:  # the drives start out applying the first command
        s = s.replace(ua=jnp.where(s.k == 0, u, s.ua))
    return s


def plant_steps(loop: Loop, s: SimState) -> SimState:
    """The plant over one sampled period: ``cfg.n_sub`` steps of ``cfg.dt``
    with ``s.u`` held (``integrate.plant_steps_rows``); with actuator
    dynamics, ``lagged_plant_steps``."""
    if s.ua is not None:
        return lagged_plant_steps(loop, s)
    cfg = loop.cfg
    q, dq = plant_steps_rows(loop.scenario.plant, _rows(s.q, 5), _rows(s.dq, 5), _rows(s.u, 3), cfg.dt, cfg.n_sub,
                             loop.token)
    return s.replace(q=jnp.stack(q), dq=jnp.stack(dq))


def actuator_output(sc: Scenario, u_cmd, ua):
    """The applied input (3,): u_a on lagged axes, the command elsewhere."""
    return jnp.where(sc.actuator_lag > 0, ua, u_cmd)


def actuator_response(sc: Scenario, u_cmd, ua0, t):
    """The applied input u_a(t) (3,) at time ``t`` (s) after the start of a
    period with the command ``u_cmd`` held, from u_a(0) = ``ua0``: the exact
    solution of u̇_a = clip((u_cmd − u_a)/τ, −r, r) per axis.  While
    |u_cmd − u_a| > r·τ the input ramps at the rate limit r, until
    t₁ = (|e₀| − r·τ)/r; then the error decays as e^{−(t − t₁)/τ}.  On an axis
    without lag (τ = 0) the applied input is the command."""
    tau, r = sc.actuator_lag, sc.rate_limit
    lagged = tau > 0
    tau_ = jnp.where(lagged, tau, 1.0)
    finite = jnp.isfinite(r)
    r_ = jnp.where(finite, r, 1.0)
    e0 = u_cmd - ua0
    sgn, mag = jnp.sign(e0), jnp.abs(e0)
    t1 = jnp.where(finite, jnp.maximum((mag - r_ * tau_) / r_, 0.0), 0.0)
    e1 = sgn * jnp.where(finite, jnp.minimum(mag, r_ * tau_), mag)
    ramp = ua0 + sgn * r_ * t
    decay = u_cmd - e1 * jnp.exp(-jnp.maximum(t - t1, 0.0) / tau_)
    return jnp.where(lagged, jnp.where(t < t1, ramp, decay), u_cmd)


def lagged_plant_steps(loop: Loop, s: SimState) -> SimState:
    """The plant over one sampled period with actuator dynamics: the
    command ``s.u`` held, the applied input the exact ``actuator_response``
    evaluated at every RK4 stage's time (the time since the period's start
    is integrated with the state, exactly), ``cfg.n_sub`` steps of
    ``cfg.dt``: RK4 without friction, the IMEX step of ``friction.py`` with
    it (as ``continuous_step``, without the knee substeps)."""
    sc, cfg = loop.scenario, loop.cfg

    def f(y):
        q, dq, t = y
        ua = actuator_response(sc, s.u, s.ua, t)
        return dq, forward_dynamics(sc.plant, q, dq, ua), jnp.ones_like(t)

    if sc.plant.friction is None:
        step = lambda y: rk4(f, y, cfg.dt)
    else:
        step = lambda y: tuple(closed_loop_step(f, sc.plant, y, cfg.dt))
    q, dq, _ = jax.lax.fori_loop(0, cfg.n_sub, lambda _, y: step(y), (s.q, s.dq, jnp.zeros_like(s.q[0])))
    return s.replace(q=q, dq=dq, ua=actuator_response(sc, s.u, s.ua, jnp.asarray(cfg.period, s.q.dtype)))


def continuous_step(loop: Loop, s: SimState, h: float | None = None) -> SimState:
    """Continuous control: plant and controller as one ODE, one step of
    ``h`` (s; default ``cfg.dt``) with the control recomputed at every stage:
    RK4 without friction, the IMEX step of ``friction.py`` (friction
    implicit) with it.  The step's ``k`` is the period's (a substep of
    ``period_in_substeps`` leaves it as it is)."""
    sc, ctrl = loop.scenario, loop.controller
    h = loop.cfg.dt if h is None else h

    def f(y):
        qs, dqs, css = y
        meas = measurement(sc, qs, dqs, s.k, type(ctrl).reads_velocity, loop.feats.quantise)
        u = _applied(loop, css, meas)
        return dqs, forward_dynamics(sc.plant, qs, dqs, u), ctrl.rates(css, meas, sc.target)

    if sc.plant.friction is None:
        q_, dq_, cs_ = rk4(f, (s.q, s.dq, s.ctrl), h)
    else:
        q_, dq_, cs_ = closed_loop_step(f, sc.plant, (s.q, s.dq, s.ctrl), h)
    return s.replace(q=q_, dq=dq_, ctrl=cs_)


def passes_knee(loop: Loop, before, trial: SimState):
    """Whether a continuous friction step passed an axis's friction knee
    (``friction.knee_passage``), judged from ``before``, the previous step's
    single-step velocities (5,) (the start's at the first step), to
    ``trial.dq``, this step's; such a step is redone in
    ``friction.passage_substeps(dt)`` substeps (``redo_knee_passages``).

    Single step against single step, not against the (redone) start: the
    single step's end velocity of an axis that creeps near its knee is off
    the slow manifold by a steady offset (its positions are not: they
    integrate the stage velocities, which are on it), so comparing it with a
    redone step's accurate velocity would flag every step of a creep after a
    passage; against the previous single step the offset cancels
    (docs/model.md §6)."""
    return knee_passage(loop.scenario.plant.friction, before, trial.dq, loop.cfg.dt)


@pytree_dataclass
class Knee:
    """The knee test's carry in continuous friction runs (batch-minor):
    ``dq`` (5, B) the previous single step's end velocities (the start's
    before the first step), ``passed`` (B,) bool whether that step passed a
    knee (so that this step is the passage's tail and is redone too)."""

    dq: jnp.ndarray
    passed: jnp.ndarray


def knee_start(loop: Loop, s: SimState) -> Knee | None:
    """The ``Knee`` carry at t = 0 (the start's velocities, no passage), or
    None where the run redoes no steps (sampled mode, or no friction)."""
    if not (loop.cfg.continuous and loop.scenario.plant.friction is not None):
        return None
    return Knee(dq=s.dq, passed=jnp.zeros_like(s.reason, dtype=bool))


#: The knee redo's sub-batch sizes, as divisors of the batch B: a step redoes
#: the rows that need it in the smallest sub-batch of B // d rows that holds
#: them (``redo_ladder``; the whole batch, d = 1, always among them).  Small
#: sub-batches because a step's redo usually concerns a few rows of a varied
#: batch; see docs/model.md §6 for the measured costs.
REDO_ROWS_DIVISORS = (64, 16, 4, 1)


def redo_ladder(B: int) -> tuple[int, ...]:
    """The sub-batch sizes (ascending, distinct, each ≥ 1, the last B) of the
    knee redo in a batch of B: B // d for d in ``REDO_ROWS_DIVISORS``, and B."""
    return tuple(sorted({max(1, B // d) for d in REDO_ROWS_DIVISORS} | {B}))


def _batch_rows(tree, idx):
    """The batch-minor rows ``idx`` of every leaf of ``tree``."""
    return jax.tree.map(lambda x: jnp.take(x, idx, axis=-1), tree)


def redo_rows(loop: Loop, s: SimState, trial: SimState, take, rows: int) -> SimState:
    """``trial`` with the rows where ``take`` (B,) (at most ``rows`` of them)
    replaced by their period from ``s`` in substeps, computed on those rows
    only: gathered into a sub-batch of ``rows`` (padded with the last row),
    then scattered back (batch-minor layout; the padding is dropped)."""
    B = take.shape[-1]
    idx = jnp.nonzero(take, size=rows, fill_value=B)[0]
    safe = jnp.minimum(idx, B - 1)
    sub_loop = loop.replace(controller=_batch_rows(loop.controller, safe), scenario=_batch_rows(loop.scenario, safe))
    batched = [f.name for f in dataclasses.fields(SimState) if getattr(STATE_AXES, f.name) is not None]
    sub = s.replace(**{f: _batch_rows(getattr(s, f), safe) for f in batched})
    redone = period_in_substeps(sub_loop, sub)
    put = lambda full, part: full.at[..., idx].set(part, mode="drop")
    return trial.replace(**{f: jax.tree.map(put, getattr(trial, f), getattr(redone, f)) for f in batched})


def redo_knee_passages(loop: Loop, start: SimState, trial: SimState, knee: Knee) -> tuple[SimState, Knee]:
    """Continuous friction stage after the single step: (the period's end,
    the next ``Knee``).  ``trial`` is the period from ``start`` taken as one
    step (states (5, B)); a row whose step passed a friction knee
    (``passes_knee``, against ``knee.dq``) or follows one (``knee.passed``)
    is redone from ``start`` in ``friction.passage_substeps(dt)`` substeps,
    because a step through tanh's knee leaves a velocity error that does not
    fall with dt (docs/model.md §6).  Those n rows are redone in the
    smallest sub-batch of ``redo_ladder(B)`` that holds them (``redo_rows``;
    none when n = 0), each row as in its single run."""
    passed = jax.vmap(passes_knee, in_axes=(loop_axes(loop), -1, STATE_AXES))(loop, knee.dq, trial)
    take = passed | knee.passed
    ladder = redo_ladder(take.shape[-1])
    branches = [lambda: trial] + [partial(redo_rows, loop, start, trial, take, rows) for rows in ladder]
    which = jnp.searchsorted(jnp.asarray((0,) + ladder), jnp.sum(take))  # 0: n = 0; i: ladder[i-2] < n ≤ ladder[i-1]
    return jax.lax.switch(which, branches), Knee(dq=trial.dq, passed=passed)


def check_failure_and_freeze(loop: Loop, start: SimState, end: SimState) -> SimState:
    """``end`` of the period, or ``start`` (q, dq and controller state frozen)
    if the scenario has failed by then; sets ``reason`` and ``fail_time`` at
    the first failure and advances ``k``."""
    reason = jnp.where(start.reason != 0, start.reason, failure_code(loop.scenario, end.q, end.dq, end.ctrl))
    # saved by the rematerialisation policy of ``_rollout_tile``: the backward
    # pass then needs neither the period's end state nor the failure test
    keep = checkpoint_name(reason != 0, "freeze")
    q, dq, cs = jax.tree.map(lambda old, nw: jnp.where(keep, old, nw), (start.q, start.dq, start.ctrl),
                             (end.q, end.dq, end.ctrl))
    fail_time = jnp.where(keep & (start.reason == 0), _time(loop, start.k) + loop.cfg.period, start.fail_time)
    return end.replace(q=q, dq=dq, ctrl=cs, k=start.k + 1, reason=reason, fail_time=fail_time)


def start_period(loop: Loop, s: SimState) -> tuple[Loop, SimState]:
    """The stages before the plant: ``guard_gradients``, then ``apply_kick``."""
    loop, s = guard_gradients(loop, s)
    return loop, apply_kick(loop, s)


def period(loop: Loop, s: SimState) -> SimState:
    """One control period of one scenario (the unbatched view; ``_rollout_tile``
    maps it over the batch-minor axis): the stages in order."""
    loop, start = start_period(loop, s)
    end = continuous_step(loop, start) if loop.cfg.continuous else plant_steps(loop, control(loop, start))
    return check_failure_and_freeze(loop, start, end)


def period_in_substeps(loop: Loop, s: SimState) -> SimState:
    """One continuous control period of a batch (batch-minor: states (5, B))
    with its step taken as n = ``friction.passage_substeps(dt)`` substeps
    of dt/n: ``period`` with ``continuous_step`` repeated.  The loop over the
    substeps is at the batch level, around the mapped step, so that its carry
    keeps the batch-minor layout (a loop inside the per-scenario stage is
    mapped into one whose carry has the batch major, which made each substep
    about twice a full step; docs/model.md §6)."""
    n = passage_substeps(loop.cfg.dt)
    axes = (loop_axes(loop), STATE_AXES)
    loop, start = jax.vmap(start_period, in_axes=axes, out_axes=axes)(loop, s)
    step = partial(continuous_step, h=loop.cfg.dt / n)
    end = jax.lax.fori_loop(0, n, lambda _, y: over_batch(step, loop, y, out_axes=STATE_AXES), start)
    return over_batch(check_failure_and_freeze, loop, start, end, out_axes=STATE_AXES)


def record(loop: Loop, s: SimState):
    """The recorded sample of ``s``: (q, dq, u applied now, m̂_c, controller state)."""
    meas, _ = delayed_measure(loop, s)
    u = _applied(loop, s.ctrl, meas)
    if s.ua is not None:
        u = actuator_output(loop.scenario, u, jnp.where(s.k == 0, u, s.ua))
    return s.q, s.dq, u, loop.controller.mass_estimate(s.ctrl, meas, loop.scenario.target), s.ctrl


def _cast(tree, dtype):
    """Every floating leaf of ``tree`` as ``dtype``.  JAX arrays and tracers
    are cast by JAX; other leaves (NumPy arrays, Python numbers) on the host by
    NumPy, with the same rounding, or left as they are when not floating (the
    jitted rollout takes them as ``jnp.asarray`` would): ``jnp.asarray`` of a
    NumPy array dispatches a small compiled program per shape, six of them
    traced, looked up and run in a ``cranejax simulate``."""

    def cast(x):
        if isinstance(x, (jax.Array, jax.core.Tracer)):
            return x.astype(dtype) if jnp.issubdtype(x.dtype, jnp.floating) else x
        a = np.asarray(x)
        return a.astype(dtype) if np.issubdtype(a.dtype, np.floating) else x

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


def batch_minor(controller, sc: Scenario):
    """(controller, scenarios) in the loop's layout: every scenario leaf with
    its leading batch axis B moved last, the shared controller broadcast to
    (..., B).  Broadcasting the controller once keeps its per-scenario
    cotangents (zeroed per scenario and period by ``guard_gradients``)
    contiguous (.., B) accumulators inside the loop, summed over the batch
    once at the end instead of every period."""
    sc = jax.tree.map(lambda x: jnp.moveaxis(x, 0, -1), sc)
    B = sc.q0.shape[-1]
    controller = jax.tree.map(lambda x: jnp.broadcast_to(jnp.asarray(x)[..., None], jnp.shape(x) + (B,)), controller)
    return controller, sc


def _rollout_tile(controller, sc: Scenario, cfg: SimConfig, feats: Features):
    """Roll out a batch of scenarios (leaves with a leading axis B); returns
    (records (q, dq, u, m_hat, cs) with leaves (B, T, ...), fail_reason (B,),
    fail_time (B,)).  Layout: the batch is the minor (last) axis of every
    array inside the loop (``batch_minor``: states (5, B), controller states
    (3, B) and (B,)), so that each coordinate is a contiguous row and the
    per-scenario stages (written for (5,) vectors) vectorise along the batch
    (``over_batch``).  The scan carry is (state, knee): a ``Knee`` in
    continuous friction runs, whose every step is followed by the stage
    ``redo_knee_passages``, else None.  The records are transposed once at
    the end to the (B, T, ...) layout of ``Trajectory``."""
    controller, sc = batch_minor(controller, sc)
    token = _fusion.runtime_token() if feats.barriers else None
    loop = Loop(controller, sc, token, cfg, feats)
    state0 = over_batch(init_state, loop, out_axes=STATE_AXES)

    @partial(jax.checkpoint, policy=jax.checkpoint_policies.save_only_these_names("freeze"))
    def tick(carry, _):
        s, knee = carry
        end = over_batch(period, loop, s, out_axes=STATE_AXES)
        if knee is not None:
            end, knee = redo_knee_passages(loop, s, end, knee)
        return (end, knee), None

    def chunk(carry, _):
        rec = over_batch(record, loop, carry[0])
        carry, _ = jax.lax.scan(tick, carry, None, length=cfg.n_per_record)
        return carry, rec

    (s, _), recs = jax.lax.scan(chunk, (state0, knee_start(loop, state0)), None, length=cfg.n_records)
    last = over_batch(record, loop, s)
    # (T, ..., B) -> (B, T, ...)
    recs = jax.tree.map(lambda r, l: jnp.moveaxis(jnp.concatenate([r, l[None]], axis=0), -1, 0), recs, last)
    return recs, s.reason, s.fail_time


_rollout_jit = jax.jit(_rollout, static_argnums=(2, 3, 4, 5))
#: XLA:CPU options of a single scenario's rollout (what ``cranejax simulate``
#: runs): the elemental IR emitters instead of the MLIR fusion emitters
#: compile it in a third of the time (0.6 s of CPU against 1.8 s, Exp. 1) and
#: run it as fast; a few recorded values differ by 1-3 float32 units in the
#: last place (docs/startup.md).  Batches keep XLA's defaults.
SINGLE_CPU_OPTIONS = {"xla_cpu_use_fusion_emitters": False}
_rollout_single_cpu = jax.jit(_rollout, static_argnums=(2, 3, 4, 5), compiler_options=SINGLE_CPU_OPTIONS)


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
    max_delay: int | None = None,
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
      max_delay: the measurement buffer's length, control periods, for
        batches with ``Scenario.delay``: needed when the batch is traced
        (``simulate`` under your own ``jit`` or ``grad``, as tuning does;
        a traced delay above it reads the sample of ``max_delay`` periods
        ago); with a concrete batch it is optional, must be ≥ the batch's
        largest delay, and keeps one compiled program for every batch.

    Returns a ``Trajectory``.  One compilation per (controller type and
    options, scenario structure, time settings, batch shape, ``Features``);
    ``jax.grad`` through ``simulate`` works (each control period is
    rematerialised).  With several devices (``cranejax.use_all_cores()`` or
    ``XLA_FLAGS=--xla_force_host_platform_device_count=2`` on a CPU) a batch of
    at least 32 scenarios per device is split over this process's devices
    (``_sharding``); the returned arrays are then sharded along the batch.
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
    for name in ("delay", "actuator_lag", "rate_limit"):
        if continuous and getattr(scenarios, name) is not None:
            raise ValueError(f"{name} needs sampled control (continuous=False)")
    lag = _concrete(scenarios.actuator_lag) if scenarios.actuator_lag is not None else None
    if lag is not None and np.any((lag > 0) & (lag < cfg.dt)):
        raise ValueError(f"actuator_lag must be 0 (none) or >= dt = {cfg.dt} s (the RK4 step), got {lag.tolist()}")
    ndim = np.ndim(scenarios.q0)
    if ndim not in (1, 2):
        raise ValueError(f"scenario q0 must have shape (5,) or (B, 5), got {np.shape(scenarios.q0)}")
    batch = np.shape(scenarios.q0)[0] if ndim == 2 else 1
    n_shards = _sharding.shard_count(batch) if ndim == 2 else 1
    if max_delay is not None and (isinstance(max_delay, bool) or not isinstance(max_delay, (int, np.integer))
                                  or max_delay < 0):
        raise ValueError(f"max_delay must be a whole number of control periods >= 0, got {max_delay!r}")
    feats = features_of(scenarios, -(-batch // n_shards), max_delay)
    # one concrete scenario on the CPU: its own compile options (SINGLE_CPU_OPTIONS); under a transform
    # (jax.grad, jax.jit, jax.vmap of simulate) the inputs are tracers, and compile options are only
    # allowed on a top-level jit, so such a call takes the batch path's jit
    single = (ndim == 1 and jax.default_backend() == "cpu"
              and not any(isinstance(x, jax.core.Tracer) for x in jax.tree.leaves((controller, scenarios))))
    traj = _stored.call(_rollout_single_cpu if single else _rollout_jit, "rollout_single" if single else "rollout",
                        (_cast(controller, dtype), _cast(scenarios, dtype)), (cfg, ndim == 2, feats, n_shards))
    # exact sample times (float64 on the host), e.g. whole seconds are exact
    interval = cfg.n_per_record * cfg.period
    return traj.replace(t=np.round(np.arange(cfg.n_records + 1) * interval, 12))
