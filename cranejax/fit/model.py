"""The fit's model: windows of a log replayed open loop, residuals, Jacobian, Levenberg–Marquardt, covariance.

A *window* is a stretch of one log (``Window`` arrays, stacked over all
windows of all logs): its start velocity is a free parameter (initialised by
central differences of the logged positions), and so is its start position
(``free_start``, the default; initialised at the logged row, whose
measurement enters the residual), and the plant is integrated open loop through the logged
inputs, each held from its row to the next (zero-order hold), with
``plant_steps_rows`` (the simulator's own step: RK4, or the IMEX step when
the plant has friction, whose derivative is the implicit function theorem's).
The residual of a window is (simulated − measured) positions at its samples,
each coordinate divided by its sensor scale σ_i (``residual_scale``).

Parameters (``Problem``):

- the *global* ones, shared by the windows: any of m_t, J, m_c (shared, or
  one per log) and the friction coefficients f1, f2, f3 of each axis, as an
  unconstrained vector z_g mapped to bounded positive values by the tuning
  package's constraint layer (``tuning.constraints.ParamSpace``, transform
  "exp": bounded entries are log-sigmoid onto [lo, hi]);
- the *window* ones (``n_l`` per window): the start velocity of each window,
  dq0 = dq_fd + s·z_v[:5], s the per-coordinate velocity scale, and with
  ``free_start`` its start position q0 = q0_log + σ·z_v[5:] (σ the sensor
  scale).  The logged start q0_log is a noisy sample like any other: held
  at it, its error offsets every sample of the window alike (the Gauss–Newton
  SEs then assume independent residuals that are not); freed, it is pinned
  by its own measurement through 5 more residuals per window,
  (q0 − q0_log)/σ = z_v[5:], after the window's samples.  The row a window
  starts at is also the previous window's last sample, so that one row in
  each window's n counts twice (1 % at 0.5 s windows of 5 ms rows).

Jacobian.  The window parameters act on their own window only, so the Jacobian is
block sparse: per window an (n_r × n_g) block for the globals and an
(n_r × n_l) block for its own.  ``residuals`` is a ``jax.custom_jvp``
whose rule computes those blocks with one forward-mode pass per window
(n_g + n_l tangents, windows mapped with ``vmap``) and applies them; the
solver's dense Jacobian (``jax.linearize`` then one product per column) then
costs one such pass, not one per column.

Solver: ``optimistix.least_squares`` with Levenberg–Marquardt assembled from
optimistix's parts (``_nielsen_lm``: its Gauss–Newton loop and damped
Newton descent, Nielsen's damping update, a near-Gauss–Newton first step,
a stop at round-off): maintained, JAX-native (it runs jitted on our residual
and takes its Jacobian through ``jax.linearize``, so it uses the block rule
above), and Levenberg–Marquardt's damping copes with the weakly identified
directions that friction fits have.  Its damped steps are solved by ``lineax.LSMR``
(Jacobian products only: the columns grow with the windows, and a dense QR
of the whole Jacobian cost minutes per step at 160 windows), on variables
scaled to unit Jacobian column norms at the start.  The block pass runs on
the host through ``jax.pure_callback`` (compiled once, also used for the
covariance and the validation), so the solver's program stays small.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import jax
import jax.numpy as jnp
import numpy as np

from ..plant.params import CraneParams, Friction
from ..sim.integrate import plant_steps_rows

#: Levenberg–Marquardt's first step size 1/λ (unit-scaled columns): nearly a Gauss–Newton step (``_nielsen_lm``).
INITIAL_STEP_SIZE = 1e4
#: Refused steps in a row (λ × 4 each) after which the solve stops: no decrease with a step 4²⁰ ≈ 1e12 times
#: shorter than the last accepted one's (``_nielsen_lm``; far from the optimum 9 in a row were seen).
STALL_REFUSALS = 20
#: A step whose cost change and predicted change are both below this fraction of the cost is taken (round-off).
ROUND_OFF = 1e-12
#: A step changes each global's distance to either of its bounds (θ − lo, hi − θ) by at most this factor: the whole
#: step is shortened to fit (``CappedDescent``).  It does not stop a weak parameter from being pulled to its bound
#: over several steps (``PINNED`` and the release do that), but it keeps one far step from throwing the masses and
#: friction into a distant basin: on the worked example the solve with release took 109 steps (287 s) to cost
#: 36027 with it, and without it was still at 3.9e6 after 114 steps (J at its lower bound, trolley f3 at its upper).
STEP_FACTOR = 10.0
#: Distances to a bound below this fraction of the start's count as that fraction in the step bound: a global already
#: that close is left to the release (``PINNED``), and one sitting at its bound (θ − lo = 0 in floating point) does
#: not freeze every step (measured: without it the full example's solve stalled after 26 steps, with J at a bound).
CAP_FLOOR = 1e-6
#: After the solve, a global whose distance to a bound has shrunk below this fraction of its start's is *pinned*:
#: it is released (set back to its start) and the problem refitted; the refit is kept only if the cost drops.
#: Why: from a far start the first steps pull weak parameters (the worked example's slew and trolley f3) to their
#: 1e-9 floor while the masses are still wrong, and there the log-sigmoid map's slope dθ/dz ≈ θ vanishes, so no
#: later step brings them back; once the rest has converged, a restart of those alone finds their value.
PINNED = 1e-2
#: At most this many release-and-refit rounds.
RELEASE_ROUNDS = 2
#: The residual given to a window whose simulation went non-finite.
DIVERGED = 1e6
#: Names of the global parameters a fit may free (per axis friction: ``AXIS_fK``).
AXES = ("slew", "trolley", "hoist")
MECHANICS = ("m_t", "J", "m_c")
FRICTION_NAMES = tuple(f"{a}_f{k}" for a in AXES for k in (1, 2, 3))
NAMES = MECHANICS + FRICTION_NAMES
#: Units of each parameter (for tables).
UNITS = {"m_t": "kg", "J": "kg·m²", "m_c": "kg",
         **{f"{a}_f1": ("N·m" if a == "slew" else "N") for a in AXES},
         **{f"{a}_f2": ("s/rad" if a == "slew" else "s/m") for a in AXES},
         **{f"{a}_f3": ("N·m·s²/rad²" if a == "slew" else "N·s²/m²") for a in AXES}}


@dataclasses.dataclass(frozen=True)
class Windows:
    """Windows of all logs, stacked (NumPy float64).

    q0: (W, 5) logged start positions; dq_fd: (W, 5) finite-difference start
    velocities; u: (W, n, 3) the input held over each sample interval;
    y: (W, n, 5) logged positions at the n samples after the start;
    log: (W,) index of the window's log; start_row: (W,) its first row in that log.
    """

    q0: np.ndarray
    dq_fd: np.ndarray
    u: np.ndarray
    y: np.ndarray
    log: np.ndarray
    start_row: np.ndarray

    @property
    def count(self) -> int:
        return int(self.q0.shape[0])


def fd_velocity(q, dt_sample, i, half=2):
    """Central-difference velocity of the positions ``q`` (T, 5) at row ``i``
    over ±``half`` rows (one-sided at the ends)."""
    a, b = max(i - half, 0), min(i + half, len(q) - 1)
    return (q[b] - q[a]) / ((b - a) * dt_sample)


def make_windows(logs, window_rows: int) -> Windows:
    """Split each log (``t``: (T,), ``q``: (T, 5), ``u``: (T, 3)) into
    consecutive windows of ``window_rows`` sample intervals (a trailing
    remainder shorter than a window is dropped)."""
    q0, dq, us, ys, which, starts = [], [], [], [], [], []
    for k, log in enumerate(logs):
        t, q, u = log["t"], log["q"], log["u"]
        h = float(t[1] - t[0])
        n_win = (len(t) - 1) // window_rows
        for w in range(n_win):
            s = w * window_rows
            q0.append(q[s])
            dq.append(fd_velocity(q, h, s))
            us.append(u[s:s + window_rows])
            ys.append(q[s + 1:s + window_rows + 1])
            which.append(k)
            starts.append(s)
    return Windows(*(np.asarray(a, dtype=float) for a in (q0, dq, us, ys)), np.asarray(which, int),
                   np.asarray(starts, int))


class _Box:
    """The constraint layer's view of the fit's global parameters: one
    positive leaf ``theta`` (``tuning.constraints`` reads ``PARAMS``)."""

    PARAMS = {"theta": "positive"}

    def __init__(self, theta):
        self.theta = theta

    def replace(self, **kw):
        return _Box(kw.get("theta", self.theta))


@dataclasses.dataclass
class Spec:
    """One free global parameter: ``name`` (``NAMES``), ``log`` (None: shared;
    else the log index of a per-log m_c), start, lo, hi (physical units)."""

    name: str
    start: float
    lo: float
    hi: float
    log: int | None = None

    @property
    def label(self) -> str:
        return self.name if self.log is None else f"{self.name}[{self.log}]"


def bounds(specs) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi), float (len(specs),): the specs' bounds in their own units (hi may be inf)."""
    return np.array([s.lo for s in specs], float), np.array([s.hi for s in specs], float)


def slot(spec: Spec):
    """Where a free global goes in the arrays of ``Problem.consts``: (key, index) with key "mech" (index of m_t
    or J in [m_t, J, g, l_min, l_max]), "m_c" (the log's entry, or every log's for a shared m_c) or "f0" ((k, axis)
    of the (3, 3) friction table [f1, f2, f3] × [slew, trolley, hoist]).  ``Problem.plant_of`` (traced values) and
    ``Problem.hold`` (NumPy) both place values through it."""
    if spec.name in ("m_t", "J"):
        return "mech", MECHANICS.index(spec.name)
    if spec.name == "m_c":
        return "m_c", (slice(None) if spec.log is None else spec.log)
    axis, k = spec.name.rsplit("_", 1)
    return "f0", (int(k[1:]) - 1, AXES.index(axis))


class Problem:
    """A fit problem: the base plant, the free globals, the windows, the
    sensor scales; builds the jitted residual and solves it.

    base: ``CraneParams`` (every value not freed); specs: list of ``Spec``;
    windows: ``Windows``; n_logs: number of logs; sub: plant steps per sample
    interval; h: the plant step, s; scale: (5,) σ of each coordinate;
    every: use every k-th sample of a window in the residual; free_start:
    estimate each window's start position too (module docstring).
    """

    def __init__(self, base: CraneParams, specs, windows: Windows, n_logs: int, sub: int, h: float, scale,
                 every: int = 1, vel_scale=None, free_start: bool = True):
        from tuning.constraints import ParamSpace

        self.base, self.specs, self.windows, self.n_logs = base, list(specs), windows, n_logs
        self.sub, self.h, self.every = int(sub), float(h), int(every)
        self.free_start = bool(free_start)
        #: window-local parameters per window: the start velocity (5), and with ``free_start`` the start position (5)
        self.n_l = 10 if self.free_start else 5
        self.scale = np.asarray(scale, float)
        self.vel_scale = np.asarray(vel_scale if vel_scale is not None else [0.05, 0.05, 0.05, 0.05, 0.05], float)
        self.n_g = len(self.specs)
        if self.n_g:
            start = np.array([s.start for s in self.specs])
            self.space = ParamSpace(base=_Box(start), transform="exp", floor=min(1e-9, *[s.lo for s in self.specs]) or 1e-9,
                                    lower={f"theta[{i}]": s.lo for i, s in enumerate(self.specs)},
                                    upper={f"theta[{i}]": s.hi for i, s in enumerate(self.specs)})
        else:
            self.space = None
        fr = base.friction
        self._f0 = (np.zeros((3, 3)) if fr is None else np.stack([np.asarray(fr.f1), np.asarray(fr.f2),
                                                                    np.asarray(fr.f3)]).astype(float))
        self._has_friction = fr is not None or any(s.name in FRICTION_NAMES for s in self.specs)
        self.evaluations = 0
        self.wmask = jnp.ones((windows.count,))
        self.gmask = jnp.ones((self.n_g,))
        self._consts = jax.tree.map(jnp.asarray, self.consts())
        self._build()

    # ------------------------------------------------------------ parameters
    def z_start(self) -> np.ndarray:
        return self.space.start() if self.n_g else np.zeros(0)

    def values(self, zg):
        """Physical values (n_g,) of the unconstrained globals ``zg``."""
        return self.space.to_controller(zg).theta if self.n_g else jnp.zeros(0)

    def z_of(self, values) -> np.ndarray:
        return self.space.from_controller(_Box(np.asarray(values, float))) if self.n_g else np.zeros(0)

    def restricted(self, wmask, gmask) -> "Problem":
        """The sub-problem of the windows ``wmask`` > 0 with only the globals
        ``gmask`` > 0 free (the held-out solves): the other globals are held
        at the values last given to ``hold`` (default: their starts).  Its
        Jacobian pass has (free globals + n_l) tangents over its own windows
        only, not (all globals + n_l) over every window with the rest masked."""
        keep_w = np.asarray(wmask) > 0
        keep_g = np.asarray(gmask) > 0
        w = self.windows
        sub = Windows(w.q0[keep_w], w.dq_fd[keep_w], w.u[keep_w], w.y[keep_w], w.log[keep_w], w.start_row[keep_w])
        out = type(self)(self.base, [s for s, k in zip(self.specs, keep_g) if k], sub, self.n_logs, self.sub, self.h,
                      self.scale, self.every, self.vel_scale, self.free_start)
        out._parent, out._keep_g = self, keep_g
        out.hold(np.asarray(self.values(jnp.asarray(self.z_start()))))
        return out

    def hold(self, parent_values):
        """Hold the globals that a ``restricted`` problem does not free at
        ``parent_values`` (the parent's physical globals, (parent n_g,))."""
        c = self._parent.consts()
        c["f0"] = np.array(c["f0"], float)  # a copy: consts() hands out the parent's own array
        for s, v, free in zip(self._parent.specs, np.asarray(parent_values, float), self._keep_g):
            if not free:
                key, index = slot(s)
                c[key][index] = v
        w = self.windows
        c.update(q0=w.q0, dqfd=w.dq_fd, u=w.u, y=w.y, log=w.log)
        self._consts = jax.tree.map(jnp.asarray, c)

    def consts(self) -> dict:
        """The arrays the compiled residual reads as arguments (not as
        constants, so that the same shapes reuse one compiled program)."""
        b, w = self.base, self.windows
        return {"q0": w.q0, "dqfd": w.dq_fd, "u": w.u, "y": w.y, "log": w.log,
                "mech": np.array([float(b.m_t), float(b.J), float(b.g), float(b.l_min), float(b.l_max)]),
                "m_c": np.full((self.n_logs,), float(b.m_c)), "f0": self._f0}

    def plant_of(self, vals, c, k):
        """The ``CraneParams`` of window ``k`` from the physical globals ``vals``."""
        arrays = {"mech": c["mech"], "m_c": c["m_c"], "f0": c["f0"]}
        for i, s in enumerate(self.specs):
            key, index = slot(s)
            arrays[key] = arrays[key].at[index].set(vals[i])
        m_t, J, g, l_min, l_max = (arrays["mech"][i] for i in range(5))
        m_c, f = arrays["m_c"], arrays["f0"]
        fric = Friction.__new__(Friction) if self._has_friction else None
        if fric is not None:
            object.__setattr__(fric, "f1", f[0])
            object.__setattr__(fric, "f2", f[1])
            object.__setattr__(fric, "f3", f[2])
        p = CraneParams.__new__(CraneParams)  # traced values: the constructor's checks are for users' numbers
        for name, v in (("m_c", m_c[c["log"][k]]), ("m_t", m_t), ("J", J), ("g", g), ("l_min", l_min),
                        ("l_max", l_max), ("friction", fric)):
            object.__setattr__(p, name, v)
        return p

    def plant_values(self, vals, log: int = 0) -> CraneParams:
        """The checked ``CraneParams`` of log ``log`` at the physical globals ``vals`` (NumPy)."""
        c = self.consts()
        c["log"] = np.array([log])
        p = self.plant_of(jnp.asarray(vals, jnp.float64), jax.tree.map(jnp.asarray, c), 0)
        fr = None if p.friction is None else Friction(*(np.asarray(getattr(p.friction, k), float) for k in ("f1", "f2", "f3")))
        return CraneParams(m_c=float(p.m_c), m_t=float(p.m_t), J=float(p.J), g=float(p.g), l_min=float(p.l_min),
                           l_max=float(p.l_max), friction=fr)

    # ------------------------------------------------------------ residuals
    def simulate(self, params, q0, dq0, u):
        """The positions (n, 5) at the n samples of one window: the plant
        ``params`` from (q0, dq0) through the inputs ``u`` (n, 3), each held
        over its sample interval (``sub`` plant steps of ``h``)."""
        h, sub = self.h, self.sub

        def body(carry, uk):
            q, dq = carry
            # adjoint=False: the frictionless step without its custom_vjp, so that
            # forward mode (the fit's Jacobians) differentiates it
            q, dq = plant_steps_rows(params, q, dq, tuple(uk[i] for i in range(3)), h, sub, adjoint=False)
            return (q, dq), jnp.stack(q)

        _, qs = jax.lax.scan(body, (tuple(q0[i] for i in range(5)), tuple(dq0[i] for i in range(5))), u)
        return qs

    def _build(self):
        every = self.every
        scale = jnp.asarray(self.scale)
        vs = jnp.asarray(self.vel_scale)
        win = self.windows

        def one_window(params, q0, dq0, u, y):
            qs = self.simulate(params, q0, dq0, u)
            return ((qs - y) / scale)[every - 1::every].ravel()

        def window(zg, zvw, q0, dqfd, u, y, k, c):
            p = self.plant_of(self.values(zg), c, k)
            if not self.free_start:
                return one_window(p, q0, dqfd + vs * zvw, u, y)
            # the start position q0 + σ·z_p is free; its own measurement q0 (the logged row) pins it with the
            # sensor's weight: residual (start − logged)/σ = z_p, after the window's samples
            return jnp.concatenate([one_window(p, q0 + scale * zvw[5:], dqfd + vs * zvw[:5], u, y), zvw[5:]])

        def raw(zg, zv, c):
            """Scaled residuals (W, n_r)."""
            return jax.vmap(lambda zvw, q0, dqfd, u, y, k: window(zg, zvw, q0, dqfd, u, y, k, c))(
                zv, c["q0"], c["dqfd"], c["u"], c["y"], jnp.arange(zv.shape[0]))

        def blocks(zg, zv, wmask, gmask, c):
            """(r (W, n_r), Jg (W, n_r, n_g), Jv (W, n_r, n_l)): one forward-mode
            pass per window with n_g + n_l tangents, the windows mapped;
            ``wmask`` (W,) weighs each window's residuals (0: left out),
            ``gmask`` (n_g,) each global's column (0: held fixed)."""
            def jac_w(zvw, q0, dqfd, u, y, k):
                return _value_and_jacfwd(lambda a, b: window(a, b, q0, dqfd, u, y, k, c), zg, zvw)

            r, jg, jv = jax.vmap(jac_w)(zv, c["q0"], c["dqfd"], c["u"], c["y"], jnp.arange(zv.shape[0]))
            m = wmask[:, None]
            return r * m, jg * m[..., None] * gmask, jv * m[..., None]

        # compiled ahead of time, once per argument shapes, and called as an executable: through
        # ``jax.jit``'s cache the solver's host callback (another thread, another trace context) missed the
        # start's entry and compiled the same program a second time (13 s idle, about 50 s loaded, on the
        # mid-size example)
        jitted, executables = jax.jit(blocks), {}

        def run_blocks(*a):
            key = tuple((np.shape(x), x.dtype if hasattr(x, "dtype") else np.result_type(x)) for x in jax.tree.leaves(a))
            if key not in executables:
                executables[key] = jitted.lower(*a).compile()
            return executables[key](*a)

        self.blocks = run_blocks
        self.blocks_compiled = executables
        self.forward = jax.jit(lambda zg, zv, wmask, c: raw(zg, zv, c) * wmask[:, None])  # no Jacobian (baselines)
        W, n_r, n_g = win.count, self.n_r, self.n_g
        shapes = (jax.ShapeDtypeStruct((W, n_r), jnp.float64), jax.ShapeDtypeStruct((W, n_r, n_g), jnp.float64),
                  jax.ShapeDtypeStruct((W, n_r, self.n_l), jnp.float64))

        def host_blocks(zg, zv):
            r, jg, jv = (np.array(a) for a in self.blocks(zg, zv, self.wmask, self.gmask, self._consts))
            self.evaluations += 1
            bad = ~np.all(np.isfinite(r), axis=1) | ~np.all(np.isfinite(jg), axis=(1, 2)) | ~np.all(np.isfinite(jv), axis=(1, 2))
            if bad.any():  # a window that diverged: a large residual, no slope, so that the step is refused
                r[bad], jg[bad], jv[bad] = DIVERGED, 0.0, 0.0
            return r, jg, jv

        def callback(zg, zv):
            return jax.pure_callback(host_blocks, shapes, zg, zv, vmap_method="sequential")

        @jax.custom_jvp
        def residuals(zg, zv):
            return callback(zg, zv)[0].ravel()

        @residuals.defjvp
        def residuals_jvp(primals, tangents):
            zg, zv = primals
            dzg, dzv = tangents
            r, jg, jv = callback(zg, zv)
            out = jnp.einsum("wrg,g->wr", jg, dzg) + jnp.einsum("wrv,wv->wr", jv, dzv)
            return r.ravel(), out.ravel()

        self.residuals = residuals
        # one object, the column scales as arguments: optimistix compiles its loop once per problem
        self._fn = lambda y, args: residuals(y[0] * args[0], y[1] * args[1])

    @property
    def n_sim(self) -> int:
        """Residuals per window from its simulated samples (the first ``n_sim`` of ``n_r``)."""
        return len(range(self.every - 1, self.windows.y.shape[1], self.every)) * 5

    @property
    def n_r(self) -> int:
        """Residuals per window: the samples' and, with ``free_start``, the 5 of its start measurement."""
        return self.n_sim + (5 if self.free_start else 0)

    def zv_start(self) -> np.ndarray:
        """(W, n_l) zeros: the window parameters' start (finite-difference velocities, logged positions)."""
        return np.zeros((self.windows.count, self.n_l))

    # ------------------------------------------------------------ solving
    def solve(self, zg0=None, zv0=None, max_steps: int = 60, rtol: float = 1e-8, atol: float = 1e-8,
              wmask=None, gmask=None, release: bool = False):
        """Levenberg–Marquardt on (z_g, z_v) from (zg0, zv0) (default: the
        start, finite-difference velocities).  ``wmask`` (W,): windows in the
        residual (default all); ``gmask`` (n_g,): globals free (default all);
        the others keep their start (their Jacobian columns are zero, so the
        damped step leaves them).  ``release``: after the solve, globals
        pinned at a bound (``pinned``) are set back to their start and the
        problem is solved again from there (``RELEASE_ROUNDS`` at most); a
        refit is kept only if it lowers the cost.  Returns (zg, zv, info);
        ``info["released"]`` lists each round (labels, cost before, cost
        after, kept)."""
        self.wmask = jnp.ones((self.windows.count,)) if wmask is None else jnp.asarray(wmask, jnp.float64)
        self.gmask = jnp.ones((self.n_g,)) if gmask is None else jnp.asarray(gmask, jnp.float64)
        zg0 = np.asarray(self.z_start() if zg0 is None else zg0, float)
        zg, zv, info = self._solve_once(zg0, zv0, max_steps, rtol, atol)
        info["released"] = []
        if not release or not self.n_g:
            return zg, zv, info
        cost = self.cost(zg, zv)
        for _ in range(RELEASE_ROUNDS):
            pin = self.pinned(zg, zg0)
            if not pin.any():
                break
            z_try = np.where(pin, zg0, zg)
            zg2, zv2, info2 = self._solve_once(z_try, zv, max_steps, rtol, atol)
            cost2 = self.cost(zg2, zv2)
            kept = bool(cost2 < cost * (1 - 1e-9))
            info["released"].append({"params": [s.label for s, p in zip(self.specs, pin) if p], "cost_before": cost,
                                     "cost_after": cost2, "steps": info2["steps"], "kept": kept})
            info["steps"] += info2["steps"]
            info["evaluations"] += info2["evaluations"]
            if not kept:
                break
            zg, zv, cost = zg2, zv2, cost2
            info["converged"], info["message"] = info2["converged"], info2["message"]
        return zg, zv, info

    def pinned(self, zg, zg0) -> np.ndarray:
        """(n_g,) bool: free globals whose distance to a bound at ``zg`` is
        below ``PINNED`` times their distance to it at ``zg0``."""
        th, th0 = (np.asarray(self.values(jnp.asarray(z, jnp.float64))) for z in (zg, zg0))
        lo, hi = bounds(self.specs)
        near_lo = (th - lo) < PINNED * (th0 - lo)
        with np.errstate(invalid="ignore"):
            near_hi = np.isfinite(hi) & ((hi - th) < PINNED * (hi - th0))
        return (near_lo | near_hi) & (np.asarray(self.gmask) > 0)

    def _solve_once(self, zg0, zv0, max_steps, rtol, atol):
        import lineax as lx
        import optimistix as optx

        zg0 = jnp.asarray(zg0, jnp.float64)
        zv0 = jnp.asarray(self.zv_start() if zv0 is None else zv0, jnp.float64)
        # columns scaled to unit norm at the start (a diagonal preconditioner): the damped
        # least-squares steps are solved by LSMR on the block Jacobian, never a dense QR of it
        _, jg, jv = (np.asarray(x) for x in self.blocks(zg0, zv0, self.wmask, self.gmask, self._consts))
        dg = np.sqrt(np.sum(jg * jg, axis=(0, 1)))
        dv = np.sqrt(np.sum(jv * jv, axis=1))
        dg = np.where(dg > 0, 1.0 / np.where(dg > 0, dg, 1.0), 1.0)
        dv = np.where(dv > 0, 1.0 / np.where(dv > 0, dv, 1.0), 1.0)
        cap = None
        if self.n_g:
            lo, hi = bounds(self.specs)
            th0 = np.asarray(self.values(zg0))
            with np.errstate(invalid="ignore"):
                floor = CAP_FLOOR * np.stack([th0 - lo, np.where(np.isfinite(hi), hi - th0, 1.0)])
            cap = (self.values, jnp.asarray(dg), jnp.asarray(lo), jnp.asarray(hi), jnp.asarray(floor), STEP_FACTOR)
        solver = _nielsen_lm(rtol, atol, lx.LSMR(rtol=1e-12, atol=1e-12, max_steps=20_000), cap=cap)
        before = self.evaluations
        args = (jnp.asarray(dg), jnp.asarray(dv))
        sol = optx.least_squares(self._fn, solver, (zg0 / args[0], zv0 / args[1]), args=args, max_steps=max_steps,
                                 throw=False)
        zg, zv = sol.value[0] * args[0], sol.value[1] * args[1]
        ok = bool(sol.result == optx.RESULTS.successful)
        stalled = ok and int(sol.state.num_steps_since_acceptance) >= STALL_REFUSALS
        info = {"steps": int(sol.stats["num_steps"]), "evaluations": self.evaluations - before, "converged": ok,
                "message": (f"stopped after {STALL_REFUSALS} refused steps in a row (no decrease left)" if stalled
                            else "" if ok else str(sol.result).split(">")[0].split("<")[-1])}
        return np.asarray(zg), np.asarray(zv), info

    def residual_array(self, zg, zv) -> np.ndarray:
        """Scaled residuals (W, n_r) (through the compiled Jacobian pass, so
        that nothing else is compiled)."""
        return np.asarray(self.blocks(jnp.asarray(zg, jnp.float64), jnp.asarray(zv, jnp.float64), self.wmask,
                                      self.gmask, self._consts)[0])

    def cost(self, zg, zv) -> float:
        """½ Σ r² (the solver's objective)."""
        r = self.residual_array(zg, zv)
        return 0.5 * float(np.sum(r * r))


def _nielsen_lm(rtol: float, atol: float, linear_solver, verbose=False, cap=None):
    """optimistix's Levenberg–Marquardt (``AbstractGaussNewton`` with its
    ``DampedNewtonDescent``, λ = 1/step size) with Nielsen's damping update
    instead of ``ClassicalTrustRegion``'s defaults.

    Why: ``optimistix.LevenbergMarquardt`` takes ``ClassicalTrustRegion()``,
    which grows the step size only when the gain ratio ρ (actual over
    predicted reduction) exceeds 0.99.  On the fit's problem ρ sits in
    0.1–0.9 for many steps while the friction and mass columns are far from
    their linear regime, so λ stayed at 256 (unit-scaled columns) for 60 of
    100 steps, each cutting the cost by 2 %, and the solve ran out of steps
    (measured on the suite's problem).  Nielsen's rule (H. B. Nielsen,
    "Damping parameter in Marquardt's method", IMM-REP-1999-05) accepts a step
    with ρ > 1e-4 and scales λ by max(1/3, 1 − (2ρ − 1)³): λ/3 at ρ ≈ 1,
    unchanged at ρ = ½, larger below; a refused step multiplies λ by 4.

    ``cap`` = (values, dg, lo, hi, floor, factor): the damped step is
    shortened (``CappedDescent``) so that no global's distance to a bound
    changes by more than ``factor``; ``values`` maps the unscaled globals
    z_g = y[0]·dg to physical values with bounds ``lo``, ``hi``; ``floor``
    (2, n_g): the least distance counted (to lo, to hi).  None: no cap."""
    import optimistix as optx

    trust_region, lm, capped = _lm_classes()
    descent = optx.DampedNewtonDescent(linear_solver=linear_solver)
    if cap is not None:
        values, dg, lo, hi, floor, factor = cap
        descent = capped(inner=descent, values=values, dg=dg, lo=lo, hi=hi, floor=floor, log_factor=math.log(factor))
    return lm(rtol=rtol, atol=atol, norm=optx.max_norm, descent=descent,
              search=trust_region(high_cutoff=0.99, low_cutoff=1e-4, high_constant=3.0, low_constant=0.25),
              verbose=verbose if callable(verbose) else _quiet)


def _quiet(**_):
    """optimistix's ``verbose`` callback that prints nothing (one function, so the solver compares equal)."""


@functools.cache
def _lm_classes():
    """(trust region, solver, capped descent) classes of ``_nielsen_lm``, made once: optimistix
    compiles its loop once per solver type and problem, so classes made per
    solve would compile it again for every solve (the fit's and both
    held-out ones)."""
    import equinox as eqx
    import optimistix as optx

    class NielsenTrustRegion(optx.ClassicalTrustRegion):
        initial: float = INITIAL_STEP_SIZE

        def init(self, y, f_info_struct):
            state = super().init(y, f_info_struct)
            return type(state)(step_size=jnp.asarray(self.initial, jnp.result_type(float)))

        def step(self, first_step, y, y_eval, f_info, f_eval_info, state):
            y_diff = jax.tree.map(lambda a, b: a - b, y_eval, y)
            pred = self.predict_reduction(y_diff, f_info)  # negative for a descent step
            actual = f_eval_info.as_min() - f_info.as_min()
            rho = jnp.where(pred < 0, actual / jnp.where(pred < 0, pred, -1.0), -1.0)
            # at the optimum the cost changes by round-off only: such a step is not worse, take it (and shrink
            # λ), so that the Cauchy test, which optimistix makes on accepted steps only, can stop the solve
            level = ROUND_OFF * jnp.abs(f_info.as_min())
            flat = (jnp.abs(actual) <= level) & (jnp.abs(pred) <= level)
            rho = jnp.where(flat, 1.0, rho)
            accept = (rho > self.low_cutoff) | first_step
            grow = 1.0 / jnp.maximum(1.0 / 3.0, 1.0 - (2.0 * jnp.clip(rho, 0.0, 1.0) - 1.0) ** 3)
            mul = jnp.where(first_step, 1.0, jnp.where(accept, grow, self.low_constant))
            new = mul * state.step_size
            return new, accept, optx.RESULTS.successful, type(state)(step_size=new)

    class LM(optx.AbstractGaussNewton):
        rtol: float
        atol: float
        norm: object
        descent: object
        search: object
        verbose: object

        def terminate(self, fn, y, args, options, state, tags):
            # optimistix tests convergence on accepted steps only; at the optimum every step is refused (the
            # cost changes by round-off), λ grows and the loop would run to max_steps: stop after STALL_REFUSALS
            done, result = super().terminate(fn, y, args, options, state, tags)
            return done | (state.num_steps_since_acceptance >= STALL_REFUSALS), result

    class _CappedState(eqx.Module):
        inner: object
        y: object

    class CappedDescent(optx.AbstractDescent):
        """A damped Newton step shortened along its own direction so that each
        global's log-distance to its bounds, log(θ − lo) and log(hi − θ),
        changes by at most ``log_factor`` (bisection on the step length; the
        window velocities are not bounded and do not count), distances below
        ``floor`` counting as ``floor``.  A shortened
        damped step is still a descent step of the damped model (the model is
        convex along the segment from 0 to the full step), so the trust
        region's gain ratio stays meaningful."""

        inner: object
        values: object = eqx.field(static=True)
        dg: object
        lo: object
        hi: object
        floor: object
        log_factor: float = eqx.field(static=True)

        def init(self, y, f_info_struct):
            return _CappedState(self.inner.init(y, f_info_struct), y)

        def query(self, y, f_info, state):
            return _CappedState(self.inner.query(y, f_info, state.inner), y)

        def step(self, step_size, state):
            y_diff, result = self.inner.step(step_size, state.inner)
            zg, dz = state.y[0] * self.dg, y_diff[0] * self.dg
            lo, hi = self.lo, self.hi
            finite = jnp.isfinite(hi)
            hi_ = jnp.where(finite, hi, 1.0)

            def dist(th):
                a = jnp.log(jnp.maximum(th - lo, jnp.maximum(self.floor[0], 1e-300)))
                b = jnp.where(finite, jnp.log(jnp.maximum(hi_ - th, jnp.maximum(self.floor[1], 1e-300))), 0.0)
                return a, b

            a0, b0 = dist(self.values(zg))

            def excess(t):
                a, b = dist(self.values(zg + t * dz))
                return jnp.maximum(jnp.max(jnp.abs(a - a0), initial=0.0), jnp.max(jnp.abs(b - b0), initial=0.0))

            def bisect(_, ab):
                lo_t, hi_t = ab
                mid = 0.5 * (lo_t + hi_t)
                ok = excess(mid) <= self.log_factor
                return jnp.where(ok, mid, lo_t), jnp.where(ok, hi_t, mid)

            full_ok = excess(1.0) <= self.log_factor
            t = jnp.where(full_ok, 1.0, jax.lax.fori_loop(0, 40, bisect, (jnp.zeros(()), jnp.ones(())))[0])
            return jax.tree.map(lambda d: t * d, y_diff), result

    return NielsenTrustRegion, LM, CappedDescent


def _value_and_jacfwd(f, a, b):
    """(f(a, b), ∂f/∂a, ∂f/∂b) by forward mode (one pass with len(a)+len(b) tangents)."""
    na, nb = a.shape[0], b.shape[0]
    basis = jnp.eye(na + nb, dtype=jnp.result_type(a, b))

    def push(e):
        return jax.jvp(f, (a, b), (e[:na], e[na:]))

    r, jt = jax.vmap(push, out_axes=(None, 0))(basis)
    return r, jt[:na].T, jt[na:].T


def covariance(problem: Problem, zg, zv, robust: bool = False):
    """Gauss–Newton covariance of the physical globals: σ² (JᵀJ)⁻¹ with
    σ² = Σr²/(N − p), the window parameters (velocities, starts) eliminated (Schur complement).
    Returns (values (n_g,), cov (n_g, n_g), sigma2, weak) where ``weak`` is
    the list of (eigenvalue ratio, direction) of near-singular directions.

    ``robust``: also return (5th item) the window-clustered sandwich
    covariance A⁻¹ (Σ_w s_w s_wᵀ) A⁻¹ · W/(W − 1), A the Schur complement
    above and s_w = Ĝ_wᵀ r_w the score of window w (Ĝ_w its globals' block
    with its own parameters projected out).  It does not assume the residuals
    independent inside a window: a window held at its *logged* start
    position (``free_start=False``) has that position's noise offset all of
    its samples alike."""
    vals = np.asarray(problem.values(jnp.asarray(zg)))
    r, jg, jv = (np.asarray(a) for a in problem.blocks(jnp.asarray(zg), jnp.asarray(zv), problem.wmask,
                                                      problem.gmask, problem._consts))
    keep_w = np.asarray(problem.wmask) > 0
    keep_g = np.asarray(problem.gmask) > 0
    r, jg, jv = r[keep_w], jg[keep_w][:, :, keep_g], jv[keep_w]
    n_r = r.size
    p = int(keep_g.sum()) + jv.shape[0] * jv.shape[2]
    sigma2 = float(np.sum(r * r) / max(n_r - p, 1))
    # dz -> physical: J_phys = J_z / (dθ/dz)
    dtheta = np.asarray(jax.jacfwd(problem.values)(jnp.asarray(zg))).diagonal()[keep_g] if problem.n_g else np.zeros(0)
    dtheta = np.where(np.abs(dtheta) > 0, dtheta, np.nan)
    jgp = jg / dtheta[None, None, :]
    jgp = np.nan_to_num(jgp, nan=0.0, posinf=0.0, neginf=0.0)
    # Schur complement of the window blocks: A = Σ_w Jg_wᵀ (I − Jv_w (Jv_wᵀJv_w)⁻¹ Jv_wᵀ) Jg_w
    vals = vals[keep_g]
    A = np.zeros((jgp.shape[2], jgp.shape[2]))
    B = np.zeros_like(A)
    for w in range(jv.shape[0]):
        V, G = jv[w], jgp[w]
        VtV = V.T @ V
        proj = G - V @ np.linalg.lstsq(VtV, V.T @ G, rcond=None)[0]
        A += G.T @ proj
        score = proj.T @ r[w]
        B += np.outer(score, score)
    d = np.sqrt(np.maximum(np.diag(A), 1e-300))
    An = A / np.outer(d, d)
    ev, evec = np.linalg.eigh(An)
    weak = [(float(ev[i] / ev[-1]), evec[:, i]) for i in range(len(ev)) if ev[i] < 1e-8 * ev[-1]]
    Ainv = np.linalg.pinv(A, rcond=1e-14)
    cov = sigma2 * Ainv
    if robust:
        n_w = jv.shape[0]
        return vals, cov, sigma2, weak, Ainv @ B @ Ainv * (n_w / max(n_w - 1, 1))
    return vals, cov, sigma2, weak


def rms(problem: Problem, zg, zv) -> float:
    r = problem.residual_array(zg, zv)
    return float(math.sqrt(np.mean(r * r)))
