"""C99 target: one header and one source file from a ``Spec``.

The code allocates nothing, calls only ``<tgmath.h>`` (so a ``float`` build
calls ``expf``, ``atanf``, ...), and computes in ``NAME_real``: ``double``
unless the build defines ``NAME_REAL`` (``-DNAME_REAL=float``).  Every constant
is printed with ``%.17g`` (exact for a float64 value) and cast to the real
type.  Interface (NAME = the export's name)::

    NAME_init(NAME_state *s, const NAME_real q0[5], const NAME_real qd[3]);
    NAME_step(NAME_state *s, const NAME_real meas[NAME_N_MEAS], NAME_real u[3]);

``meas``: measured (θs, x, l, θ1, θ2) (rad, m), then for the LQR the
measured velocities (rad/s, m/s), ``NAME_N_MEAS`` = 5 or 10.  ``step`` writes
the input u = (τs N·m, Fx N, Fl N) to hold over the next period ``NAME_PERIOD``
and advances the state over that period (the simulator's ``control`` stage).
"""

from __future__ import annotations

import math

import numpy as np

from .spec import Spec


def num(x) -> str:
    """A float64 as a C literal (``%.17g``; ±inf as ±HUGE_VAL)."""
    x = float(x)
    if math.isinf(x):
        return "HUGE_VAL" if x > 0 else "(-HUGE_VAL)"
    text = format(x, ".17g")
    return text if any(ch in text for ch in ".eE") else text + ".0"


def _array(name, value, real) -> str:
    a = np.asarray(value, dtype=float)
    if a.ndim == 1:
        body = ", ".join(f"R({num(v)})" for v in a)
        return f"static const {real} {name}[{a.shape[0]}] = {{{body}}};"
    rows = ",\n    ".join("{" + ", ".join(f"R({num(v)})" for v in row) + "}" for row in a)
    return f"static const {real} {name}[{a.shape[0]}][{a.shape[1]}] = {{\n    {rows}}};"


def header(spec: Spec, name: str) -> str:
    up = name.upper()
    n_meas = 10 if spec.family == "lqr" else 5
    fields = ("    real_t qd[3];       /* target (θsd rad, x_d m, l_d m) */\n" if spec.family == "lqr" else
              "    real_t qv[3];       /* virtual positions q_v (θs, x, l), eq. (6) */\n"
              "    real_t xi[3];       /* filter auxiliaries ξ, eq. (6) */\n"
              "    real_t integ;       /* I = ∫ e_l dt, m·s (eq. 14) */\n"
              "    real_t l0;          /* l(0), m */\n"
              "    real_t qd[3];       /* target (θsd rad, x_d m, l_d m) */\n")
    if spec.flags.get("coulomb_integral"):
        fields += "    real_t ia[2];       /* clamped integrals (∫e_θs dt rad·s, ∫e_x dt m·s) */\n"
    if spec.flags.get("dither"):
        fields += "    real_t dk;          /* the dither's phase counter: 0 at the first sample, then 1 ... 2N */\n"
        fields += "    real_t env;         /* the swing's decaying peak max(|θ1|, |θ2|), rad, that fades the dither */\n"
    return f"""/* {name}.h: the cranejax controller law "{spec.law}", exported by `cranejax export`.
 * C99, no allocation, no dependencies beyond <tgmath.h>.  Units SI, angles in rad.
 * Build with -D{up}_REAL=float for single precision (default double). */
#ifndef {up}_H
#define {up}_H

#ifndef {up}_REAL
#define {up}_REAL double
#endif
typedef {up}_REAL {name}_real;

/* control period T_s, s: call {name}_step once per period */
#define {up}_PERIOD {num(spec.period)}
/* number of measured values {name}_step reads */
#define {up}_N_MEAS {n_meas}

typedef struct {{
{fields.replace("real_t", f"{name}_real")}}} {name}_state;

/* the state at t = 0 for initial positions q0 = (θs, x, l, θ1, θ2) and target qd */
void {name}_init({name}_state *s, const {name}_real q0[5], const {name}_real qd[3]);
/* one control period: u = (τs N·m, Fx N, Fl N) to hold, then the state one period later.
 * meas = measured (θs, x, l, θ1, θ2){", then their velocities (the LQR reads them)" if n_meas == 10 else ""}. */
void {name}_step({name}_state *s, const {name}_real meas[{up}_N_MEAS], {name}_real u[3]);

#endif
"""


_EXPM = """
/* (e^th cosh sqrt(d2), e^th sinh sqrt(d2)/sqrt(d2)) (cos, sin for d2 < 0; a series
 * for |d2| < 1e-4): the terms of the filter's exact ZOH transition, as cranejax's
 * _expm_terms computes them. */
static void expm_terms(real th, real d2, real *c, real *s)
{
    if (fabs(d2) < R(1e-4)) {
        real e = exp(th);
        *c = e * (R(1.0) + d2 / R(2.0) + d2 * d2 / R(24.0));
        *s = e * (R(1.0) + d2 / R(6.0) + d2 * d2 / R(120.0));
    } else if (d2 > 0) {
        real r = sqrt(d2), ep = exp(th + r), em = exp(th - r);
        *c = R(0.5) * (ep + em);
        *s = R(0.5) * (ep - em) / r;
    } else {
        real rn = sqrt(-d2), e = exp(th);
        *c = e * cos(rn);
        *s = e * sin(rn) / rn;
    }
}
"""


def _adaptive_source(spec: Spec, name: str) -> str:
    v, fl = spec.values, spec.flags
    consts = [_array(k.upper(), v[k], "real") for k in ("kp", "kv1", "kv2", "phi", "mv", "lam", "k_swing")]
    scalars = ("km2", "kl", "g_c", "l_min", "l_max", "mcp0") + (("km1",) if fl["estimator"] == "paper" else ())
    consts += [f"static const real {k.upper()} = R({num(v[k])});" for k in scalars]
    consts.append(_array("U_MAX", spec.u_max, "real"))
    consts.append(f"static const real H = R({num(spec.period)});")
    if fl["scheduled"]:
        consts.append("/* schedule W (17 x 8): rows kp, kv1, kv2, phi, mv (θs, x, l each), k_swing[0..1];\n"
                      " * columns P_i(a)P_k(b), (i, k) = (0,1) (0,2) (1,0) (1,1) (1,2) (2,0) (2,1) (2,2) */")
        consts.append(_array("W", v["schedule"], "real"))
        consts += [f"static const real {k.upper()} = R({num(v[k])});" for k in ("l_center", "l_scale", "m_center", "m_scale")]
    else:
        z = v["zoh"]
        consts.append("/* exact ZOH transition per axis over H: (c11, c12, c21, c22), cranejax's own evaluation */")
        consts.append(_array("ZOH", z.reshape(3, 4), "real"))
    if fl["friction_ff"]:
        consts += [_array(k.upper(), v[k], "real") for k in ("ff_f1", "ff_f2", "ff_f3")]
    ci = fl.get("coulomb_integral", False)
    if ci:
        consts.append("/* Coulomb compensation −F_C tanh(e/EPS) on (θs, x, l); clamped integral −K_I I_a on (θs, x),\n"
                      " * |K_I I_a| <= I_LIMIT */")
        consts += [_array(k.upper(), v[k], "real") for k in ("f_c", "eps", "k_i", "i_limit")]
    dz = fl.get("dither", False)
    if dz:
        consts.append("/* dither DITHER * s on (θs, x, l): s = 0 at the first sample, then +1 for DITHER_PERIODS\n"
                      " * samples, -1 for DITHER_PERIODS samples, +1, ... (from the phase counter dk) */")
        consts.append(_array("DITHER", v["dither"], "real"))
        consts.append(f"static const real DITHER_PERIODS = R({num(v['dither_periods'])});")
        consts.append("/* the dither fades by min(1, env/DITHER_GATE) (DITHER_GATE > 0), env decaying by DITHER_DECAY\n"
                      " * = exp(-H/tau) per sample */")
        consts.append(f"static const real DITHER_GATE = R({num(v['dither_gate'])});")
        consts.append(f"static const real DITHER_DECAY = R({num(math.exp(-spec.period / float(v['dither_tau'])))});")
    if fl["filter_init"] == "paper":
        init = ("    for (i = 0; i < 3; ++i) { s->qv[i] = R(0.0); s->xi[i] = R(0.0); }\n"
                "    s->qv[2] = q0[2];\n")
    else:
        init = "    for (i = 0; i < 3; ++i) { s->qv[i] = q0[i]; s->xi[i] = PHI[i] * q0[i]; }\n"
    if fl["estimator"] == "integral":
        mhat = "    real mhat = MCP0 + KM2 * s->integ;\n"
    else:
        mhat = ("    real i2 = s->integ * s->integ;\n"
                "    real mhat = MCP0 + G_C * (l - s->l0) / KM1 + KM2 * i2 / (R(1.0) + i2) * el;\n")
    if fl["scheduled"]:
        gains = """    real kp[3], kv1[3], kv2[3], phi[3], mv[3], ksw[2];
    {   /* gains scheduled at (l, m̂_c): g = g0 exp(W φ) (per-axis), k_swing + W φ */
        real a = tanh((l - L_CENTER) / L_SCALE), b = tanh((mhat - M_CENTER) / M_SCALE);
        real pa[3], pb[3], basis[8], delta[17];
        int j, r, n = 0;
        pa[0] = R(1.0); pa[1] = a; pa[2] = R(1.5) * a * a - R(0.5);
        pb[0] = R(1.0); pb[1] = b; pb[2] = R(1.5) * b * b - R(0.5);
        for (i = 0; i < 3; ++i)
            for (j = 0; j < 3; ++j)
                if (i || j) basis[n++] = pa[i] * pb[j];
        for (r = 0; r < 17; ++r) {
            delta[r] = R(0.0);
            for (j = 0; j < 8; ++j) delta[r] += W[r][j] * basis[j];
        }
        for (i = 0; i < 3; ++i) {
            kp[i] = KP[i] * exp(delta[i]);
            kv1[i] = KV1[i] * exp(delta[3 + i]);
            kv2[i] = KV2[i] * exp(delta[6 + i]);
            phi[i] = PHI[i] * exp(delta[9 + i]);
            mv[i] = MV[i] * exp(delta[12 + i]);
        }
        ksw[0] = K_SWING[0] + delta[15];
        ksw[1] = K_SWING[1] + delta[16];
    }
"""
        zoh = """        real tau = R(-0.5) * phi[i] / mv[i];
        real d2 = (tau * tau - K / mv[i]) * H * H, ec, es;
        expm_terms(tau * H, d2, &ec, &es);
        c11 = ec + H * es * tau; c12 = H * es / mv[i]; c21 = -(H * es * K); c22 = ec - H * es * tau;
"""
    else:
        gains = """    const real *kp = KP, *kv1 = KV1, *kv2 = KV2, *phi = PHI, *mv = MV, *ksw = K_SWING;
    (void)mv;
"""
        zoh = "        c11 = ZOH[i][0]; c12 = ZOH[i][1]; c21 = ZOH[i][2]; c22 = ZOH[i][3];\n"
    ff = ""
    if fl["friction_ff"]:
        ff = """    for (i = 0; i < 3; ++i) {   /* friction feed-forward at the virtual velocities */
        real vv = (s->xi[i] - phi[i] * s->qv[i]) / mv[i];
        u[i] = u[i] + (FF_F1[i] * tanh(FF_F2[i] * vv) + FF_F3[i] * fabs(vv) * vv);
    }
"""
    comp, ia_step, ia_init = "", "", ""
    if ci:
        comp = """    for (i = 0; i < 3; ++i)     /* Coulomb compensation on the position error */
        u[i] = u[i] + -F_C[i] * tanh((q[i] - qd[i]) / EPS[i]);
    for (i = 0; i < 2; ++i)     /* clamped integral, the value from before this sample */
        u[i] = u[i] - K_I[i] * s->ia[i];
"""
        ia_step = """    for (i = 0; i < 2; ++i) {   /* I_a <- clip(I_a + H e_a, -I_LIMIT/K_I, I_LIMIT/K_I) */
        real lim = I_LIMIT[i] / K_I[i], ia = s->ia[i] + H * (q[i] - qd[i]);
        s->ia[i] = ia < -lim ? -lim : (ia > lim ? lim : ia);
    }
"""
        ia_init = "    s->ia[0] = R(0.0); s->ia[1] = R(0.0);\n"
    if dz:
        comp += """    {   /* dither, the phase from before this sample */
        real sd = s->dk == R(0.0) ? R(0.0) : (s->dk <= DITHER_PERIODS ? R(1.0) : R(-1.0));
        if (DITHER_GATE > R(0.0)) {   /* faded with the swing's peak from before this sample */
            real w = s->env / DITHER_GATE;
            sd = (w < R(1.0) ? w : R(1.0)) * sd;
        }
        for (i = 0; i < 3; ++i) u[i] = u[i] + DITHER[i] * sd;
    }
"""
        ia_step += ("    s->dk = fmod(s->dk, R(2.0) * DITHER_PERIODS) + R(1.0);\n"
                    "    {   /* the swing's peak, decaying */\n"
                    "        real a = fabs(q[3]) > fabs(q[4]) ? fabs(q[3]) : fabs(q[4]), e = s->env * DITHER_DECAY;\n"
                    "        s->env = a > e ? a : e;\n"
                    "    }\n")
        ia_init += ("    s->dk = R(0.0);\n"
                    "    s->env = fabs(q0[3]) > fabs(q0[4]) ? fabs(q0[3]) : fabs(q0[4]);\n")
    body = f"""void {name}_init({name}_state *s, const real q0[5], const real qd[3])
{{
    int i;
{init}    for (i = 0; i < 3; ++i) s->qd[i] = qd[i];
    s->integ = R(0.0);
    s->l0 = q0[2];
{ia_init}}}

void {name}_step({name}_state *s, const real meas[5], real u[3])
{{
    const real *q = meas, *qd = s->qd;
    real l = q[2], el = l - qd[2];
    real sig[3];
    int i;
    sig[0] = q[0] + LAM[0] * q[4];
    sig[1] = q[1] + LAM[1] * q[3];
    sig[2] = q[2];
{mhat}{gains}
    /* eqs. (10)-(12) with the swing terms */
    u[0] = -kp[0] * (sig[0] - qd[0]) + kv1[0] * (s->qv[0] - sig[0]) + ksw[0] * q[4];
    u[1] = -kp[1] * (sig[1] - qd[1]) + kv1[1] * (s->qv[1] - sig[1]) + ksw[1] * q[3];
    u[2] = -kp[2] * (sig[2] - qd[2]) + kv1[2] * (s->qv[2] - sig[2]) + R(0.0);
    {{   /* barrier y(l), eq. (15), and gravity with the estimate */
        real a = atan(l - L_MIN), b = atan(L_MAX - l);
        real nm = b / (R(1.0) + (l - L_MIN) * (l - L_MIN)) - a / (R(1.0) + (L_MAX - l) * (L_MAX - l));
        real y = -KL * nm / (a * a * b * b) * el * el + R(2.0) * KL * el / (a * b);
        u[2] = u[2] + (-y - mhat * G_C);
    }}
{ff}{comp}    for (i = 0; i < 3; ++i)
        u[i] = u[i] < -U_MAX[i] ? -U_MAX[i] : (u[i] > U_MAX[i] ? U_MAX[i] : u[i]);

    /* the filter over one period with the sample held: exact ZOH (eq. 6) */
    for (i = 0; i < 3; ++i) {{
        real K = kv1[i] + kv2[i], c11, c12, c21, c22;
        real w = kv1[i] * sig[i] + kv2[i] * qd[i], qs = w / K;
        real dqv = s->qv[i] - qs, dxi = s->xi[i] - phi[i] * qs;
{zoh}        s->qv[i] = qs + c11 * dqv + c12 * dxi;
        s->xi[i] = phi[i] * qs + c21 * dqv + c22 * dxi;
    }}
    s->integ = s->integ + H * el;
{ia_step}}}
"""
    parts = [_EXPM] if fl["scheduled"] else []
    return "\n".join(consts) + "\n" + "".join(parts) + "\n" + body


def _lqr_source(spec: Spec, name: str) -> str:
    v = spec.values
    consts = [_array("K", v["k"], "real"), f"static const real M_NOMINAL = R({num(v['m_nominal'])});",
              f"static const real G_C = R({num(v['g_c'])});", _array("U_MAX", spec.u_max, "real")]
    return "\n".join(consts) + f"""

void {name}_init({name}_state *s, const real q0[5], const real qd[3])
{{
    int i;
    (void)q0;
    for (i = 0; i < 3; ++i) s->qd[i] = qd[i];
}}

/* Section IV: τs = −k1 e_θs − k2 θ̇s − k3 θ2 − k4 θ̇2, Fx = −k5 e_x − k6 ẋ − k7 θ1 − k8 θ̇1,
 * Fl = −k9 e_l − k10 l̇ − m_nom g; meas = (q[5], dq[5]) */
void {name}_step({name}_state *s, const real meas[10], real u[3])
{{
    const real *q = meas, *dq = meas + 5, *qd = s->qd;
    int i;
    u[0] = -K[0] * (q[0] - qd[0]) - K[1] * dq[0] - K[2] * q[4] - K[3] * dq[4];
    u[1] = -K[4] * (q[1] - qd[1]) - K[5] * dq[1] - K[6] * q[3] - K[7] * dq[3];
    u[2] = -K[8] * (q[2] - qd[2]) - K[9] * dq[2] - M_NOMINAL * G_C;
    for (i = 0; i < 3; ++i)
        u[i] = u[i] < -U_MAX[i] ? -U_MAX[i] : (u[i] > U_MAX[i] ? U_MAX[i] : u[i]);
}}
"""


def source(spec: Spec, name: str) -> str:
    body = _lqr_source(spec, name) if spec.family == "lqr" else _adaptive_source(spec, name)
    return f"""/* {name}.c: the cranejax controller law "{spec.law}", exported by `cranejax export`
 * (see {name}.h and {name}.md).  C99, no allocation. */
#include <tgmath.h>
#include "{name}.h"

typedef {name}_real real;
#define R(x) ((real)(x))

{body}"""


def write(spec: Spec, name: str, out) -> list:
    """Write ``NAME.h`` and ``NAME.c`` into the folder ``out``; their paths."""
    paths = [out / f"{name}.h", out / f"{name}.c"]
    paths[0].write_text(header(spec, name))
    paths[1].write_text(source(spec, name))
    return paths
