"""How fast can the swing-aware laws damp the swing?  The linear evidence.

``studies.linear_bound`` shows that the paper's structure (eqs. 10–12, no swing
measurement) cannot damp the tangential swing faster than σ ≈ 0.2 s⁻¹ robustly
over m_c 0.5–3 kg.  This module asks the same question of the two laws of
``cranejax.control.swing``, on the same per-axis loops (``closed_loop``: the
slew–θ2 and trolley–θ1 pairs of ``cranejax.linearise`` closed by the axis law
and its velocity-free virtual filter, eq. 6):

- ``swing_feedback``:    u += k·q_s                    (k = k_swing[0] on the slew, k_swing[1] on the trolley)
- ``enhanced_coupling``: χ = q_a + λ·q_s replaces q_a in the law and the filter input (λ = lam[0], lam[1])

For each law and axis it maximises the worst σ over the masses × cable
lengths (Nelder–Mead over the five log-gains, kept in ``GAIN_BOX``) with the
swing term held at each value of a grid (σ as a function of the term), then
with the term free too (the best σ).  For every optimum it also gives

- σ of the *sampled* loop at the 5 ms zero-order hold (``sampled_rate``: plant
  and filter advanced exactly over each period with the sample held, as the
  simulator's ``advance`` does), the number that matters for the hardware;
- the size of the swing term's input at a 15° swing (N·m or N), "modest"?

and ``full_check`` re-derives the slowest rates from the *actual controller
classes* (``cranejax.build_controller``), differentiated by ``jax.jacfwd``
about their rest point and closed with the 10-state plant linearisation: a
17-state loop with all three axes, the hoist and the mass estimator (either
estimator), which must agree with the per-axis model.

The hoist and the estimator state do not enter the swing modes at the rest
point (the hoist is decoupled from θ1, θ2 there), so the estimator choice does
not change σ; ``full_check`` confirms it.

    python -m studies.swing_bound --out docs/tuning/swing_bound.json
"""

from __future__ import annotations

import argparse
import math
import sys

import numpy as np

import cranejax
from cranejax.common import cache, jsonio

from .linear_bound import AXES, GAIN_BOX, TERMS, cases_for, closed_loop, decay_rate, robust_rate

GAIN_NAMES = ("kp", "kv1", "kv2", "phi", "mv")
SWING_15DEG = math.radians(15.0)
#: The default grids of the swing term (N·m/rad or N/rad for k; rad/rad or m/rad for λ).
#: Each value warm-starts from the optimum of the nearest value already done.
GRIDS = {"swing_feedback": [0.0, 1.0, 2.0, 5.0, 10.0, 20.0, 50.0, -1.0, -5.0],
         "enhanced_coupling": [0.0, -0.05, -0.1, -0.2, -0.5, -1.0, 0.05, 0.2]}


def sampled_rate(K, b, gains5, period, k_swing=0.0, lam=0.0):
    """σ (s⁻¹) of the sampled loop: the axis input u and the filter input χ
    computed from the sample at t_k and held over ``period`` s (zero-order
    hold), plant and filter advanced exactly; σ = −ln ρ / period with ρ the
    spectral radius of the one-period map."""
    from scipy.linalg import expm

    kp, kv1, kv2, phi, mv = gains5
    A = closed_loop(K, b, kp, kv1, kv2, phi, mv)
    # the held inputs w = (u, χ) as functions of the sampled state
    G = np.zeros((2, 6))
    G[0, 0], G[0, 1], G[0, 4] = -(kp + kv1), -(kp + kv1) * lam + k_swing, kv1
    G[1, 0], G[1, 1] = 1.0, lam
    A0 = A.copy()  # the free motion: no feedback inside the period
    A0[2:4, [0, 1, 4]] = np.column_stack([K[:, 0], K[:, 1], np.zeros(2)])
    A0[5, 0] = A0[5, 1] = 0.0
    B0 = np.zeros((6, 2))
    B0[2:4, 0] = b
    B0[5, 1] = kv1
    M = np.zeros((8, 8))
    M[:6, :6], M[:6, 6:] = A0, B0
    E = expm(M * period)
    P = E[:6, :6] + E[:6, 6:] @ G
    rho = float(np.max(np.abs(np.linalg.eigvals(P))))
    return -math.log(rho) / period


def term_input(law, term, gains5):
    """|extra input| (N·m or N) the swing term adds at a 15° swing: |k|·15°
    (swing feedback) or (k_p + k_v1)·|λ|·15° (enhanced coupling)."""
    if law == "swing_feedback":
        return abs(term) * SWING_15DEG
    return (gains5[0] + gains5[1]) * abs(term) * SWING_15DEG


def _row(law, axis, rate, g5, term, masses, lengths, period):
    cases = cases_for(masses, lengths, axis)
    kw = {TERMS[law]: term} if TERMS[law] else {}
    return {"term": term, "rate": rate, "rate_sampled_5ms": min(sampled_rate(K, b, g5, period, **kw) for K, b in cases),
            "residual_after_10s_of_15deg": 15.0 * math.exp(-10.0 * rate),
            "term_input_at_15deg": term_input(law, term, g5) if TERMS[law] else 0.0,
            "gains": dict(zip(GAIN_NAMES, map(float, g5)))}


def sweep(law, axis, values, masses, lengths, starts=3, period=0.005):
    """[row per term value] of the best robust σ with the term held (warm-started
    from the optimum of the nearest value done), and the row of the free-term optimum."""
    rows = []
    for v in values:
        near = min(rows, key=lambda r: abs(r["term"] - v), default=None)
        x0 = None if near is None else np.log([near["gains"][n] for n in GAIN_NAMES])
        rate, g5, _ = robust_rate(masses, lengths, axis, starts, law=law, term=v, x0=x0, bounded=True)
        rows.append(_row(law, axis, rate, g5, v, masses, lengths, period))
        print(f"{law:18s} {axis:15s} term {v:+8.3f}: σ {rate:.3f}, sampled {rows[-1]['rate_sampled_5ms']:.3f}", flush=True)
    seed_row = max(rows, key=lambda r: r["rate"])
    x0 = np.append(np.log([seed_row["gains"][n] for n in GAIN_NAMES]), seed_row["term"])
    rate, g5, t = robust_rate(masses, lengths, axis, starts, law=law, x0=x0, bounded=True)
    best = _row(law, axis, rate, g5, t, masses, lengths, period)
    print(f"{law:18s} {axis:15s} best term {t:+8.3f}: σ {rate:.3f}", flush=True)
    return rows, best


def full_loop_matrix(controller, m_c, target):
    """The (10 + 7) × (10 + 7) continuous-time closed loop of ``controller`` (an
    adaptive-family law) about its rest point at ``target`` (θsd, x_d, l_d) with
    true mass ``m_c``: plant (q, q̇) from ``cranejax.linearise``; controller
    state (q_v (3,), ξ (3,), ∫e_l) differentiated with ``jax.jacfwd`` through
    its own ``force`` and ``rates`` (positions only).  l(0) (constant) is set so
    that the estimate is m_c at rest for the paper's estimator; ∫e_l so for
    the integral one."""
    from studies.integral_bound import loop_matrix

    return loop_matrix(controller, m_c, target)  # the state (q_v, ξ, ∫e_l) in the controller's own order


def full_check(law, slew, trolley, masses, lengths, estimators=("paper", "integral")):
    """Per (estimator, m_c, l): the slowest rate of the 17-state loop of the
    real controller vs the per-axis model's min over both axes (same gains);
    slew/trolley: rows of ``sweep`` (the hoist keeps ``SANE_GAINS``).  The
    paper's estimator has one neutral mode (λ = 0: its rest points form a
    family, ``cranejax.rest_point``), left out and counted."""
    from tuning.config import SANE_GAINS

    gains = {n: [slew["gains"][n], trolley["gains"][n], SANE_GAINS[n][2]] for n in GAIN_NAMES}
    out = []
    for est in estimators:
        g = dict(gains, km1=1.12, km2=20.0 if est == "integral" else 0.15, kl=0.01)
        opts = {TERMS[law]: (slew["term"], trolley["term"])} if TERMS[law] else {}
        ctrl = cranejax.build_controller(law, gains=g, estimator=est, mcp0=1.75 if est == "integral" else 0.0,
                                         filter_init="plant", **opts)
        for m in masses:
            for l in lengths:
                ev = np.linalg.eigvals(full_loop_matrix(ctrl, m, (math.pi / 4, 0.5, l)))
                neutral = np.abs(ev) < 1e-9  # the paper's ∫e_l: m̂ ∝ I²·e_l has no I-feedback at I = 0
                ev = ev[~neutral]
                axis_rates = []
                for axis, row in (("slew/theta2", slew), ("trolley/theta1", trolley)):
                    kw = {TERMS[law]: row["term"]} if TERMS[law] else {}
                    g5 = [row["gains"][n] for n in GAIN_NAMES]
                    axis_rates.append(decay_rate(g5, cases_for([m], [l], axis), **kw))
                out.append({"estimator": est, "m_c": m, "l": l, "rate_full": -float(np.max(ev.real)),
                            "neutral_modes": int(neutral.sum()),
                            "rate_axes": min(axis_rates), "rate_slew": axis_rates[0], "rate_trolley": axis_rates[1]})
    return out


def main(argv=None) -> int:
    import jax

    jax.config.update("jax_enable_x64", True)
    p = argparse.ArgumentParser(prog="python -m studies.swing_bound", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--masses", nargs="+", type=float, default=[0.5, 0.8, 1.2, 2.0, 3.0])
    p.add_argument("--lengths", nargs="+", type=float, default=[0.45, 0.5, 0.55])
    p.add_argument("--starts", type=int, default=3, help="random Nelder–Mead starts per grid point (plus a warm start)")
    p.add_argument("--out", required=True)
    a = p.parse_args(argv)
    cache.start(p.prog, p.error)  # the persistent compilation cache, as every command line
    box = {side: dict(zip(GAIN_NAMES, map(float, np.exp(b)))) for side, b in zip(("lower", "upper"), GAIN_BOX)}
    out = {"masses": a.masses, "lengths": a.lengths, "gain_box": box, "laws": {}}
    for law in ("proposed", "swing_feedback", "enhanced_coupling"):
        res = {}
        for axis in AXES:
            if law == "proposed":
                rate, g5, _ = robust_rate(a.masses, a.lengths, axis, 4 * a.starts, bounded=True)
                res[axis] = {"best": _row(law, axis, rate, g5, None, a.masses, a.lengths, 0.005)}
                continue
            rows, best = sweep(law, axis, GRIDS[law], a.masses, a.lengths, a.starts)
            res[axis] = {"sweep": rows, "best": best}
        res["full_check"] = full_check(law, res["slew/theta2"]["best"], res["trolley/theta1"]["best"],
                                       [a.masses[0], a.masses[-1]], [a.lengths[0], a.lengths[-1]])
        out["laws"][law] = res
    jsonio.write(a.out, out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
