"""Trigonometry shared by the integrators: the swing angles' sines and cosines
at a stage, rotated from the step's exact ones by angle addition (polynomials
instead of sin/cos), and the rotation's cotangent rule.  The frictionless RK4
step (``cranejax.sim.integrate``) and the friction IMEX step
(``cranejax.sim.friction``) both use it."""

from __future__ import annotations

import jax.numpy as jnp


def sin_vers(d):
    """(sin d, 1 − cos d) by their Taylor series in Horner form, to degree
    13/14 in float64 and 9/10 in float32: exact to rounding for |d| ≤ 0.5."""
    d2 = d * d
    n = 6 if jnp.finfo(d.dtype).bits > 32 else 4
    s, v = 1.0, 1.0
    for k in range(n, 0, -1):  # sin: ratios d²/((2k)(2k+1)), vers: d²/((2k+1)(2k+2))
        s = 1.0 - d2 / ((2 * k) * (2 * k + 1)) * s
        v = 1.0 - d2 / ((2 * k + 1) * (2 * k + 2)) * v
    return d * s, 0.5 * d2 * v


def rotate(trig, d1, d2):
    """``cranejax.plant.dynamics._trig`` at (θ1 + d1, θ2 + d2) from ``trig`` at (θ1, θ2), by angle
    addition: sin(θ+d) = sin θ + (cos θ sin d − sin θ vers d), and likewise
    for cos.  Used for the RK4 stages, whose swing angles differ from the
    step's start by d = (h/2 or h)·θ̇_stage: polynomials instead of 12 of
    the 16 sin/cos evaluations of a step (XLA:CPU's sin/cos cost ~20 flops
    each).  Exact to rounding while |d| ≤ 0.5 rad, i.e. swing rates below
    0.5/dt (500 rad/s at dt = 1 ms); the start of every step uses exact sin/cos,
    so nothing accumulates."""
    s1, c1, s2, c2 = trig
    sa, va = sin_vers(d1)
    sb, vb = sin_vers(d2)
    return s1 + (c1 * sa - s1 * va), c1 - (c1 * va + s1 * sa), s2 + (c2 * sb - s2 * vb), c2 - (c2 * vb + s2 * sb)


def rotate_vjp(trig, d1, d2, g):
    """Cotangents (trig, d1, d2) of ``rotate(trig, d1, d2)`` for output
    cotangents ``g`` (4 rows); uses d sin d = cos d = 1 − vers d and
    d vers d = sin d."""
    s1, c1, s2, c2 = trig
    sa, va = sin_vers(d1)
    sb, vb = sin_vers(d2)
    gs1, gc1, gs2, gc2 = g
    g_trig = (gs1 * (1 - va) - gc1 * sa, gs1 * sa + gc1 * (1 - va), gs2 * (1 - vb) - gc2 * sb, gs2 * sb + gc2 * (1 - vb))
    g_sa, g_va = gs1 * c1 - gc1 * s1, -(gs1 * s1 + gc1 * c1)
    g_sb, g_vb = gs2 * c2 - gc2 * s2, -(gs2 * s2 + gc2 * c2)
    return g_trig, g_sa * (1 - va) + g_va * sa, g_sb * (1 - vb) + g_vb * sb
