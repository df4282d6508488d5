"""Closed-form equations of motion (fast path), equal to the Lagrangian ones.

Derivation (kept short; ``_lagrangian`` is the reference and the tests check
equality to 1e-12 in float64).  Write the cargo position in the rotating jib
frame (e_r, e_t, e_z) as p = (ρ, η, ζ) with

    ρ = x + l s1 c2,   η = l s2,   ζ = −l c1 c2      (s1 = sin θ1, c2 = cos θ2, ...)

Its inertial acceleration in that frame is

    a = (ρ̈ − 2η̇θ̇s − ηθ̈s − ρθ̇s²,  η̈ + 2ρ̇θ̇s + ρθ̈s − ηθ̇s²,  ζ̈).

For a point mass, Lagrange's equations are Q = Jᵀ m a with J = ∂p/∂q in the
rotating frame (the θs column is (−η, ρ, 0)).  Splitting a = J q̈ + a_b with
a_b the acceleration at q̈ = 0 gives M = Σ m Jᵀ J (+ J on θs) and the bias
h = Σ m Jᵀ (a_b + g e_z).  The trolley is the same with p = (x, 0, 0).

The cargo block of M, coordinates (l, θ1, θ2), is diagonal,
m_c·diag(1, l²c2², l²), because the three columns of ∂p/∂(l, θ1, θ2) are
orthogonal.  Those columns also span R³ (for l·c2 ≠ 0), so the Schur
complement of that block is exactly diag(J + m_t x², m_t): with the cargo free,
slew and trolley feel only the jib and the trolley.  ``forward_dynamics`` uses
this block elimination instead of a dense 5×5 solve, carried through to the
"cable-force" form of ``accelerations`` (the cargo's acceleration is the cable
force along the cable), about 90 flops and 4 divisions per evaluation.

For the simulator's hot path the functions take tuples of rows (one array per
coordinate, the batch along it): ``accelerations`` (with the sines and
cosines supplied by the integrator), ``acceleration_core`` (the part worth
materialising once per RK4 stage) and the hand-written adjoint
``accelerations_vjp``.

Corrections to the paper's appendices (docs/model.md §3, #paper-errors): the
hoist gravity term is −m_c g c1 c2, M₂₃ = m_c s1 c2, eq. (54) gains
+2 m_c l l̇ θ̇2, and eq. (51)'s lost dots are restored (with the rest of the
θ̇s-coupling as derived here).
"""

from __future__ import annotations

import jax.numpy as jnp

from .params import CraneParams


def _identity(tree):
    return tree


def _rows(v, n):
    """``v`` as a tuple of its ``n`` components: an array of shape (..., n) is
    split along its last axis; a tuple/list of arrays is passed through.  The
    simulator's hot path works on such tuples of batch rows (structure of
    arrays), the public functions on arrays."""
    if isinstance(v, (tuple, list)):
        return tuple(v)
    return tuple(v[..., i] for i in range(n))


def _trig(q):
    """(sin θ1, cos θ1, sin θ2, cos θ2) of positions ``q`` (rows)."""
    return jnp.sin(q[3]), jnp.cos(q[3]), jnp.sin(q[4]), jnp.cos(q[4])


def _cargo_jacobian(q, trig):
    """Columns of ∂(ρ, η, ζ)/∂q in the rotating frame: five 3-tuples."""
    x, l = q[1], q[2]
    s1, c1, s2, c2 = trig
    rho, eta, zeta = x + l * s1 * c2, l * s2, -l * c1 * c2
    zero, one = jnp.zeros_like(x), jnp.ones_like(x)
    return (
        (-eta, rho, zero),  # θs
        (one, zero, zero),  # x
        (s1 * c2, s2, -c1 * c2),  # l
        (l * c1 * c2, zero, l * s1 * c2),  # θ1
        (-l * s1 * s2, l * c2, l * c1 * s2),  # θ2
    ), (rho, eta, zeta)


def _dot3(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def mass_matrix(params: CraneParams, q):
    """Inertia matrix M(q), kg / kg·m / kg·m², symmetric positive definite for
    l·cosθ2 ≠ 0.  ``q``: shape (..., 5) (or 5 rows of shape (...), with
    ``params`` scalar or of that shape); returns shape (..., 5, 5), the layout
    of the public ``cranejax.mass_matrix``."""
    q = _rows(q, 5)
    cols, _ = _cargo_jacobian(q, _trig(q))
    m_c, m_t, x = params.m_c, params.m_t, q[1]
    rows = [[m_c * _dot3(cols[i], cols[j]) for j in range(5)] for i in range(5)]
    rows[0][0] = rows[0][0] + params.J + m_t * x * x
    rows[1][1] = rows[1][1] + m_t
    return jnp.stack([jnp.stack(jnp.broadcast_arrays(*r), axis=-1) for r in rows], axis=-2)


def _cargo_bias_acceleration(q, dq, trig, p):
    """Rotating-frame cargo acceleration at q̈ = 0, m/s², a 3-tuple."""
    l = q[2]
    ds, dx, dl, dt1, dt2 = dq
    s1, c1, s2, c2 = trig
    rho, eta, _ = p
    drho = dx + dl * s1 * c2 + l * c1 * c2 * dt1 - l * s1 * s2 * dt2
    deta = dl * s2 + l * c2 * dt2
    rho_b = 2 * dl * (c1 * c2 * dt1 - s1 * s2 * dt2) - l * (s1 * c2 * (dt1 * dt1 + dt2 * dt2) + 2 * c1 * s2 * dt1 * dt2)
    eta_b = 2 * dl * c2 * dt2 - l * s2 * dt2 * dt2
    zeta_b = 2 * dl * (s1 * c2 * dt1 + c1 * s2 * dt2) + l * (c1 * c2 * (dt1 * dt1 + dt2 * dt2) - 2 * s1 * s2 * dt1 * dt2)
    return (
        rho_b - 2 * deta * ds - rho * ds * ds,
        eta_b + 2 * drho * ds - eta * ds * ds,
        zeta_b,
    )


def _bias(params: CraneParams, q, dq, trig):
    cols, p = _cargo_jacobian(q, trig)
    a = _cargo_bias_acceleration(q, dq, trig, p)
    a = (a[0], a[1], a[2] + params.g)  # gravity enters as an upward acceleration of the frame
    h = [params.m_c * _dot3(c, a) for c in cols]
    x, ds, dx = q[1], dq[0], dq[1]
    # trolley: p = (x, 0, 0), a_b = (−x θ̇s², 2 ẋ θ̇s, 0); columns θs = (0, x, 0), x = (1, 0, 0)
    h[0] = h[0] + params.m_t * x * 2 * dx * ds
    h[1] = h[1] - params.m_t * x * ds * ds
    return h, cols


def bias_forces(params: CraneParams, q, dq):
    """h(q, q̇) = C(q, q̇) q̇ + G(q), N / N·m.  q, dq: shape (..., 5); returns
    shape (..., 5), as the public ``cranejax.bias_forces``."""
    q, dq = _rows(q, 5), _rows(dq, 5)
    h, _ = _bias(params, q, dq, _trig(q))
    return jnp.stack(h, axis=-1)


def _acceleration_terms(params: CraneParams, q, dq, u, trig):
    """The closed form of ``accelerations`` up to r = (r0, r1, r2) (below),
    with its named intermediates (a dict), shared by the forward evaluation
    and the hand-written adjoint."""
    x, l = q[1], q[2]
    ds, dx, dl, d1, d2 = dq
    s1, c1, s2, c2 = trig
    A, B, C, D = s1 * c2, c1 * c2, s1 * s2, c1 * s2
    rho, eta = x + l * A, l * s2  # cargo position in the jib frame (ρ, η)
    drho = dx + dl * A + l * (B * d1 - C * d2)
    deta = dl * s2 + l * c2 * d2
    w, p12 = d1 * d1 + d2 * d2, d1 * d2
    e1, e2 = B * d1 - C * d2, A * w + 2 * D * p12
    e3, e4 = A * d1 + D * d2, B * w - 2 * C * p12
    # cargo acceleration at q̈ = 0 in the rotating frame, a_b (see _cargo_bias_acceleration)
    a0 = 2 * dl * e1 - l * e2 - 2 * deta * ds - rho * ds * ds
    a1 = 2 * dl * c2 * d2 - l * s2 * d2 * d2 + 2 * drho * ds - eta * ds * ds
    a2 = 2 * dl * e3 + l * e4
    m_t = params.m_t
    S = params.J + m_t * x * x
    dds = (u[0] - u[2] * x * s2 - 2 * m_t * x * dx * ds) / S
    ddx = (u[1] - u[2] * A + m_t * x * ds * ds) / m_t
    f = u[2] / params.m_c
    # r = α − a_b − g e_z − J_θs θ̈s − J_x ẍ with α = f ĉ, ĉ = J_l = (A, s2, −B)
    r0 = f * A - a0 + eta * dds - ddx
    r1 = f * s2 - a1 - rho * dds
    r2 = -f * B - a2 - params.g
    return locals()


def _cargo_rows(q, trig, r):
    """(l̈, θ̈1, θ̈2) = (J_l·r, J_θ1·r / (l²c2²), J_θ2·r / l²) with
    J_l = (A, s2, −B), J_θ1 = l (B, 0, A), J_θ2 = l (−C, c2, D)."""
    l = q[2]
    s1, c1, s2, c2 = trig
    A, B, C, D = s1 * c2, c1 * c2, s1 * s2, c1 * s2
    r0, r1, r2 = r
    return A * r0 + s2 * r1 - B * r2, (B * r0 + A * r2) / (l * c2 * c2), (c2 * r1 + D * r2 - C * r0) / l


def acceleration_core(params: CraneParams, q, dq, u, trig):
    """(θ̈s, ẍ, r0, r1, r2): the slew and trolley accelerations and the
    residual acceleration r of ``accelerations``, from which the cargo rows
    follow cheaply (``_cargo_rows``).  The integrator materialises these five
    rows once per stage (they hold all the work) and keeps them for the
    adjoint."""
    t = _acceleration_terms(params, q, dq, u, trig)
    return t["dds"], t["ddx"], t["r0"], t["r1"], t["r2"]


def accelerations_from_core(q, trig, core):
    """The five accelerations from ``acceleration_core``'s rows."""
    return (core[0], core[1]) + _cargo_rows(q, trig, core[2:])


def accelerations(params: CraneParams, q, dq, u, trig=None):
    """q̈ as a 5-tuple of rows, from rows ``q``, ``dq`` (5 each) and ``u`` (3),
    optionally with ``trig`` = ``_trig(q)`` supplied by the caller (the
    integrator computes the sines and cosines once per stage and shares them).

    The block elimination of the module docstring, carried to the end.  The
    cargo's three equations, J_bᵀ m_c (J q̈ + a_b + g e_z) = (F_l, 0, 0), with
    J_b = ∂p/∂(l, θ1, θ2) invertible and J_bᵀ J_b = diag(1, l²c2², l²), say
    that the cargo's acceleration (gravity included) is the cable force along
    the cable, α := J q̈ + a_b + g e_z = (F_l/m_c) ĉ with ĉ = J_l (a unit
    vector).  Substituting α into the slew and trolley equations
    (J_aᵀ m_c α + S q̈_a + trolley bias = u_a, S = diag(J + m_t x², m_t),
    J_θs·ĉ = x s2, J_x·ĉ = s1 c2):

        θ̈s = (τs − F_l x s2 − 2 m_t x ẋ θ̇s) / (J + m_t x²)
        ẍ  = (Fx − F_l s1 c2 + m_t x θ̇s²) / m_t

    and the cargo coordinates from r = α − a_b − g e_z − J_θs θ̈s − J_x ẍ:
    (l̈, θ̈1, θ̈2) = (J_l·r, J_θ1·r / (l²c2²), J_θ2·r / l²).  About 90 flops
    and 4 divisions, exact in exact arithmetic (tests: equal to the
    Lagrangian to 1e-12 in float64).  For speed the slew and trolley rows do
    not depend on the cargo's bias accelerations at all, so XLA fuses them
    into small kernels.  ``accelerations_vjp`` is its adjoint.
    """
    trig = _trig(q) if trig is None else trig
    return accelerations_from_core(q, trig, acceleration_core(params, q, dq, u, trig))


def accelerations_vjp(params: CraneParams, q, dq, u, trig, g, core=None, barrier=_identity):
    """Hand-written reverse-mode derivative of ``accelerations``: for the
    output cotangents ``g`` (5 rows) returns the cotangents

        ((x, l), dq (5 rows), u (3 rows), trig (4 rows), (m_c, m_t, J, g))

    (θs, θ1, θ2 enter only through ``trig``).  ``core``: the stage's
    ``acceleration_core`` rows if the caller kept them (else recomputed).
    Equal to ``jax.vjp`` of ``accelerations`` to rounding (tested); written
    out because XLA:CPU evaluates the generic transposed program as hundreds
    of small kernels that each recompute shared terms, which made a gradient
    cost 8× a forward run.  Each line below is the chain rule through one
    line of ``_acceleration_terms`` / ``_cargo_rows``, read bottom-up."""
    t = _acceleration_terms(params, q, dq, u, trig)
    if core is not None:
        t.update(zip(("dds", "ddx", "r0", "r1", "r2"), core))
    _, t["dd1"], t["dd2"] = _cargo_rows(q, trig, (t["r0"], t["r1"], t["r2"]))
    x, l = q[1], q[2]
    ds, dx, dl, d1, d2 = dq
    s1, c1, s2, c2 = trig
    A, B, C, D = t["A"], t["B"], t["C"], t["D"]
    rho, eta, drho, deta, w, p12 = t["rho"], t["eta"], t["drho"], t["deta"], t["w"], t["p12"]
    S, f, dds, ddx, dd1, dd2 = t["S"], t["f"], t["dds"], t["ddx"], t["dd1"], t["dd2"]
    r0, r1, r2 = t["r0"], t["r1"], t["r2"]
    m_t, m_c = params.m_t, params.m_c
    g_dds0, g_ddx0, g_ddl, g_dd1, g_dd2 = g
    # outputs → r (and the l, c2 of the denominators)
    P1 = g_dd1 / (l * c2 * c2)
    P2 = g_dd2 / l
    g_r0 = g_ddl * A + P1 * B - P2 * C
    g_r1 = g_ddl * s2 + P2 * c2
    g_r2 = -g_ddl * B + P1 * A + P2 * D
    # r → f, a_b = (a0, a1, a2), θ̈s, ẍ, ρ, η
    g_dds = g_dds0 + g_r0 * eta - g_r1 * rho
    g_ddx = g_ddx0 - g_r0
    g_f = g_r0 * A + g_r1 * s2 - g_r2 * B
    g_ns, g_nx = g_dds / S, g_ddx / m_t  # numerators of θ̈s, ẍ
    # materialise the cotangents every output below needs (with ``barrier``,
    # see ``_fusion``): XLA:CPU would otherwise recompute them in each of the
    # 14 output kernels (counted in the compiled gradient: 19 % fewer
    # elementwise operations per step)
    P1, P2, g_r0, g_r1, g_r2, g_ns, g_nx, g_f, dd1, dd2 = barrier(
        (P1, P2, g_r0, g_r1, g_r2, g_ns, g_nx, g_f, dd1, dd2))
    g_a0, g_a1, g_a2 = -g_r0, -g_r1, -g_r2
    # a_b → ρ, η, ρ̇, η̇ and the products
    g_rho = -g_r1 * dds - g_a0 * ds * ds
    g_eta = g_r0 * dds - g_a1 * ds * ds
    g_drho = 2 * g_a1 * ds
    g_deta = -2 * g_a0 * ds
    g_A = (g_ddl * r0 + P1 * r2 + g_r0 * f - g_nx * u[2] + g_rho * l + g_drho * dl
           - g_a0 * l * w + g_a2 * 2 * dl * d1)
    g_B = -g_ddl * r2 + P1 * r0 - g_r2 * f + g_a0 * 2 * dl * d1 + g_drho * l * d1 + g_a2 * l * w
    g_C = -P2 * r0 - g_a0 * 2 * dl * d2 - g_drho * l * d2 - g_a2 * 2 * l * p12
    g_D = P2 * r2 - g_a0 * 2 * l * p12 + g_a2 * 2 * dl * d2
    g_w = -g_a0 * l * A + g_a2 * l * B
    g_p12 = -g_a0 * 2 * l * D - g_a2 * 2 * l * C
    g_rho, g_eta, g_drho, g_deta, g_A, g_B, g_C, g_D, g_w, g_p12 = barrier(
        (g_rho, g_eta, g_drho, g_deta, g_A, g_B, g_C, g_D, g_w, g_p12))
    g_s2 = (g_ddl * r1 + g_r1 * f - g_ns * u[2] * x - g_a1 * l * d2 * d2 + g_deta * dl + g_eta * l
            + g_C * s1 + g_D * c1)
    g_c2 = P2 * r1 - 2 * g_dd1 * dd1 / c2 + g_a1 * 2 * dl * d2 + g_deta * l * d2 + g_A * s1 + g_B * c1
    g_trig = (g_A * c2 + g_C * s2, g_B * c2 + g_D * s2, g_s2, g_c2)
    g_l = (-(g_dd1 * dd1 + g_dd2 * dd2) / l - g_a0 * t["e2"] - g_a1 * s2 * d2 * d2 + g_a2 * t["e4"]
           + g_drho * t["e1"] + g_deta * c2 * d2 + g_rho * A + g_eta * s2)
    g_x = -g_ns * (u[2] * s2 + 2 * m_t * dx * ds) - g_ns * dds * 2 * m_t * x + g_nx * m_t * ds * ds + g_rho
    g_dq = (
        -g_ns * 2 * m_t * x * dx + g_nx * 2 * m_t * x * ds - g_a0 * 2 * (deta + rho * ds) + g_a1 * 2 * (drho - eta * ds),
        -g_ns * 2 * m_t * x * ds + g_drho,
        g_a0 * 2 * t["e1"] + g_a1 * 2 * c2 * d2 + g_a2 * 2 * t["e3"] + g_drho * A + g_deta * s2,
        g_a0 * 2 * dl * B + g_a2 * 2 * dl * A + g_drho * l * B + 2 * d1 * g_w + d2 * g_p12,
        (-g_a0 * 2 * dl * C + g_a1 * 2 * (dl * c2 - l * s2 * d2) + g_a2 * 2 * dl * D - g_drho * l * C
         + g_deta * l * c2 + 2 * d2 * g_w + d1 * g_p12),
    )
    g_u = (g_ns, g_nx, -g_ns * x * s2 - g_nx * A + g_f / m_c)
    g_params = (
        -g_f * f / m_c,  # m_c
        -g_ns * dds * x * x - g_ns * 2 * x * dx * ds - g_nx * ddx + g_nx * x * ds * ds,  # m_t
        -g_ns * dds,  # J
        -g_r2,  # g
    )
    return (g_x, g_l), g_dq, g_u, g_trig, g_params


def forward_dynamics(params: CraneParams, q, dq, u):
    """q̈ = M(q)⁻¹ (U − h(q, q̇)), shape (5,), with U = (u₀, u₁, u₂, 0, 0).

    ``u`` = (τs [N·m], Fx [N], Fl [N]), shape (3,): the net actuated generalised
    forces (friction, if any, already subtracted).  Solved by eliminating the
    diagonal cargo block (see the module docstring and ``accelerations``);
    singular at l = 0 or cosθ2 = 0.  Leading batch axes (q of shape (..., 5))
    broadcast.
    """
    return jnp.stack(accelerations(params, _rows(q, 5), _rows(dq, 5), _rows(u, 3)), axis=-1)
