"""``cranejax simulate``: run one of the paper's experiments (or a variation)
and write trajectory CSV, metrics JSON and figures."""

from __future__ import annotations

import argparse
import math
import os
import shlex
import sys
import time as _time

import numpy as np

from ..common import jsonio
from ..common.io import check_out_dir, make_out_dir, write_table
from ..common.units import DEG_PER_RAD, RAD_PER_DEG
from ..control.options import DEFAULTS as OPTION_DEFAULTS
from ..control.options import ESTIMATORS, FILTER_INITS
from .explain import CHECK_FAILED, failure_lines

#: flags that are not a setting of the run (not recorded in metrics.json, free with --replay)
NOT_SETTINGS = {"help", "out", "no_plots", "check", "replay", "devices", "func", "command"}
#: parser default of every recorded flag (filled by ``add_parser``)
DEFAULTS: dict = {}


HELP = """Simulate the paper's experiment (default Exp. 1) with the proposed adaptive law, the LQR baseline,
or both overlaid. Options override the preset. Writes to --out: trajectory.csv (one row per recorded
sample, SI units and radians; with --controller both also trajectory_lqr.csv), metrics.json, and the
figures time_series.png (Fig. 8 style) and cargo_path_3d.png (Figs. 6-7 style).

A failed run (non-finite state, cable out of its bounds, a swing reaching 90°) is frozen at its last good
state; the command says which limit was hit, when, and what to try; --check makes it exit with code 1.
--replay DIR/metrics.json reruns a saved run exactly; 'cranejax plot DIR' redraws its figures.

examples:
  cranejax simulate --out out/exp1
  cranejax simulate --experiment 2 --controller both --out out/exp2
  cranejax simulate --continuous --x64 --gains my_gains.json --mass 1.2 \\
      --start 0 0 0.3 0 0 --target 30 0.4 0.6 --duration 10 --out out/check"""


def add_parser(sub) -> None:
    p = sub.add_parser("simulate", help="simulate one experiment; write CSV, JSON and PNG figures",
                       description=HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--experiment", default="1", choices=["1", "2", "3a", "3b"], help="paper preset (default 1)")
    p.add_argument("--controller", choices=["proposed", "lqr", "both"],
                   help="which law to run (default proposed); 'both' overlays the two in the figures")
    p.add_argument("--gains", metavar="FILE.json", help="a controller file (cranejax.save_controller, cranejax tune's "
                   "best_gains.json: law, options and parameters; replayed as it is, so --controller, --estimator, "
                   "--filter-init, --mcp0 and --friction-feedforward are refused with it) or an old gains file for "
                   "the proposed law (the Gains field names: kp, kv1, kv2, phi, mv as lists of 3 (θs, x, l); km1, "
                   "km2, kl numbers; missing fields take the paper's values)")
    p.add_argument("--mass", type=float, metavar="KG", help="true cargo mass m_c, kg (LQR still assumes 1 kg)")
    p.add_argument("--target", type=float, nargs=3, metavar=("THETA_S_DEG", "X_M", "L_M"),
                   help="target slew angle (deg), trolley position (m), cable length (m)")
    p.add_argument("--start", type=float, nargs=5, metavar=("THETA_S_DEG", "X_M", "L_M", "THETA1_DEG", "THETA2_DEG"),
                   help="initial positions, at rest (angles in deg)")
    p.add_argument("--duration", type=float, metavar="S", help="simulated time, s (default: the preset's 30 s)")
    p.add_argument("--plant", metavar="FILE.toml", help="a plant file (docs/plant.md: masses, g, cable bounds, friction, "
                   "sensors, actuators, control period; e.g. configs/plants/tower_40m.toml); flags given with it "
                   "override its values, and its cargo mass is the true one unless --mass")
    p.add_argument("--dt", type=float, metavar="S", help="RK4 step, s (default 0.001, or the plant file's)")
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--control-period", type=float, metavar="S",
                      help="zero-order-hold control period, s, a multiple of --dt (default 0.005, or the plant file's)")
    mode.add_argument("--continuous", action="store_true", help="continuous-time control (no sampling)")
    p.add_argument("--record-every", type=float, metavar="S",
                   help="recording interval, s (default 0.01, or the control period if 0.01 is not a multiple of it)")
    p.add_argument("--friction", action="store_true", help="add the paper's identified friction to the plant")
    p.add_argument("--kick", type=float, nargs=3, metavar=("TIME_S", "DTHETA1_DEG_S", "DTHETA2_DEG_S"),
                   help="knock the cargo: at TIME_S add these swing rates (deg/s) (Exp. 3b: 8 22.9 22.9)")
    p.add_argument("--u-max", type=float, nargs=3, metavar=("TAU_S_NM", "F_X_N", "F_L_N"),
                   help="actuator saturation |u_i| <= u_max_i (default none)")
    p.add_argument("--sensor-resolution", type=float, nargs=5,
                   metavar=("THETA_S_DEG", "X_M", "L_M", "THETA1_DEG", "THETA2_DEG"),
                   help="encoder quantisation steps (0: exact); the paper's Table II is 0.036 1.3e-5 6e-6 0.045 0.045")
    p.add_argument("--m-t", type=float, metavar="KG", help="true trolley mass, kg (default 8)")
    p.add_argument("--J", type=float, metavar="KG_M2", help="true jib inertia, kg·m² (default 6.8)")
    p.add_argument("--friction-feedforward", action="store_true", default=None,
                   help="proposed law adds the friction model fed with the virtual velocities (as in the paper)")
    p.add_argument("--estimator", choices=ESTIMATORS,
                   help="mass estimator of the proposed law: 'paper' (eq. 14) or 'integral' (m̂ = m̂cp0 + km2∫e_l dt)")
    p.add_argument("--filter-init", choices=FILTER_INITS,
                   help="virtual filter start: 'paper' (θsv=0, xv=0, lv=l(0)) or 'plant' (q_v = q(0))")
    p.add_argument("--mcp0", type=float, metavar="KG", help="initial preliminary estimate m̂cp(0), kg (default 0)")
    p.add_argument("--sway-tolerance", type=float, metavar="M",
                   help="acceptance measure: the cargo sway tolerance, m (default 0.005: a tender's ±50 mm at 10 m "
                        "rope scaled to the 1 m rig; docs/acceptance.md)")
    p.add_argument("--x64", action="store_true", help="float64 arithmetic (default float32)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    p.add_argument("--out", default="out/simulate", metavar="DIR", help="output folder (default out/simulate)")
    p.add_argument("--check", action="store_true",
                   help=f"exit with code {CHECK_FAILED} when a simulated run failed (outputs are still written; "
                        "2 stays a bad input)")
    p.add_argument("--replay", metavar="METRICS.json",
                   help="rerun the run recorded in a metrics.json (its flags and controller file, as saved): the "
                        "same trajectory.csv byte for byte; only --out, --no-plots and --check may be given with it")
    from . import scale

    scale.add_args(p, processes=False)
    p.set_defaults(func=run)
    DEFAULTS.update({a.dest: a.default for a in p._actions if a.dest not in NOT_SETTINGS})


def _usage(msg):
    from . import UsageError

    return UsageError(msg)


def _check_args(args, l_min=0.01, l_max=1.0):
    """Check the flags; cable lengths against the plant's bounds (l_min, l_max), m."""
    if args.mass is not None and not (math.isfinite(args.mass) and args.mass > 0):
        raise _usage(f"--mass must be a finite number > 0 kg, got {args.mass}")
    for name, vals in (("--target", args.target), ("--start", args.start)):
        if vals is None:
            continue
        if not all(math.isfinite(v) for v in vals):
            raise _usage(f"{name} values must be finite, got {vals}")
        if not (l_min < vals[2] < l_max):
            raise _usage(f"{name} L_M must lie in ({l_min:g}, {l_max:g}) m (the cable bounds"
                         f"{', of --plant ' + args.plant if getattr(args, 'plant', None) else ''}), got {vals[2]}")
    if args.start is not None and not all(-90 < a < 90 for a in args.start[3:]):
        raise _usage(f"--start THETA1_DEG THETA2_DEG must lie in (-90, 90) deg, got {args.start[3:]}")
    if args.gains is not None and not args.gains.strip():
        raise _usage("--gains: expected the path of a gains JSON file, got an empty string")
    for name in ("m_t", "J"):
        v = getattr(args, name)
        if v is not None and not (math.isfinite(v) and v > 0):
            raise _usage(f"--{name.replace('_', '-')} must be a finite number > 0, got {v}")
    if getattr(args, "plant", None) is not None and args.friction:
        raise _usage(f"--friction: not allowed with --plant {args.plant} (its [friction] table sets the friction)")
    if args.u_max is not None and not all(v > 0 for v in args.u_max):
        raise _usage(f"--u-max values must be > 0, got {args.u_max}")
    if args.sensor_resolution is not None and not all(math.isfinite(v) and v >= 0 for v in args.sensor_resolution):
        raise _usage(f"--sensor-resolution values must be finite and >= 0, got {args.sensor_resolution}")
    if args.kick is not None and not all(math.isfinite(v) for v in args.kick):
        raise _usage(f"--kick values must be finite, got {args.kick}")
    if args.sway_tolerance is not None and not (math.isfinite(args.sway_tolerance) and args.sway_tolerance > 0):
        raise _usage(f"--sway-tolerance must be a finite number > 0 m, got {args.sway_tolerance}")
    if args.mcp0 is not None and not math.isfinite(args.mcp0):
        raise _usage(f"--mcp0 must be finite, got {args.mcp0}")


def _check_magnitudes(args):
    """Every number given must survive the cast to the run's dtype: float32
    overflows past 3.4e38 to inf (silently, in JAX), so without --x64 larger
    values are refused here, naming the flag."""
    big = float(np.finfo(np.float64 if args.x64 else np.float32).max)
    for name, v in vars(args).items():
        vals = v if isinstance(v, list) else [v]
        if vals and all(isinstance(x, float) for x in vals) and not all(abs(x) <= big for x in vals):
            raise _usage(f"--{name.replace('_', '-')} values must be finite with magnitude <= {big:.3g}"
                         f"{'' if args.x64 else ' (float32; --x64 allows 1.8e308)'}, got {v}")




def time_settings(args, default_duration):
    """The run's ``TimeSettings`` (validated; errors name the flags), refused
    when one run's recorded trajectory would exceed ``MEMORY_BUDGET``."""
    from ..sim.timing import TimeSettings

    time = TimeSettings(dt=args.dt, control_period=args.control_period, continuous=args.continuous,
                        duration=default_duration if args.duration is None else args.duration,
                        record_every=args.record_every, names=TimeSettings.key_names("--"))
    time.check_memory(batch=1, dtype="float64" if args.x64 else "float32")
    return time


#: The flags a controller file fixes (its law and options), with their defaults.
FILE_FIXES = {"controller": "proposed", **OPTION_DEFAULTS}


def resolve_controller_flags(args) -> None:
    """Read ``--gains``: a controller file sets ``args.file_controller`` (the
    controller it describes, replayed as it is; a flag in ``FILE_FIXES``
    given with it is refused, naming the flag and the file); an old gains
    file sets ``args.file_gains``.  Then the unset flags take their defaults."""
    from ..control import files
    from ..control.gains import PAPER_GAINS, Gains

    args.file_controller, args.file_gains, args.file_record = None, PAPER_GAINS, None
    if args.gains is not None:
        try:
            data = getattr(args, "gains_data", None)  # a replay: the file's content as recorded
            if data is None:
                data = args.gains_data = files.read(args.gains)
            got = files.controller_or_gains(data, source=args.gains)
            if isinstance(got, Gains):
                args.file_gains = got
            else:
                args.file_controller, args.file_record = got, files.tuned_for(data, source=args.gains)
        except OSError as exc:
            raise _usage(f"--gains: cannot read {args.gains}: {exc.strerror}") from None
        except ValueError as exc:
            raise _usage(f"--gains: {exc}") from None
        given = [k for k in FILE_FIXES if getattr(args, k) is not None]
        if args.file_controller is not None and given:
            raise _usage(f"--{given[0].replace('_', '-')}: not allowed with --gains {args.gains}, a controller file "
                         f"that fixes the law and its options (law {files.law_of(args.file_controller)!r}); "
                         "drop the flag, or edit the file")
        if args.file_controller is None and args.controller == "lqr":
            raise _usage("--gains applies to the proposed law; use --controller proposed or both")
    for k, default in FILE_FIXES.items():
        if getattr(args, k) is None:
            setattr(args, k, default)


def load_plant_flag(args):
    """``args.plant_desc``: the ``PlantDescription`` of ``--plant`` (None
    without it); then the unset --dt and --control-period take its values
    (else 0.001 s and 0.005 s)."""
    from ..plant.description import load_plant

    args.plant_desc = None
    if getattr(args, "plant", None) is not None:
        try:
            args.plant_desc = load_plant(args.plant)
        except ValueError as exc:
            raise _usage(str(exc)) from None
    d = args.plant_desc
    if args.dt is None:
        args.dt = d.dt if d is not None else 1e-3
    if args.control_period is None:
        args.control_period = d.control_period if d is not None else 5e-3


def _build(args):
    import cranejax as cj
    from cranejax import experiments as ex

    exp = ex.get_experiment(args.experiment)
    d = args.plant_desc
    plant = cj.CraneParams(friction=cj.PAPER_FRICTION if args.friction else None) if d is None else d.params
    if args.m_t is not None:
        plant = plant.replace(m_t=args.m_t)
    if args.J is not None:
        plant = plant.replace(J=args.J)
    overrides = {}
    if d is not None:  # the file's crane; the flags below override it
        overrides.update({k: v for k, v in d.scenario_kwargs().items() if k != "plant"}, m_c=float(d.params.m_c))
    if args.kick is not None:
        t_k, d1, d2 = args.kick
        overrides.update(kick_time=t_k, kick_dq=(0.0, 0.0, 0.0, d1 * RAD_PER_DEG, d2 * RAD_PER_DEG))
    if args.u_max is not None:
        overrides["u_max"] = tuple(args.u_max)
    if args.sensor_resolution is not None:
        r = args.sensor_resolution
        overrides["sensor_resolution"] = (r[0] * RAD_PER_DEG, r[1], r[2], r[3] * RAD_PER_DEG, r[4] * RAD_PER_DEG)
    if args.mass is not None:
        overrides["m_c"] = args.mass
    if args.target is not None:
        th, x, l = args.target
        overrides["target"] = (th * RAD_PER_DEG, x, l)
    if args.start is not None:
        th, x, l, t1, t2 = args.start
        overrides["start"] = (th * RAD_PER_DEG, x, l, t1 * RAD_PER_DEG, t2 * RAD_PER_DEG)
    names = ["proposed", "lqr"] if args.controller == "both" else [args.controller]
    if args.file_controller is not None:  # replayed as it is; the LQR's preset start if it is one
        from ..control.files import law_of

        names = [law_of(args.file_controller)]
    # the barrier's bounds and g of the adaptive laws are the plant's (unchanged without --plant)
    bounds = {} if d is None else {"l_min": plant.l_min, "l_max": plant.l_max, "g": plant.g}
    runs, args.lqr_design = {}, None
    for name in names:
        try:
            sc = ex.make_scenario(exp, "lqr" if name == "lqr" else "proposed", plant, **overrides)
        except ValueError as exc:
            hint = "" if d is None or args.start is not None and args.target is not None else \
                " (the preset's move; give --start and --target for this plant)"
            raise _usage(f"{exc}{hint}") from None
        if args.file_controller is not None:
            ctrl = args.file_controller
            if bounds and all(hasattr(ctrl, k) for k in bounds):
                ctrl = ctrl.replace(**bounds)
        elif name == "proposed":
            ctrl = cj.build_controller("proposed", gains=args.file_gains, estimator=args.estimator,
                                       filter_init=args.filter_init, mcp0=args.mcp0,
                                       friction_feedforward=args.friction_feedforward, **bounds)
        else:  # designed on the user's plant (nominal cargo: 1 kg, or the plant file's) about the user's target
            design = plant.replace(m_c=cj.CraneParams().m_c if d is None else d.params.m_c, friction=None)
            target = tuple(float(v) for v in np.asarray(sc.target))
            ctrl = cj.build_controller("lqr", design_target=target, params=design)
            from ..control.lqr import design_point

            args.lqr_design = design_point(design, target, ctrl)
        runs[name] = (ctrl, sc)
    return exp, runs


def write_csv(path, traj) -> None:
    """One row per recorded sample: t, q, dq, u, m_hat (SI units, rad), plus
    the adaptive law's filter states when present, and ``failed`` (0, or 1
    from the failure on, where the run is frozen).  17 significant digits;
    written atomically with the user's umask."""
    cols = ["t", "theta_s", "x", "l", "theta_1", "theta_2", "dtheta_s", "dx", "dl", "dtheta_1", "dtheta_2",
            "tau_s", "F_x", "F_l", "m_hat"]
    data = [np.asarray(traj.t)[:, None], np.asarray(traj.q), np.asarray(traj.dq), np.asarray(traj.u),
            np.asarray(traj.m_hat)[:, None]]
    cs = traj.controller_state
    if hasattr(cs, "qv"):
        cols += ["theta_sv", "x_v", "l_v", "xi_theta_s", "xi_x", "xi_l", "int_e_l"]
        data += [np.asarray(cs.qv), np.asarray(cs.xi), np.asarray(cs.I)[:, None]]
    cols.append("failed")  # 1 from the failure on: those rows hold the frozen last good state
    data.append((np.asarray(traj.t) >= float(np.asarray(traj.fail_time)))[:, None])
    write_table(path, cols, np.concatenate([d.astype(float) for d in data], axis=1))


def metrics_dict(traj, ctrl, sc, residual_after=5.0, sway_tolerance=None) -> dict:
    """metrics.json content for one run (SI units; *_deg duplicates in degrees).
    Values a failed run does not have (``cranejax.metrics.AFTER_FAILURE``) are
    NaN, written as null; never-settled times are inf, written as "inf"
    (``cranejax.common.jsonio``).  ``acceptance``: the acceptance measure for
    ``sway_tolerance`` m (default ``cranejax.metrics.SWAY_TOLERANCE``)."""
    import cranejax as cj

    tol = cj.metrics.SWAY_TOLERANCE if sway_tolerance is None else sway_tolerance
    m_c = float(np.asarray(sc.plant.m_c))
    m = {k: float(v) for k, v in cj.metrics.table(traj, m_c, residual_after, tol).items()}  # its one row
    failed, res = bool(m["failed"]), m["residual_swing_deg"]
    out = {
        "final_error": {"theta_s_rad": m["final_error_theta_s_deg"] * RAD_PER_DEG,
                        "theta_s_deg": m["final_error_theta_s_deg"], "x_m": m["final_error_x_m"],
                        "l_m": m["final_error_l_m"]},
        "peak_swing_rad": m["peak_swing_deg"] * RAD_PER_DEG, "peak_swing_deg": m["peak_swing_deg"],
        f"residual_swing_after_{residual_after:g}s_rad": res * RAD_PER_DEG,
        f"residual_swing_after_{residual_after:g}s_deg": res,
        "settling_time_s": {"theta_s": m["settling_time_theta_s_s"], "x": m["settling_time_x_s"],
                            "l": m["settling_time_l_s"], "swing": m["swing_settling_time_s"]},
        "final_m_hat_kg": m["final_m_hat_kg"], "true_m_c_kg": m_c,
        "flags": {"failed": failed, "fail_time_s": m["fail_time_s"],
                  "fail_reason": cj.FAIL_REASONS[int(np.asarray(traj.fail_reason))],  # "" when not failed
                  # None after a failure: the final state is the frozen last good one
                  "final_swing_above_1deg": None if failed else
                  bool(np.max(np.abs(np.asarray(traj.q)[-1, 3:])) > RAD_PER_DEG)},
        "acceptance": {"arrival_time_s": m["arrival_time_s"], "sway_tolerance_m": tol,
                       "sway_settling_after_arrival_s": m["sway_settling_after_arrival_s"],
                       "final_sway_m": m["final_sway_m"], "window_s": cj.metrics.ACCEPTANCE_WINDOW,
                       "passed": None if failed else
                       bool(m["sway_settling_after_arrival_s"] <= cj.metrics.ACCEPTANCE_WINDOW)},
    }
    # the rest point of eq. (14)'s estimator; at rest the swing terms vanish, scheduled gains do not
    if (isinstance(ctrl, cj.AdaptiveController) and not isinstance(ctrl, cj.ScheduledController)
            and ctrl.estimator == "paper" and sc.plant.friction is None):
        try:
            rp = cj.rest_point(ctrl, sc.plant, float(np.asarray(sc.q0)[2]), np.asarray(sc.target))
            out["predicted_rest_point"] = {"l_m": rp["l"], "e_l_m": rp["e_l"], "m_hat_kg": rp["m_hat"]}
        except ValueError as exc:
            out["predicted_rest_point"] = {"error": str(exc)}
    if isinstance(ctrl, cj.LQRController):
        out["lqr_gains"] = {"ours": np.asarray(ctrl.k).tolist(), "paper": cj.PAPER_LQR_GAINS.tolist()}
    return out


def scenario_record(sc) -> dict:
    """The scenario a run actually simulated, in the CLI's units (deg, m,
    kg, s), for metrics.json, the figures' titles and ``cranejax plot``."""
    q0, tg = np.asarray(sc.q0, dtype=float), np.asarray(sc.target, dtype=float)
    p = sc.plant
    kick_t = float(np.asarray(sc.kick_time))
    kdq = np.asarray(sc.kick_dq, dtype=float) * DEG_PER_RAD
    u_max = np.asarray(sc.u_max, dtype=float)
    res = np.asarray(sc.sensor_resolution, dtype=float)
    return {
        "m_c_kg": float(np.asarray(p.m_c)), "m_t_kg": float(np.asarray(p.m_t)), "J_kg_m2": float(np.asarray(p.J)),
        "g_m_s2": float(np.asarray(p.g)), "l_min_m": float(np.asarray(p.l_min)), "l_max_m": float(np.asarray(p.l_max)),
        "friction": None if p.friction is None else _fields_as_lists(p.friction),
        "start": {"theta_s_deg": q0[0] * DEG_PER_RAD, "x_m": q0[1], "l_m": q0[2], "theta1_deg": q0[3] * DEG_PER_RAD,
                  "theta2_deg": q0[4] * DEG_PER_RAD},
        "target": {"theta_s_deg": tg[0] * DEG_PER_RAD, "x_m": tg[1], "l_m": tg[2]},
        "kick": None if not math.isfinite(kick_t) else {"time_s": kick_t, "dtheta1_deg_s": kdq[3], "dtheta2_deg_s": kdq[4]},
        "u_max": None if not np.any(np.isfinite(u_max)) else {"tau_s_Nm": u_max[0], "F_x_N": u_max[1], "F_l_N": u_max[2]},
        "sensor_resolution": {"theta_s_deg": res[0] * DEG_PER_RAD, "x_m": res[1], "l_m": res[2],
                              "theta1_deg": res[3] * DEG_PER_RAD, "theta2_deg": res[4] * DEG_PER_RAD},
    }


def _fields_as_lists(tree) -> dict:
    """A friction pytree as plain lists (its dataclass fields)."""
    import dataclasses

    return {f.name: np.asarray(getattr(tree, f.name)).tolist() for f in dataclasses.fields(tree)}


def _title_parts(scen: dict) -> dict:
    """The parts of a figure title that describe one run's scenario (name → text)."""
    s, g = scen["start"], scen["target"]
    parts = {"m_c": f"$m_c$ = {scen['m_c_kg']:g} kg", "theta_s": f"$\\theta_s$ {s['theta_s_deg']:.3g}→{g['theta_s_deg']:.3g}°",
             "x": f"$x$ {s['x_m']:.3g}→{g['x_m']:.3g} m", "l": f"$l$ {s['l_m']:.3g}→{g['l_m']:.3g} m"}
    if s["theta1_deg"] or s["theta2_deg"]:
        parts["swing"] = f"$\\theta_1(0)$ = {s['theta1_deg']:.3g}°, $\\theta_2(0)$ = {s['theta2_deg']:.3g}°"
    if scen["kick"]:
        parts["kick"] = f"kick at {scen['kick']['time_s']:g} s"
    if scen["m_t_kg"] != 8.0 or scen["J_kg_m2"] != 6.8:
        parts["mt"] = f"$m_t$ = {scen['m_t_kg']:g} kg, $J$ = {scen['J_kg_m2']:g} kg·m²"
    return parts


#: What an optional title part means when a run lacks it (``_title_parts``).
_ABSENT = {"swing": "no initial swing", "kick": "no kick", "mt": "$m_t$ = 8 kg, $J$ = 6.8 kg·m²"}


def title(settings: dict, scens: dict) -> str:
    """The figures' title, from the run's recorded settings and each run's
    scenario (``scens``: run name → its ``scenario`` record).  A part that
    differs between the runs (Exp. 3a's LQR starts from other swings) is
    given per run, e.g. ``θ1(0) = 13.8° … (proposed); θ1(0) = 11.2° … (lqr)``."""
    per_run = {name: _title_parts(sc) for name, sc in scens.items()}
    keys = list(dict.fromkeys(k for parts in per_run.values() for k in parts))
    texts = []
    for k in keys:
        variants = {name: parts.get(k) for name, parts in per_run.items()}
        if len(set(variants.values())) == 1:
            texts.append(next(iter(variants.values())))
        else:
            texts.append("; ".join(f"{v if v is not None else _ABSENT[k]} ({name})" for name, v in variants.items()))
    scen = next(iter(scens.values()))
    t = settings["time"]
    mode = "continuous control" if t["continuous"] else f"$T_s$ = {t['control_period'] * 1e3:g} ms"
    extras = [mode] + (["friction"] if scen["friction"] else []) + (["saturated"] if scen["u_max"] else [])
    return ", ".join(texts) + " (" + ", ".join(extras) + ")"


def _apply_replay(args) -> None:
    """Fill ``args`` from the metrics.json named by ``--replay`` (its recorded
    flags and controller file content); refuse other run flags with it."""
    path = args.replay
    if not str(path).strip():
        raise _usage("--replay: expected the path of a metrics.json written by cranejax simulate")
    given = [k for k, d in DEFAULTS.items() if getattr(args, k) != d]
    if given:
        raise _usage(f"--{given[0].replace('_', '-')}: not allowed with --replay (the run's settings come from "
                     f"{path}); only --out, --no-plots and --check are")
    try:
        data = jsonio.load(path)
    except OSError as exc:
        raise _usage(f"--replay: cannot read {path}: {exc.strerror}") from None
    except (ValueError, UnicodeDecodeError) as exc:
        raise _usage(f"--replay {path}: not a metrics.json of cranejax simulate ({exc})") from None
    flags = data.get("settings", {}).get("flags") if isinstance(data, dict) else None
    if not isinstance(flags, dict) or set(flags) - set(DEFAULTS):
        raise _usage(f"--replay {path}: no recorded flags of this version of cranejax simulate "
                     "(settings.flags); it was not written by it")
    if os.path.abspath(args.out) == os.path.dirname(os.path.abspath(path)):
        raise _usage(f"--out {args.out}: is the folder of the replayed run; give another folder to compare")
    for k, v in flags.items():
        setattr(args, k, v)
    args.gains_data = data["settings"].get("controller_file_data")


def run(args) -> int:
    if args.replay is not None:
        _apply_replay(args)
    flags = {k: getattr(args, k) for k in DEFAULTS}  # as given, before defaults are resolved
    load_plant_flag(args)
    d = args.plant_desc
    _check_args(args, *((0.01, 1.0) if d is None else (float(d.params.l_min), float(d.params.l_max))))
    resolve_controller_flags(args)
    _check_magnitudes(args)
    check_out_dir(args.out)
    import jax

    if args.x64:
        jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp

    import cranejax as cj

    from ..experiments import get_experiment

    time = time_settings(args, get_experiment(args.experiment).duration)
    _, runs = _build(args)
    if args.file_record is not None:  # one line when the run leaves what the file was tuned for
        from ..control.envelope import run_factors, warning

        line = warning(args.file_record, run_factors(next(iter(runs.values()))[1],
                                                     None if args.continuous else args.control_period), args.gains)
        if line:
            print(line, file=sys.stderr)
    sim_settings = dict(time.as_kwargs(), dtype=jnp.float64 if args.x64 else jnp.float32)
    paper_gains = args.file_controller is None and args.gains is None
    trajs, metrics, n_failed = {}, {}, 0
    for name, (ctrl, sc) in runs.items():
        t0 = _time.perf_counter()
        print(f"{name}: compiling, then simulating {time.duration:g} s ...", end="", flush=True)
        try:
            traj = cj.simulate(ctrl, sc, **sim_settings)
        except ValueError as exc:
            print(flush=True)
            raise _usage(str(exc)) from None
        print(f" done in {_time.perf_counter() - t0:.1f} s", flush=True)
        trajs[name] = traj
        make_out_dir(args.out)  # once a run succeeded; an earlier run's outputs there are replaced, nothing else
        write_csv(os.path.join(args.out, trajectory_file(name, runs)), traj)
        metrics[name] = metrics_dict(traj, ctrl, sc, sway_tolerance=args.sway_tolerance)
        if name == "lqr" and args.lqr_design is not None:
            metrics[name]["lqr_design"] = args.lqr_design
        metrics[name]["scenario"] = scenario_record(sc)
        m, flags_ = metrics[name], metrics[name]["flags"]
        if flags_["failed"]:
            n_failed += 1
            p = sc.plant
            for line in failure_lines(name, int(np.asarray(traj.fail_reason)), flags_["fail_time_s"],
                                      np.asarray(traj.q)[-1], float(p.l_min), float(p.l_max),
                                      peak_swing_deg=m["peak_swing_deg"], paper_gains=paper_gains, friction=args.friction,
                                      law="lqr" if isinstance(ctrl, cj.LQRController) else name):
                print(line)
        else:
            print(f"{name}: ok; final errors θs {m['final_error']['theta_s_deg']:.3g}°, x {m['final_error']['x_m']:.3g} m, "
                  f"l {m['final_error']['l_m']:.3g} m; peak swing {m['peak_swing_deg']:.3g}°; "
                  f"m̂c {m['final_m_hat_kg']:.3g} kg")
    body = metrics[names_first(runs)] if len(runs) == 1 else dict(metrics)
    settings = {"experiment": args.experiment, "controller": args.controller, "estimator": args.estimator,
                "filter_init": args.filter_init, "mcp0": args.mcp0, "friction_feedforward": args.friction_feedforward,
                "friction": args.friction, "x64": args.x64, "time": time.as_kwargs(), "plant_file": args.plant,
                "runs": {name: trajectory_file(name, runs) for name in runs}}
    settings.update({k: v for k, v in time.as_kwargs().items()})  # top level too, as before
    if args.file_controller is not None:  # the file's law and options, not the flags' defaults
        settings.update(controller=names_first(runs), controller_file=args.gains,
                        estimator=getattr(args.file_controller, "estimator", None))
    if args.gains is not None:
        settings["controller_file_data"] = args.gains_data
    settings["flags"] = flags
    settings["command_line"] = shlex.join(["cranejax"] + list(getattr(args, "argv", None) or ["simulate"]))
    body = dict(body, settings=settings)
    jsonio.write(os.path.join(args.out, "metrics.json"), body)
    if not args.no_plots:
        draw(args.out, {name: plots_view(trajs[name], metrics[name]["scenario"]) for name in runs}, settings,
             {name: metrics[name]["scenario"] for name in runs})
    print(f"wrote {args.out}")
    return CHECK_FAILED if args.check and n_failed else 0


def trajectory_file(name, runs) -> str:
    return "trajectory.csv" if name == names_first(runs) else f"trajectory_{name}.csv"


def plots_view(traj, scen: dict):
    """The figures' view of a run: the trajectory plus its limits and true mass."""
    from .. import plots

    um = scen["u_max"]
    return plots.view(traj, u_max=None if um is None else [um["tau_s_Nm"], um["F_x_N"], um["F_l_N"]],
                      m_c=scen["m_c_kg"])


def draw(out, views: dict, settings: dict, scens: dict) -> list:
    """Write the two figures of a run into ``out`` (also ``cranejax plot``);
    ``scens``: run name → its ``scenario`` record (for the title)."""
    from .. import plots

    t = title(settings, scens)
    paths = [os.path.join(out, "time_series.png"), os.path.join(out, "cargo_path_3d.png")]
    plots.plot_time_series(views, paths[0], t)
    plots.plot_cargo_path_3d(views, paths[1], t)
    return paths


def names_first(runs) -> str:
    return next(iter(runs))
