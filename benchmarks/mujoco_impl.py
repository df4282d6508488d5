"""MuJoCo peer: an MJCF model of the same crane, its check, and closed/open-loop rollouts.

Model tree (world z up; the jib frame's x axis is e_r, y is e_t):

    jib      hinge about z (theta_s), carries the jib inertia J about z
    trolley  slide along the jib x axis (x), mass m_t (point mass)
    swing1   hinge about -y of the jib frame (theta_1)
    swing2   hinge about the x axis of swing1's frame, i.e. the rotated radial axis (theta_2)
    cargo    slide along -z of swing2's frame (l, pointing down the cable), mass m_c

so the cable direction is R_y(-theta_1) R_x(theta_2) (0, 0, -1) = (s1 c2, s2, -c1 c2), the
formula of docs/model.md §1 (#coordinates); ``cargo_position_error`` checks it numerically.  MuJoCo rejects
bodies with zero mass or inertia, so: the jib's mass sits on the slew axis (no effect); the
trolley gets a z inertia c that is taken off J (exact, it only turns about z); swing1 and
swing2 carry EPS_MASS at the trolley point, taken off m_t (exact), and EPS_INERTIA (not
compensated, ~1e-11 relative to m_c l^2); the cargo carries EPS_INERTIA.  No damping,
armature, friction, contacts or limits; RK4 with a 1 ms step; MuJoCo is float64 only.

qpos order is (theta_s, x, theta_1, theta_2, l) (depth-first); ``Q_FROM_QPOS`` /
``QPOS_FROM_Q`` permute to and from q = (theta_s, x, l, theta_1, theta_2).
"""

from __future__ import annotations

import numpy as np

from . import controller as ctl
from .scenario import DT, PARAMS, SUBSTEPS, TS, Params, exp1_batch, n_periods

try:
    import mujoco
    from mujoco import rollout as mj_rollout
    IMPORT_ERROR = None
except Exception as exc:  # pragma: no cover - depends on the environment
    mujoco = None
    IMPORT_ERROR = f"{type(exc).__name__}: {exc}"

Q_FROM_QPOS = np.array([0, 1, 4, 2, 3])   # q = qpos[..., Q_FROM_QPOS]
QPOS_FROM_Q = np.array([0, 1, 3, 4, 2])   # qpos = q[..., QPOS_FROM_Q]
EPS_MASS = 1e-9          # kg, on each swing body (taken off the trolley mass)
EPS_INERTIA = 1e-12      # kg m^2, isotropic, on the swing bodies and the cargo
TROLLEY_IZZ = 1e-3       # kg m^2, taken off J
L_REF = 0.5              # m, cable length of the model's reference pose (qpos0)


def crane_xml(p: Params = PARAMS) -> str:
    """MJCF text of the crane with parameters p."""
    j = p.J - TROLLEY_IZZ
    ei = f"{EPS_INERTIA!r} {EPS_INERTIA!r} {EPS_INERTIA!r}"
    return f"""
<mujoco model="tower_crane">
  <compiler angle="radian" inertiafromgeom="false"/>
  <option timestep="{DT!r}" integrator="RK4" gravity="0 0 {-p.g!r}">
    <flag contact="disable"/>
  </option>
  <worldbody>
    <body name="jib">
      <joint name="slew" type="hinge" axis="0 0 1"/>
      <inertial pos="0 0 0" mass="1" diaginertia="{j / 2!r} {j / 2!r} {j!r}"/>
      <body name="trolley">
        <joint name="trolley" type="slide" axis="1 0 0"/>
        <inertial pos="0 0 0" mass="{p.m_t - 2 * EPS_MASS!r}"
                  diaginertia="{TROLLEY_IZZ / 2!r} {TROLLEY_IZZ / 2!r} {TROLLEY_IZZ!r}"/>
        <body name="swing1">
          <joint name="theta1" type="hinge" axis="0 -1 0"/>
          <inertial pos="0 0 0" mass="{EPS_MASS!r}" diaginertia="{ei}"/>
          <body name="swing2">
            <joint name="theta2" type="hinge" axis="1 0 0"/>
            <inertial pos="0 0 0" mass="{EPS_MASS!r}" diaginertia="{ei}"/>
            <body name="cargo" pos="0 0 {-L_REF!r}">
              <joint name="hoist" type="slide" axis="0 0 -1" ref="{L_REF!r}"/>
              <inertial pos="0 0 0" mass="{p.m_c!r}" diaginertia="{ei}"/>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="tau_s" joint="slew"/>
    <motor name="F_x" joint="trolley"/>
    <motor name="F_l" joint="hoist"/>
  </actuator>
</mujoco>"""


def load_model(p: Params = PARAMS):
    """Compiled ``mujoco.MjModel``; raises RuntimeError if MuJoCo is not importable."""
    if mujoco is None:
        raise RuntimeError(f"mujoco not importable: {IMPORT_ERROR}")
    return mujoco.MjModel.from_xml_string(crane_xml(p))


def cargo_position_error(n: int = 200, seed: int = 0) -> float:
    """Max |MuJoCo cargo position - docs/model.md §1 formula| [m] over n random configurations."""
    m = load_model()
    d = mujoco.MjData(m)
    rng = np.random.default_rng(seed)
    cargo = m.body("cargo").id
    worst = 0.0
    for _ in range(n):
        s, x, l, t1, t2 = q = rng.uniform([-3, -1, 0.05, -1.4, -1.4], [3, 1, 1.5, 1.4, 1.4])
        d.qpos[:] = q[QPOS_FROM_Q]
        mujoco.mj_kinematics(m, d)
        e_r, e_t = np.array([np.cos(s), np.sin(s), 0]), np.array([-np.sin(s), np.cos(s), 0])
        want = ((x + l * np.sin(t1) * np.cos(t2)) * e_r + l * np.sin(t2) * e_t
                + np.array([0, 0, -l * np.cos(t1) * np.cos(t2)]))
        worst = max(worst, float(np.abs(d.xpos[cargo] - want).max()))
    return worst


def check_inputs(n_steps: int) -> np.ndarray:
    """Smooth open-loop inputs U (n_steps, 5), held over each 1 ms step: sinusoidal tau_s
    [N m] and F_x [N], F_l = -m_c g + a sinusoid [N]."""
    t = np.arange(n_steps) * DT
    u = np.zeros((n_steps, 5))
    u[:, 0] = 8.0 * np.sin(2 * np.pi * 0.5 * t)
    u[:, 1] = 5.0 * np.sin(2 * np.pi * 0.7 * t + 0.3)
    u[:, 2] = -PARAMS.m_c * PARAMS.g + 1.0 * np.sin(2 * np.pi * 1.1 * t)
    return u


CHECK_Q0 = np.array([0.1, 0.3, 0.5, 0.05, -0.03])   # start of the open-loop check, at rest


def open_loop_q(u: np.ndarray, q0=CHECK_Q0) -> np.ndarray:
    """MuJoCo open-loop trajectory q (N, 5) after each step, from q0 at rest."""
    m = load_model()
    d = mujoco.MjData(m)
    d.qpos[:] = np.asarray(q0)[QPOS_FROM_Q]
    out = np.empty((len(u), 5))
    for k, uk in enumerate(u):
        d.ctrl[:] = uk[:3]
        mujoco.mj_step(m, d)
        out[k] = d.qpos[Q_FROM_QPOS]
    return out


def agreement_vs_lagrangian(duration_s: float = 2.0) -> float:
    """Max abs difference (over steps and the 5 coordinates) between MuJoCo and the float64
    RK4 integration of the autodiff Lagrangian (``reference_jax.open_loop``)."""
    import jax
    import jax.numpy as jnp

    from . import reference_jax

    u = check_inputs(int(round(duration_s / DT)))
    with jax.enable_x64(True):
        q0 = jnp.asarray(CHECK_Q0, jnp.float64)
        q_ref, _ = jax.jit(reference_jax.open_loop)(q0, jnp.zeros_like(q0), jnp.asarray(u))
        q_ref = np.asarray(q_ref)
    return float(np.abs(open_loop_q(u) - q_ref).max())


def _initial_states(m, q0: np.ndarray) -> np.ndarray:
    """Full-physics MuJoCo states (B, nstate) for configurations q0 (B, 5) at rest."""
    d = mujoco.MjData(m)
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    out = np.empty((len(q0), mujoco.mj_stateSize(m, spec)))
    for b, q in enumerate(q0):
        mujoco.mj_resetData(m, d)
        d.qpos[:] = q[QPOS_FROM_Q]
        mujoco.mj_getState(m, d, out[b], spec)
    return out


def _qpos_slice(m):
    """Slice of qpos inside a full-physics state vector (after the time entry)."""
    return slice(1, 1 + m.nq)


def _rollout_setup(batch: int, nstep: int, nthread: int):
    """What a ``mujoco.rollout`` of Exp. 1's start over ``nstep`` steps needs:
    (model, q0, target, initial states, state and sensor buffers, runner, per-thread
    data, per-scenario models, the qpos slice)."""
    m = load_model()
    q0, _, target = exp1_batch(batch, np.float64)
    init = _initial_states(m, q0)
    state = np.empty((batch, nstep, init.shape[1]))
    sens = np.empty((batch, nstep, 0))
    runner = mj_rollout.Rollout(nthread=nthread)
    datas = [mujoco.MjData(m) for _ in range(max(1, nthread))]
    return m, q0, target, init, state, sens, runner, datas, [m] * batch, _qpos_slice(m)


def make_openloop_rollout(batch: int, duration_s: float, nthread: int = 2):
    """(fn, args): ``mujoco.rollout`` of Exp. 1's start under the *open-loop* test inputs.

    Not a closed loop: the controls (B, N, 3) are given in advance, so this is MuJoCo's
    best case (all stepping in C, ``nthread`` threads).  fn returns final q (B, 5).
    """
    n = n_periods(duration_s) * SUBSTEPS
    m, q0, _, init, state, sens, runner, datas, models, qs = _rollout_setup(batch, n, nthread)
    ctrl = np.ascontiguousarray(np.broadcast_to(check_inputs(n)[None, :, :3], (batch, n, 3)))

    def fn():
        runner.rollout(models, datas, init, ctrl, nstep=n, state=state, sensordata=sens,
                       skip_checks=True)
        return state[:, -1, qs][:, Q_FROM_QPOS]

    return fn, ()


def make_stepping_rollout(batch: int, duration_s: float):
    """(fn, args): closed loop, scenarios one after another, each with ``mj_step`` (5 steps
    per period) and the controller computed in Python/NumPy every 5 ms.  fn returns final q."""
    m = load_model()
    q0, _, target = exp1_batch(batch, np.float64)
    n = n_periods(duration_s)
    datas = [mujoco.MjData(m) for _ in range(batch)]

    def fn():
        out = np.empty((batch, 5))
        for b, d in enumerate(datas):
            mujoco.mj_resetData(m, d)
            d.qpos[:] = q0[b][QPOS_FROM_Q]
            c = ctl.initial_ctrl_state(np, q0[b])
            for _ in range(n):
                q_act = d.qpos[Q_FROM_QPOS][:3]
                d.ctrl[:] = ctl.control_law(np, q_act, target[b], q0[b, 2], c)[:3]
                c = ctl.ctrl_zoh(np, c, q_act, target[b], TS)
                mujoco.mj_step(m, d, SUBSTEPS)
            out[b] = d.qpos[Q_FROM_QPOS]
        return out

    return fn, ()


def make_threaded_rollout(batch: int, duration_s: float, nthread: int = 2):
    """(fn, args): closed loop over the whole batch, one ``mujoco.rollout`` call of 5 steps
    per control period (``nthread`` threads) and the controller vectorised in NumPy."""
    n = n_periods(duration_s)
    m, q0, target, init, state, sens, runner, datas, models, qs = _rollout_setup(batch, SUBSTEPS, nthread)
    ctrl = np.empty((batch, SUBSTEPS, 3))

    def fn():
        cur = init.copy()
        c = ctl.initial_ctrl_state(np, q0)
        for _ in range(n):
            q_act = cur[:, qs][:, Q_FROM_QPOS][:, :3]
            ctrl[:] = ctl.control_law(np, q_act, target, q0[:, 2], c)[:, None, :3]
            c = ctl.ctrl_zoh(np, c, q_act, target, TS)
            runner.rollout(models, datas, cur, ctrl, nstep=SUBSTEPS, state=state,
                           sensordata=sens, skip_checks=True)
            cur = np.ascontiguousarray(state[:, -1])
        return cur[:, qs][:, Q_FROM_QPOS]

    return fn, ()
