"""Friction integration: the IMEX Runge–Kutta scheme ARS(3,4,3), friction implicit.

The paper's friction, per actuated axis f(v) = f₁ tanh(f₂ v) + f₃|v|v, is
stiff: near v = 0 its slope f₁f₂ (2.9·10⁵ N·s/m on the trolley, 7.6·10⁴ on
the hoist) gives eigenvalues near −3·10⁴ s⁻¹ and −7·10⁴ s⁻¹.  While an axis
sticks or creeps its velocity sits on the slow manifold f(v) ≈ net force,
v ≈ atanh(F/f₁)/f₂; when the net force passes f₁ it breaks away within
microseconds.  Two things follow for a fixed step h = 1 ms.

- A splitting of friction from the smooth dynamics (what this replaced) puts
  the creep velocity off the manifold at first order; the position error then
  grows with time (3.5 cm after 5 s in closed loop at 1 ms).
- A linearly implicit (Rosenbrock) method linearises tanh at the step's start:
  at a breakaway that slope is f₁f₂ although friction saturates at f₁ after a
  few microseconds, so each breakaway loses an O(h) impulse (measured: 1e-4 m
  at 1 ms, first order down to dt = 0.1 ms).  Friction must be solved for, not
  linearised.

So the state y = (q, q̇, controller state) is split as y' = F_E(y) + F_I(y):
F_E the smooth dynamics without friction (and the controller, in continuous
mode), explicit; F_I = (0, −M(q)⁻¹ P f(Pᵀq̇), 0) the friction, implicit, P the
5×3 injection of the actuated axes (θs, x, l).  The scheme is ARS(3,4,3) of
Ascher, Ruuth & Spiteri (Appl. Numer. Math. 25, 1997, §2.7): third order, its
implicit part the L-stable, stiffly accurate 3-stage SDIRK (γ = 0.4359), whose
first column is zero, so friction is never evaluated at the step's start
(only at implicit stage velocities, i.e. after a breakaway or on the slow
manifold).  Stage i (i = 2, 3, 4; stage 1 is y_n):

    Z_i = y_n + h Σ_{j<i} ã_ij F_E(Y_j) + h Σ_{1<j<i} a_ij Φ_j,
    Y_i = Z_i + hγ Φ_i,   Φ_i = F_I(Y_i),
    y_{n+1} = y_n + h Σ_j b_j (F_E(Y_j) + Φ_j),

so a step costs 4 evaluations of F_E, as RK4, and 3 friction solves.  F_I
changes only velocities, so in stage i the positions and controller state are
explicit and the solve is for the three actuated velocities a = Pᵀq̇:

    a = b − c N f(a),   c = hγ,  b = Pᵀ Z_i,
    N = Pᵀ M⁻¹ P = [[1/S, 0, −x s2/S], [0, 1/m_t, −A/m_t],
                    [−x s2/S, −A/m_t, 1/m_c + (x s2)²/S + A²/m_t]]

(S = J + m_t x², A = sinθ1 cosθ2: the actuated block of M⁻¹ from the block
elimination of ``cranejax.plant.dynamics``).  ``NEWTON_ITERATIONS`` sweeps
solve it (fixed: batched, no branches).  N₀₁ = 0, so the slew and trolley
rows couple only to the hoist, and a sweep is nonlinear Gauss–Seidel–Newton in
that order: the hoist row's scalar Newton step, then the slew and trolley
rows' with the new hoist force (``_sweep``).  The last sweep returns the
forces of its own linearisation, f − D δ, D = diag f'(a), and the velocities
follow from them, a = b − c N f, so that the actuated rows of the momentum
balance hold exactly for the returned forces (no further tanh; the neglected
½f''δ² is below the scheme's error: closed-loop errors move by < 1 %, tests).
Each axis starts from the previous stage's velocity (on the slow manifold
that is all but the root) unless its residual is larger than half the Coulomb
level c N_ii f₁ (a breakaway or a stop), then from the Coulomb guess
sign(b)·y(|b| − c N_ii f₁), y the sliding root including f₃ (0 when the axis
sticks), on the concave side of the residual.  Each row's step is kept
between 0 and the row's right-hand side β_i = b_i − c Σ_{j≠i} N_ij f_j,
where its root lies (f odd and increasing): an unbracketed step from the
saturated branch can overshoot into the opposite one and cycle.
The swing velocities follow from M⁻¹P (c f) (``_swing_response``).
Cost: XLA:CPU makes one kernel per materialised row and materialises any
value it cannot fuse into all its consumers (a shared division or tanh, or a
cheap value also used through one), so the rows are written to share as
little as possible: no 3×3 solve, the swing rows from b − a instead of a
second division by S and m_t (``benchmarks/friction_cost.py`` measures it).
Every operation is elementwise on batch rows.  Derivatives: the converged
stage is differentiated by the implicit function theorem (a ``jax.custom_jvp``,
``_converged_stage_jvp``: one 3×3 block elimination with the residual's
Jacobian I + c N diag f'(a) per stage, linear in the tangents so that JAX
transposes it for reverse mode); the sweeps, brackets and starting guess are
never differentiated (tests: ``tests/test_friction_grad.py``).

Knee passages: a breakaway or a stop crosses tanh's knee faster than a step;
in continuous mode such a step is redone in ``passage_substeps(h)`` substeps
(``knee_passage``; the rollout's stage ``redo_knee_passages`` does it).
"""

from __future__ import annotations

import math
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from ..plant.dynamics import (
    _cargo_rows,
    _trig,
    acceleration_core,
    accelerations_from_core,
)
from ..plant.trig import rotate

#: Gauss–Seidel–Newton sweeps of each friction solve (the last one returns
#: the forces).  Every step is bracketed (``_bracketed_step``): without the
#: bracket a step from tanh's saturated branch beyond a root near its knee
#: can overshoot into the opposite branch and cycle.  With it, 3 sweeps give
#: the errors of 4 to 3 digits (docs/model.md §6, "Bracketing").
NEWTON_ITERATIONS = 3

#: Continuous mode: knee passages (docs/model.md §6, "Knee passages").  A
#: breakaway or a stop takes an axis through the knee of tanh, |f₂v| ≲ 3,
#: faster than a step (or, slowly, over several steps of its curved part);
#: taken in one step it leaves a velocity error that does not fall with dt.
#: So a step in which an axis's f₂v, clipped to ±``PASSAGE_CLIP`` (beyond it
#: tanh is 1 to 1e-4), changes faster than ``PASSAGE_THRESHOLD`` per
#: ``PASSAGE_REFERENCE_DT`` (0.25 per ms: by 0.25 in a 1 ms step, 0.0625 in
#: a 0.25 ms one; ``knee_passage``), and the step after it (the passage's
#: tail), is redone as ``passage_substeps(h)`` equal substeps:
#: ``PASSAGE_SUBSTEPS`` = 8 at 1 ms, 16 at 0.5 ms, 32 at 0.25 ms.  Growing as
#: 1/h, the substep is h²/(8 ms), so the passage error is second order in h
#: (a fixed count leaves it first order).  A rate, not a change per step, so
#: that a smaller dt redoes the same stretch of the trajectory, not less of
#: it.  Requirement (``benchmarks/friction_convergence.py --random 40``, 48
#: cases): every case reaches order ≥ 1.8 and a 1 ms error ≤ 1e-4; the
#: measured orders and the alternatives tried are in docs/model.md §6.
#: Sampled mode does not redo steps: there the batch's plant steps run in
#: lock-step under a held input.
PASSAGE_SUBSTEPS = 8
PASSAGE_REFERENCE_DT = 1e-3
PASSAGE_THRESHOLD = 0.25
PASSAGE_CLIP = 5.0


def passage_substeps(h: float) -> int:
    """Substeps of a redone knee-passage step of length ``h`` (s, static):
    ⌈``PASSAGE_SUBSTEPS`` · ``PASSAGE_REFERENCE_DT`` / h⌉, at least 1."""
    return max(1, math.ceil(PASSAGE_SUBSTEPS * PASSAGE_REFERENCE_DT / h - 1e-9))


def knee_passage(fr, dq_before, dq_after, h=PASSAGE_REFERENCE_DT):
    """Whether an actuated axis moves through its friction's knee between two
    velocities a step of ``h`` (s) apart: any |c(f₂ v_after) − c(f₂ v_before)|
    > ``PASSAGE_THRESHOLD`` · h / ``PASSAGE_REFERENCE_DT`` on the three
    actuated rows, c the clip to ±``PASSAGE_CLIP`` (``dq_*`` (5,) or (5, ...),
    rows first).  The slew's f₂ = 1 s/rad makes it never stiff and in
    practice never flagged."""
    clip = lambda i, v: jnp.clip(fr.f2[i] * v[i], -PASSAGE_CLIP, PASSAGE_CLIP)
    change = [jnp.abs(clip(i, dq_after) - clip(i, dq_before)) for i in range(3)]
    limit = PASSAGE_THRESHOLD * h / PASSAGE_REFERENCE_DT
    return (change[0] > limit) | (change[1] > limit) | (change[2] > limit)


def _tableau():
    """ARS(3,4,3): explicit Ã, implicit A (first column zero), weights b, γ.
    γ is the root of 6γ³ − 18γ² + 9γ − 1 in (1/3, 1/2) (L-stable SDIRK3);
    ã32 and ã42 = ã43 are the published values, ã42 solved again here so that
    the third-order coupling condition b·Ã·c = 1/6 holds to rounding."""
    g = 0.43586652150845899941601945119356
    b1, b2 = -1.5 * g * g + 4 * g - 0.25, 1.5 * g * g - 5 * g + 1.25
    imp = np.array([[0, 0, 0, 0], [0, g, 0, 0], [0, (1 - g) / 2, g, 0], [0, b1, b2, g]])
    c = imp.sum(axis=1)
    a32 = 0.3966543747
    w = (1 / 6 - b2 * a32 * c[1]) / (g * (c[1] + c[2]))
    exp = np.array([[0, 0, 0, 0], [g, 0, 0, 0], [c[2] - a32, a32, 0, 0], [1 - 2 * w, w, w, 0]])
    return exp.tolist(), imp.tolist(), imp[3].tolist(), g


EXPLICIT, IMPLICIT, WEIGHTS, GAMMA = _tableau()


def force_and_slope(fr, v):
    """Friction f(v) and its slope f'(v) = f₁f₂ sech²(f₂v) + 2f₃|v| on the
    three actuated velocity rows ``v`` (N or N·m; N·s/m or N·m·s/rad)."""
    t = [jnp.tanh(fr.f2[i] * v[i]) for i in range(3)]
    f = tuple(fr.f1[i] * t[i] + fr.f3[i] * jnp.abs(v[i]) * v[i] for i in range(3))
    d = tuple(fr.f1[i] * fr.f2[i] * (1.0 - t[i] * t[i]) + 2.0 * fr.f3[i] * jnp.abs(v[i]) for i in range(3))
    return f, d


def actuated_inverse_mass(params, q, trig):
    """N = Pᵀ M(q)⁻¹ P, the 3×3 actuated block of M⁻¹ (symmetric; rows)."""
    x = q[1]
    s1, _, s2, c2 = trig
    A, xs = s1 * c2, x * s2
    S = params.J + params.m_t * x * x
    return ((1.0 / S, 0.0, -xs / S),
            (0.0, 1.0 / params.m_t, -A / params.m_t),
            (-xs / S, -A / params.m_t, 1.0 / params.m_c + xs * xs / S + A * A / params.m_t))


def _swing_response(params, q, trig, dds, ddx, fc):
    """The swing rows (θ̈1, θ̈2) of M(q)⁻¹ P z for actuated forces z whose
    slew and trolley accelerations are ``dds``, ``ddx`` (the first two rows of
    M⁻¹Pz) and ``fc`` = z₂/m_c (the hoist force per cargo mass); no velocity,
    no gravity (the block elimination of ``cranejax.plant.dynamics``)."""
    x, l = q[1], q[2]
    s1, c1, s2, c2 = trig
    A, B = s1 * c2, c1 * c2
    r = (fc * A + l * s2 * dds - ddx, fc * s2 - (x + l * A) * dds, -fc * B)
    return _cargo_rows(q, trig, r)[1:]


def _nf_row(n, f, i):
    """Row i of N f, ``n`` = (N₀₀, N₀₂, N₁₁, N₁₂, N₂₂) (N₀₁ = 0)."""
    n00, n02, n11, n12, n22 = n
    return (n00 * f[0] + n02 * f[2], n11 * f[1] + n12 * f[2], n02 * f[0] + n12 * f[1] + n22 * f[2])[i]


def _residual_row(fr, n, b, c, a, f, i):
    """Row i of G(a) = a − b + c N f."""
    return a[i] - b[i] + c * _nf_row(n, f, i)


def _bracketed_step(fr, n, b, c, a, f, d, i):
    """Row i's Newton step δ, shortened so that the new iterate a_i − δ lies
    between 0 and β_i = b_i − c Σ_{j≠i} N_ij f_j: the row's root (the other
    rows held) lies there, f being odd and increasing.  Without the bracket a
    step from tanh's saturated branch beyond a root near its knee overshoots
    into the opposite branch and can cycle between the two."""
    beta = b[i] - c * (_nf_row(n, f, i) - n[2 * i] * f[i])
    new = a[i] - _residual_row(fr, n, b, c, a, f, i) / (1.0 + c * n[2 * i] * d[i])
    return a[i] - jnp.clip(new, jnp.minimum(beta, 0.0), jnp.maximum(beta, 0.0))


def _sweep(fr, n, b, c, a, forces=False):
    """One nonlinear Gauss–Seidel–Newton sweep: the hoist row first (its
    scalar Newton step with the slew and trolley at their current values),
    then the slew and trolley rows, which couple only to the hoist, with the
    new hoist velocity; every step bracketed (``_bracketed_step``).  With
    ``forces``, the forces the sweep's linearisation gives at the new
    iterate, f − D δ, instead."""
    f, d = force_and_slope(fr, a)
    d2 = _bracketed_step(fr, n, b, c, a, f, d, 2)
    a = [a[0], a[1], a[2] - d2]
    if forces:
        f = f[:2] + (f[2] - d[2] * d2,)
    else:
        f = f[:2] + (force_and_slope(fr, a)[0][2],)
    delta = [_bracketed_step(fr, n, b, c, a, f, d, i) for i in range(2)]
    if forces:
        return [f[i] - d[i] * delta[i] for i in range(2)] + [f[2]]
    return [a[i] - delta[i] for i in range(2)] + [a[2]]


def _newton(fr, n, b, c, a, iterations):
    """The Newton sweeps from the starting iterate ``a``: the actuated
    velocities a and the forces f of the last sweep's linearisation, with
    a = b − c N f exactly (module docstring)."""
    for _ in range(iterations - 1):
        a = _sweep(fr, n, b, c, a)
    # the last sweep returns the forces; the velocities follow from them
    f = _sweep(fr, n, b, c, a, forces=True)
    return [b[i] - c * _nf_row(n, f, i) for i in range(3)], f


def _converged_stage(fr, n, b, c, start, iterations):
    """(a, f): the actuated stage velocities and friction forces of the
    implicit stage a = b − c N f(a) (3 rows each), from the Newton sweeps
    started at ``start``.  Differentiated by the implicit function theorem
    (``_converged_stage_jvp``), never through the sweeps."""
    return _newton(fr, n, b, c, start, iterations)


_converged_stage = jax.custom_jvp(_converged_stage, nondiff_argnums=(5,))


def _is_zero(t):
    return type(t) is jax.custom_derivatives.SymbolicZero


def _add(*terms):
    """Sum of the terms that are not symbolic zeros (None if all are)."""
    terms = [t for t in terms if t is not None and not _is_zero(t)]
    return sum(terms[1:], terms[0]) if terms else None


def _force_parameter_tangent(fr, dfr, a):
    """ḟ_θ = ∂f/∂(f₁, f₂, f₃) · (ḟ₁, ḟ₂, ḟ₃) at the velocities ``a`` (3 rows):
    tanh(f₂a) ḟ₁ + f₁ a sech²(f₂a) ḟ₂ + |a| a ḟ₃ per axis (None when no
    friction parameter has a tangent)."""
    if all(_is_zero(t) for t in (dfr.f1, dfr.f2, dfr.f3)):
        return None
    out = []
    for i in range(3):
        t = jnp.tanh(fr.f2[i] * a[i])
        out.append(_add(None if _is_zero(dfr.f1) else t * dfr.f1[i],
                        None if _is_zero(dfr.f2) else fr.f1[i] * a[i] * (1.0 - t * t) * dfr.f2[i],
                        None if _is_zero(dfr.f3) else jnp.abs(a[i]) * a[i] * dfr.f3[i]))
    return out


def _nf_rows(n, f):
    """The three rows of N f for ``n`` = (N₀₀, N₀₂, N₁₁, N₁₂, N₂₂), whose
    entries may be symbolic zeros (None if all are)."""
    n00, n02, n11, n12, n22 = (None if _is_zero(x) else x for x in n)
    mul = lambda x, y: None if x is None else x * y
    rows = [_add(mul(n00, f[0]), mul(n02, f[2])), _add(mul(n11, f[1]), mul(n12, f[2])),
            _add(mul(n02, f[0]), mul(n12, f[1]), mul(n22, f[2]))]
    return None if all(r is None for r in rows) else rows


@partial(_converged_stage.defjvp, symbolic_zeros=True)
def _converged_stage_jvp(iterations, primals, tangents):
    """The tangent of the exact root of r(a) = a − b + c N f(a; θ) = 0 at the
    returned a (implicit function theorem):

        (I + c N D) ȧ = ḃ − ċ N f − c Ṅ f − c N ḟ_θ,   ḟ = D ȧ + ḟ_θ,

    D = diag f'(a) (> 0), ḟ_θ the tangent of f through its parameters
    (``_force_parameter_tangent``).  With N₀₁ = 0 the 3×3 solve is a block
    elimination: the slew and trolley rows in terms of the hoist's, then the
    hoist row's Schur complement, whose pivots are ≥ 1 (N is symmetric
    positive definite and D ≥ 0).  Linear in the tangents, so JAX transposes
    it for reverse mode; terms whose tangent is a symbolic zero are left out;
    the starting iterate's tangent is ignored (the root does not depend on it)."""
    fr, n, b, c, start = primals
    dfr, dn, db, dc, _ = tangents
    a, f = _converged_stage(fr, n, b, c, start, iterations)
    # the tangent reads the root through a barrier: without it XLA:CPU fuses
    # the sweeps into every tangent kernel that reads a (it has no
    # multi-output fusion), and recomputes them there
    a_root, f_root = jax.lax.optimization_barrier((a, f))
    _, d = force_and_slope(fr, a_root)
    f_theta = _force_parameter_tangent(fr, dfr, a_root)
    nf = None if _is_zero(dc) else [dc * x for x in _nf_rows(n, f_root)]
    dnf = None if all(_is_zero(x) for x in dn) else _nf_rows(dn, f_root)
    nft = None if f_theta is None else _nf_rows(n, [jnp.zeros_like(a[i]) if t is None else t
                                                    for i, t in enumerate(f_theta)])
    inner = [_add(None if dnf is None else dnf[i], None if nft is None else nft[i]) for i in range(3)]
    r = []
    for i in range(3):
        r.append(_add(None if _is_zero(db[i]) else db[i], None if nf is None else -nf[i],
                      None if inner[i] is None else -c * inner[i]))
    r = [jnp.zeros_like(a[i]) if x is None else x for i, x in enumerate(r)]
    n00, n02, n11, n12, n22 = n
    cd = [c * di for di in d]
    p0, p1 = 1.0 + n00 * cd[0], 1.0 + n11 * cd[1]
    w0, w1 = n02 * cd[0] / p0, n12 * cd[1] / p1  # row 2's multipliers of rows 0 and 1
    pivot = 1.0 + cd[2] * (n22 - w0 * n02 - w1 * n12)
    da2 = (r[2] - w0 * r[0] - w1 * r[1]) / pivot
    da = [(r[0] - n02 * cd[2] * da2) / p0, (r[1] - n12 * cd[2] * da2) / p1, da2]
    df = [d[i] * da[i] if f_theta is None or f_theta[i] is None else d[i] * da[i] + f_theta[i] for i in range(3)]
    return (a, f), (da, df)


def solve_friction(params, q, trig, z, c, guess, guess_force=None, barrier=lambda t: t, iterations=NEWTON_ITERATIONS):
    """The velocities v (5 rows) with v = z − c M(q)⁻¹ P f(Pᵀv): one implicit
    friction stage of length c (s) from the explicit velocities ``z``, by
    Newton's method on the actuated three (module docstring), started per axis
    from ``guess`` (the previous stage's actuated velocities, 3 rows) or the
    Coulomb guess; ``guess_force``: f(guess) if the caller has it (3 rows).
    Returns v, Φ = (v − z)/c (the friction's accelerations, 5 rows) and f(Pᵀv)
    (linearised from the last iterate as the Newton step is, so that the
    actuated rows of v = z − c M⁻¹P f hold exactly for the returned f).
    ``barrier`` materialises N and the starting guess.

    Derivatives (forward and reverse) are those of the exact root, by the
    implicit function theorem (``_converged_stage_jvp``): the starting guess
    and the sweeps are not differentiated (the guess under ``stop_gradient``),
    so a gradient costs one 3×3 elimination per stage instead of the sweeps'
    derivatives.  They differ from the derivatives of the sweeps as written by
    the order of the Newton residual."""
    fr = params.friction
    n = actuated_inverse_mass(params, q, trig)
    b = z[:3]
    a = []
    for i in range(3):
        kappa = c * n[i][i]
        # the sliding root of a + κ(f₁ + f₃ a) a = |b| (0 when the axis sticks)
        y = jnp.maximum(jnp.abs(b[i]) - kappa * fr.f1[i], 0.0)
        coulomb = jnp.sign(b[i]) * 2.0 * y / (1.0 + jnp.sqrt(1.0 + 4.0 * kappa * fr.f3[i] * y))
        g = guess[i]
        fg = force_and_slope(fr, guess)[0][i] if guess_force is None else guess_force[i]
        res = jnp.abs(g - b[i] + kappa * fg)
        a.append(jnp.where(res <= 0.5 * kappa * fr.f1[i], g, coulomb))
    # materialise N's five distinct entries once (N is symmetric, N₀₁ = 0)
    n, a = barrier(((n[0][0], n[0][2], n[1][1], n[1][2], n[2][2]), jax.lax.stop_gradient(a)))
    a, f = _converged_stage(fr, n, b, c, a, iterations)
    # the swing velocities from the same forces: M⁻¹P (c f) has the rows
    # b − a (slew, trolley) and c f₂/m_c (hoist force per cargo mass)
    resp = _swing_response(params, q, trig, b[0] - a[0], b[1] - a[1], c * f[2] * (1.0 / params.m_c))
    v = tuple(a) + (z[3] - resp[0], z[4] - resp[1])
    return v, tuple((vi - zi) / c for vi, zi in zip(v, z)), f


def _axpy_tree(y, terms):
    """y + Σ (coefficient, pytree) on pytrees, zero coefficients skipped."""
    terms = [(c, t) for c, t in terms if c != 0.0]
    if not terms:
        return y
    return jax.tree.map(lambda yi, *ts: yi + sum(c * t for (c, _), t in zip(terms, ts)), y, *[t for _, t in terms])


def imex_step(explicit, implicit, y, h):
    """One ARS(3,4,3) step of length ``h`` of y' = F_E(y) + F_I(y) on a tuple
    ``y`` = (q, q̇, ...) of pytrees whose F_I changes only y[1].

    ``explicit(Y)`` returns F_E(Y) (shaped like ``y``); ``implicit(Z, c, Y')``
    returns (Y, Φ): the stage Y = Z + c·(0, Φ, 0…) with Φ = F_I(Y)[1], Y' the
    previous stage (a starting guess)."""
    E, Phi, yi = [explicit(y)], [], y
    for i in range(1, 4):
        z = _axpy_tree(y, [(h * EXPLICIT[i][j], E[j]) for j in range(i)])
        z = z[:1] + (_axpy_tree(z[1], [(h * IMPLICIT[i][j + 1], Phi[j]) for j in range(i - 1)]),) + z[2:]
        yi, phi = implicit(z, h * GAMMA, yi)
        Phi.append(phi)
        E.append(explicit(yi))
    out = _axpy_tree(y, [(h * WEIGHTS[j], E[j]) for j in range(4)])
    return out[:1] + (_axpy_tree(out[1], [(h * WEIGHTS[j + 1], Phi[j]) for j in range(3)]),) + out[2:]


def _rematerialised(step):
    """``step`` under ``jax.checkpoint`` with nothing saved: reverse mode
    keeps only a step's inputs and runs the step again inside the backward
    pass.  Measured (``benchmarks/friction_grad.py``, 2 × 1 s): without it,
    JAX's linearisation of an IMEX step keeps 472 residual rows, which the
    period's backward pass stacks (one copy kernel each) and reads back; the
    recomputation costs less than that traffic (gradient best call 0.134 →
    0.066 s, compile 39 → 26 s, peak RSS 1.17 → 0.91 GB).  Forward values
    and forward-mode derivatives are unchanged (``jax.checkpoint`` is the
    identity for them)."""
    return jax.checkpoint(step, policy=jax.checkpoint_policies.nothing_saveable, prevent_cse=False)


def imex_plant_step_rows(params, q, dq, u, h, barrier=lambda t: t):
    """One ARS(3,4,3) step of length ``h`` (s) of the plant with friction,
    M(q) q̈ + h(q, q̇) = U − P f(Pᵀq̇), the actuator input ``u`` (3 rows)
    held.  ``q``, ``dq``: 5-tuples of rows.  The stage sines/cosines are the
    step's exact ones rotated by the stage offsets (``cranejax.plant.trig.rotate``);
    ``barrier`` materialises each stage's trig and acceleration core.
    Rematerialised in reverse mode (``_rematerialised``)."""
    return _rematerialised(partial(_imex_plant_step_rows, h=h, barrier=barrier))(params, q, dq, u)


def _imex_plant_step_rows(params, q, dq, u, h, barrier):
    trig0 = barrier(_trig(q))
    memo = [q, trig0]  # the last positions' trig: a stage's solve and F_E share it

    def trig(qs):
        if qs is not memo[0]:
            memo[:] = qs, barrier(rotate(trig0, qs[3] - q[3], qs[4] - q[4]))
        return memo[1]

    def explicit(y):
        qs, vs = y
        ts = trig(qs)
        core = barrier(acceleration_core(params, qs, vs, u, ts))
        return tuple(vs), accelerations_from_core(qs, ts, core)

    last = [None]  # f at the previous stage's velocities

    def implicit(z, c, prev):
        v, _, f = solve_friction(params, z[0], trig(z[0]), z[1], c, prev[1][:3], last[0], barrier)
        # one barrier for the stage's velocities and forces; Φ = (v − z)/c is
        # cheap enough to recompute in each consumer
        # (f only seeds the next stage's starting guess: no derivative)
        v, last[0] = barrier((v, jax.lax.stop_gradient(f)))
        return (z[0], v), tuple((vi - zi) / c for vi, zi in zip(v, z[1]))

    return imex_step(explicit, implicit, (tuple(q), tuple(dq)), h)


def closed_loop_step(rates, params, y, h):
    """One ARS(3,4,3) step of the continuous closed loop y = (q (5,), q̇ (5,),
    controller state); ``rates(y)`` is its right-hand side without friction.
    Rematerialised in reverse mode (``_rematerialised``)."""
    return _rematerialised(partial(_closed_loop_step, rates, h=h))(params, y)


def _closed_loop_step(rates, params, y, h):
    rows = lambda v: tuple(v[..., i] for i in range(v.shape[-1]))

    last = [None]  # f at the previous stage's velocities

    def implicit(z, c, prev):
        qr = rows(z[0])
        v, phi, last[0] = solve_friction(params, qr, _trig(qr), rows(z[1]), c, rows(prev[1])[:3], last[0])
        return (z[0], jnp.stack(v, axis=-1)) + tuple(z[2:]), jnp.stack(phi, axis=-1)

    return imex_step(rates, implicit, tuple(y), h)
