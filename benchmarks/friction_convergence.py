"""Observed order of the friction integration over many closed-loop cases.

Each case is a continuous closed loop with the paper's friction (the paper's
law, estimator and filter running, float64, 5 s from rest) integrated by
``cranejax.simulate`` at dt = 1, 0.5 and 0.25 ms and, as one ODE built from
the public API, by scipy's Radau (rtol 1e-10, atol 1e-12, exact Jacobian by
``jax.jacfwd``).  Per case the JSON holds the largest position error at the
whole seconds for each dt and the observed order log₂(e₁/e₀.₂₅)/2 (issue 10's
target: ≥ 1.8, and e₁ ≤ 1e-4).  The cases: the two of ``tests/test_friction.py``
(hand-damped gains with 0.8 kg, the paper's gains with 1 kg), the paper's
Exp. 2 and 3a (1.5 kg; initial swings), Exp. 1's move with both gains at
0.5 and 2.5 kg, and ``--random``
seeded draws (seed i: the paper's gains for odd i, the damped ones for even i;
cargo 0.5–3 kg, start slew ±0.3 rad, trolley 0–0.3 m, length 0.3–0.6 m;
target slew ±1.2 rad, trolley 0.1–0.7 m, length 0.3–0.65 m).

    python -m benchmarks.friction_convergence --random 40 --out DIR/friction_convergence.json

(Seeds 1–12 were used to choose the knee-passage settings of
``cranejax.sim.friction``; 13–40 were first run after they were fixed.)
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from jax.flatten_util import ravel_pytree  # noqa: E402
from scipy.integrate import solve_ivp  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)

import cranejax as cj  # noqa: E402
from benchmarks import write_json  # noqa: E402

F64 = jnp.float64
DTS = (1e-3, 5e-4, 2.5e-4)


def cases(n_random):
    """name -> (gains, cargo kg, start (5,), target (3,))."""
    damped = cj.DAMPED_GAINS
    out = {"damped-0.8kg": (damped, 0.8, (0, 0, 0.3, 0, 0), (math.pi / 4, 0.5, 0.5)),
           "paper-1kg": (cj.PAPER_GAINS, 1.0, (0, 0, 0.3, 0, 0), (math.pi / 4, 0.5, 0.5))}
    # the paper's experiments as `cranejax simulate --experiment N --continuous --friction` runs them
    for name in ("2", "3a"):
        exp = cj.experiments.get_experiment(name)
        out[f"exp{name}"] = (cj.PAPER_GAINS, exp.m_c, exp.start, exp.target)
    for gains, label in ((cj.PAPER_GAINS, "paper"), (damped, "damped")):
        for mass in (0.5, 2.5):
            out[f"{label}-{mass}kg"] = (gains, mass, (0, 0, 0.3, 0, 0), (math.pi / 4, 0.5, 0.5))
    for seed in range(1, n_random + 1):
        r = np.random.default_rng(seed)
        mass, l0 = float(r.uniform(0.5, 3.0)), float(r.uniform(0.3, 0.6))
        start = (float(r.uniform(-0.3, 0.3)), float(r.uniform(0, 0.3)), l0, 0.0, 0.0)
        target = (float(r.uniform(-1.2, 1.2)), float(r.uniform(0.1, 0.7)), float(r.uniform(0.3, 0.65)))
        out[f"random-{seed}"] = ([cj.PAPER_GAINS, damped][seed % 2], mass, start, target)
    return out


def radau(ctrl, plant, start, target, times, kick=None):
    """Positions (len(times), 5) of the continuous closed loop by Radau.
    ``kick`` = (time s, Δq̇ (5,)): the velocities jump by Δq̇ at that time (as
    ``cranejax.scenario(kick_time=, kick_dq=)`` does); the solve restarts there."""
    ctrl = jax.tree.map(lambda x: jnp.asarray(x, F64), ctrl)
    plant = jax.tree.map(lambda x: jnp.asarray(x, F64), plant)
    q0, target = jnp.asarray(start, F64), jnp.asarray(target, F64)
    flat0, unravel = ravel_pytree((q0, jnp.zeros(5, F64), ctrl.init(q0, target)))

    def rhs(z):
        q, dq, cs = unravel(z)
        meas = cj.Measurement(q=q, dq=None)
        u = ctrl.force(cs, meas, target) - plant.friction.force(dq[:3])
        return ravel_pytree((dq, cj.forward_dynamics(plant, q, dq, u), ctrl.rates(cs, meas, target)))[0]

    f, jac = jax.jit(rhs), jax.jit(jax.jacfwd(rhs))

    def segment(z, t0, t1, ts):
        """Positions at ``ts`` (within [t0, t1]) and the state at t1."""
        ev = np.unique(np.concatenate([ts, [t1]]))
        sol = solve_ivp(lambda t, y: np.asarray(f(y)), (t0, t1), z, method="Radau", t_eval=ev, rtol=1e-10,
                        atol=1e-12, jac=lambda t, y: np.asarray(jac(y)))
        assert sol.success, sol.message
        return sol.y.T[np.isin(ev, ts), :5], sol.y[:, -1]

    times = np.asarray(times, dtype=float)
    if kick is None:
        return segment(np.asarray(flat0), 0.0, times[-1], times)[0]
    t_k = float(kick[0])
    before, z = segment(np.asarray(flat0), 0.0, t_k, times[times < t_k])
    z = z.copy()
    z[5:10] += np.asarray(kick[1], dtype=float)  # the jump of q̇
    return np.concatenate([before, segment(z, t_k, times[-1], times[times >= t_k])[0]], axis=0)


def measure(n_random=12, duration=5.0):
    secs = np.arange(duration + 1.0)
    out = {"duration_s": duration, "dts_s": list(DTS), "target_order": 1.8, "cases": {}}
    for name, (gains, mass, start, target) in cases(n_random).items():
        t0 = time.perf_counter()
        ctrl = cj.AdaptiveController(gains=gains)
        plant = cj.CraneParams(m_c=mass, friction=cj.PAPER_FRICTION)
        ref = radau(ctrl, plant, start, target, secs)
        sc = cj.scenario(plant=plant, start=start, target=target)
        errs = []
        for dt in DTS:
            tr = cj.simulate(ctrl, sc, duration=duration, dt=dt, continuous=True, dtype=F64, record_every=1.0)
            errs.append(float(np.abs(np.asarray(tr.q) - ref).max()))
        order = math.log2(errs[0] / errs[2]) / 2
        out["cases"][name] = {"m_c_kg": mass, "start": list(start), "target": list(target), "errors": errs,
                              "order": order, "seconds": time.perf_counter() - t0}
        print(f"{name}: " + " / ".join(f"{e:.2e}" for e in errs) + f"  order {order:.2f}", flush=True)
    orders = [c["order"] for c in out["cases"].values()]
    out["reaching_target"] = sum(o >= 1.8 for o in orders)
    out["n_cases"] = len(orders)
    out["largest_1ms_error"] = max(c["errors"][0] for c in out["cases"].values())
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--random", type=int, default=12, help="seeded random cases besides the two test cases")
    ap.add_argument("--duration", type=float, default=5.0)
    ap.add_argument("--out", default="friction_convergence.json")
    a = ap.parse_args(argv)
    res = measure(a.random, a.duration)
    write_json(a.out, res)
    print(f"order >= 1.8 in {res['reaching_target']} of {res['n_cases']} cases; "
          f"largest 1 ms error {res['largest_1ms_error']:.1e}; wrote {a.out}")


if __name__ == "__main__":
    main()
