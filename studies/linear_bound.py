"""How fast can the paper's control structure damp the swing?  A linear bound.

The law of eqs. (10)–(12) never measures θ1 or θ2: swing is damped only
through the reaction of the cargo on the jib (θ2, tangential) and on the
trolley (θ1, radial), which the virtual filter of each axis can shape.  About
the target at rest the plant splits into slew–θ2 and trolley–θ1 pairs
(``cranejax.linearise``, the project's own linearisation); closing each with
the axis's law

    u = −k_p q + k_v1 (q_v − q),   m_v q̈_v + φ q̇_v + (k_v1 + k_v2) q_v = k_v1 q

gives a 6-state linear loop whose slowest eigenvalue sets the swing's decay
rate σ (amplitude ∝ e^{−σt}).  ``robust_rate`` maximises, over the five gains
of one axis (log-parameters, Nelder–Mead from many starts), the *worst*
σ over a set of cargo masses and cable lengths: an upper estimate of what any
gains of this structure achieve robustly (continuous time; 5 ms sampling only
lowers it).  With the robust Exp. 1 task (m_c 0.5–3 kg, l ≈ l_d ± 3 cm) the
tangential swing cannot decay faster than σ ≈ 0.2 s⁻¹, i.e. a 15° initial
θ2 is still ≈ 2° after 10 s: the "< 0.5° residual after 10 s in 95 % of the
scenarios" target is out of reach for this law whatever the mass estimator.

    python -m studies.linear_bound --gains out/tune_exp1/best_gains.json --out docs/tuning/linear_bound.json

``closed_loop`` and ``robust_rate`` also take the swing term of the laws of
``cranejax.control.swing`` (``k_swing`` or ``lam``, ``TERMS``) and an optional
gain box (``GAIN_BOX``); ``studies.swing_bound`` sweeps them.
"""

from __future__ import annotations

import argparse
import json
import math
import sys

import numpy as np

import cranejax
from cranejax.common import cache, jsonio

AXES = {"slew/theta2": (0, 4), "trolley/theta1": (1, 3)}


def subsystem(m_c, l, target=(math.pi / 4, 0.5, 0.5), axis="slew/theta2"):
    """(K, b): q̈ = K q + b u for q = (actuated, swing) about the target (l_d = l)."""
    params = cranejax.CraneParams(m_c=float(m_c))
    A, B = cranejax.linearise(params, (target[0], target[1], float(l)))
    a, s = AXES[axis]
    K = A[5:, :5][np.ix_([a, s], [a, s])]
    b = B[5:][[a, s], a]
    return K, b


def closed_loop(K, b, kp, kv1, kv2, phi, mv, k_swing=0.0, lam=0.0):
    """6×6 matrix of the loop (q_a, q_s, q̇_a, q̇_s, q_v, ξ) about the target.

    The axis law, with the swing coordinate q_s (θ2 for the slew, θ1 for the
    trolley) entering as in ``cranejax.control.swing``::

        χ = q_a + lam·q_s                   (enhanced coupling; lam = 0: the paper's)
        u = −k_p χ + k_v1 (q_v − χ) + k_swing·q_s      (swing feedback: k_swing)
        m_v q̈_v + φ q̇_v + (k_v1 + k_v2) q_v = k_v1 χ   (filter input χ, eq. 6)
    """
    A = np.zeros((6, 6))
    A[0, 2] = A[1, 3] = 1.0
    # q̈ = K q + b u,  u = −(kp + kv1)(q_a + lam q_s) + kv1 q_v + k_swing q_s
    A[2:4, 0:2] = K
    A[2:4, 0] += b * (-(kp + kv1))
    A[2:4, 1] += b * (-(kp + kv1) * lam + k_swing)
    A[2:4, 4] += b * kv1
    A[4, 4] = -phi / mv
    A[4, 5] = 1.0 / mv
    A[5, 4] = -(kv1 + kv2)
    A[5, 0] = kv1
    A[5, 1] = kv1 * lam
    return A


def decay_rate(gains5, cases, axis=None, **term):
    """min over cases of −max Re λ (s⁻¹) for gains5 = (kp, kv1, kv2, φ, m_v)
    and the swing term (``k_swing=`` or ``lam=``, see ``closed_loop``)."""
    worst = math.inf
    for K, b in cases:
        ev = np.linalg.eigvals(closed_loop(K, b, *gains5, **term))
        worst = min(worst, -float(np.max(ev.real)))
    return worst


def cases_for(masses, lengths, axis):
    return [subsystem(m, l, axis=axis) for m in masses for l in lengths]


#: The swing term of each law in ``closed_loop`` (None: the paper's structure).
TERMS = {"proposed": None, "swing_feedback": "k_swing", "enhanced_coupling": "lam"}
#: Spread of the random starts of a free swing term (N·m/rad or N/rad; rad/rad or m/rad).
TERM_SCALE = {"k_swing": 5.0, "lam": 0.5}
_NM = {"maxiter": 6000, "xatol": 1e-7, "fatol": 1e-9}
#: A practical box for the five axis gains (kp, kv1, kv2, φ, m_v) — kp, kv1 as the
#: tuning configs' upper bounds — for ``robust_rate(..., bounded=True)``: without
#: it the swing laws' optimum runs off to degenerate gains (m_v → 0, k_v1 → 3·10⁴).
GAIN_BOX = np.log([[1.0, 1.0, 1e-2, 1e-1, 1e-2], [2000.0, 5000.0, 1e3, 1e3, 1e2]])


def robust_rate(masses, lengths, axis, starts=40, seed=0, law="proposed", term=None, x0=None, bounded=False):
    """(best worst-case σ, its gains5, its swing term) by multi-start
    Nelder–Mead in log-gains (and the signed swing term of ``law``).

    law: a key of ``TERMS``; term: the swing term held fixed at this value
    (None: searched too; ignored for "proposed"); x0: optional extra start
    (log-gains, or log-gains + term), e.g. the optimum of a neighbouring term;
    bounded: keep the gains in ``GAIN_BOX`` (log-gains clipped)."""
    from scipy.optimize import minimize

    cases = cases_for(masses, lengths, axis)
    name = TERMS[law]
    free_term = name is not None and term is None

    def unpack(p):
        g5 = np.exp(np.clip(p[:5], *GAIN_BOX) if bounded else p[:5])
        if name is None:
            return g5, {}
        return g5, {name: p[5] if free_term else term}

    rng = np.random.default_rng(seed)

    def f(p):
        g5, kw = unpack(p)
        return -decay_rate(g5, cases, **kw)

    best = None
    tries = [] if x0 is None else [np.asarray(x0, float)[: 6 if free_term else 5]]
    for _ in range(starts):
        x = np.log([100.0, 50.0, 5.0, 10.0, 1.0]) + rng.normal(0.0, 1.5, 5)
        tries.append(np.append(x, rng.normal(0.0, TERM_SCALE[name])) if free_term else x)
    for x in tries:
        r = minimize(f, x, method="Nelder-Mead", options=_NM)
        r = minimize(f, r.x, method="Nelder-Mead", options=_NM)
        if best is None or r.fun < best.fun:
            best = r
    g5, t = unpack(best.x)
    return -float(best.fun), g5, (None if name is None else float(t[name]))


def axis_gains(gains, i):
    d = gains.to_dict()
    return tuple(float(d[f][i]) for f in ("kp", "kv1", "kv2", "phi", "mv"))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m studies.linear_bound", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--gains", nargs="*", default=[], metavar="LABEL=FILE.json", help="gain sets to rate")
    p.add_argument("--masses", nargs="+", type=float, default=[0.5, 0.8, 1.2, 2.0, 3.0])
    p.add_argument("--lengths", nargs="+", type=float, default=[0.47, 0.5, 0.53])
    p.add_argument("--starts", type=int, default=40)
    p.add_argument("--out", required=True)
    a = p.parse_args(argv)
    cache.start(p.prog, p.error)  # the persistent compilation cache, as every command line
    out = {"masses": a.masses, "lengths": a.lengths, "axes": {}}
    sets = {"paper": cranejax.PAPER_GAINS}
    for item in a.gains:
        label, _, path = item.partition("=")
        sets[label] = cranejax.load_controller(path).gains  # a gains file or a tuner's controller file
    for axis, (i, _) in AXES.items():
        rate, g5, _ = robust_rate(a.masses, a.lengths, axis, a.starts)
        per_mass = {}
        for m in a.masses:
            r1, g1, _ = robust_rate([m], a.lengths, axis, max(8, a.starts // 4), seed=1)
            per_mass[str(m)] = {"rate": r1, "gains": dict(zip(("kp", "kv1", "kv2", "phi", "mv"), map(float, g1)))}
        rated = {lab: {str(m): decay_rate(axis_gains(g, i), cases_for([m], [0.5], axis), axis) for m in a.masses}
                 for lab, g in sets.items()}
        out["axes"][axis] = {
            "robust_rate": rate, "robust_gains": dict(zip(("kp", "kv1", "kv2", "phi", "mv"), map(float, g5))),
            "residual_after_10s_of_15deg": 15.0 * math.exp(-10.0 * rate),
            "best_rate_per_mass": per_mass, "rate_of_gain_sets_at_l_0.5": rated,
        }
        print(axis, json.dumps(out["axes"][axis]["robust_rate"]), json.dumps(rated), flush=True)
    jsonio.write(a.out, out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
