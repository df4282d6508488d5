"""Pure-Python target: one module (standard library ``math`` only, no NumPy)
with the same two functions as the C export::

    init(q0, qd) -> state                 # q0: 5 positions, qd: 3 targets
    step(state, meas) -> (state, u)       # meas: 5 positions (+ 5 velocities for the LQR)

``state`` is an immutable tuple; ``u`` a tuple (τs N·m, Fx N, Fl N).  The
arithmetic is the C file's, in Python floats (IEEE double).
"""

from __future__ import annotations

import math

import numpy as np

from .spec import Spec


def _lit(x) -> str:
    x = float(x)
    if math.isinf(x):
        return "math.inf" if x > 0 else "-math.inf"
    return repr(x)


def _vec(a) -> str:
    a = np.asarray(a, dtype=float)
    if a.ndim == 1:
        return "(" + ", ".join(_lit(v) for v in a) + ("," if a.shape[0] == 1 else "") + ")"
    return "(\n    " + ",\n    ".join(_vec(row) for row in a) + ",\n)"


def _adaptive(spec: Spec) -> str:
    v, fl = spec.values, spec.flags
    lines = [f"{k.upper()} = {_vec(v[k])}" for k in ("kp", "kv1", "kv2", "phi", "mv", "lam", "k_swing")]
    lines += [f"{k.upper()} = {_lit(v[k])}" for k in ("km1", "km2", "kl", "g_c", "l_min", "l_max", "mcp0")]
    lines.append(f"U_MAX = {_vec(spec.u_max)}")
    lines.append(f"H = {_lit(spec.period)}  # control period, s")
    if fl["scheduled"]:
        lines.append("# schedule W (17 x 8): rows kp, kv1, kv2, phi, mv (θs, x, l each), k_swing[0..1];\n"
                     "# columns P_i(a)P_k(b), (i, k) = (0,1) (0,2) (1,0) (1,1) (1,2) (2,0) (2,1) (2,2)")
        lines.append(f"W = {_vec(v['schedule'])}")
        lines += [f"{k.upper()} = {_lit(v[k])}" for k in ("l_center", "l_scale", "m_center", "m_scale")]
    else:
        lines.append("# exact ZOH transition per axis over H: (c11, c12, c21, c22), cranejax's own evaluation")
        lines.append(f"ZOH = {_vec(v['zoh'].reshape(3, 4))}")
    if fl["friction_ff"]:
        lines += [f"{k.upper()} = {_vec(v[k])}" for k in ("ff_f1", "ff_f2", "ff_f3")]
    ci = fl.get("coulomb_integral", False)
    if ci:
        lines.append("# Coulomb compensation -F_C tanh(e/EPS) on (θs, x, l); clamped integral -K_I I_a on (θs, x),\n"
                     "# |K_I I_a| <= I_LIMIT")
        lines += [f"{k.upper()} = {_vec(v[k])}" for k in ("f_c", "eps", "k_i", "i_limit")]
    dz = fl.get("dither", False)
    if dz:
        lines.append("# dither DITHER * s on (θs, x, l): s = 0 at the first sample, then +1 for DITHER_PERIODS samples,\n"
                     "# -1 for DITHER_PERIODS samples, +1, ... (from the phase counter dk)")
        lines.append(f"DITHER = {_vec(v['dither'])}")
        lines.append(f"DITHER_PERIODS = {_lit(v['dither_periods'])}")
        lines.append("# the dither fades by min(1, E/DITHER_GATE) (DITHER_GATE > 0), E the swing's peak decaying\n"
                     "# by DITHER_DECAY = exp(-H/tau) per sample")
        lines.append(f"DITHER_GATE = {_lit(v['dither_gate'])}")
        lines.append(f"DITHER_DECAY = {_lit(math.exp(-spec.period / float(v['dither_tau'])))}")
    consts = "\n".join(lines)
    if fl["filter_init"] == "paper":
        init = "    qv = (0.0, 0.0, float(q0[2]))\n    xi = (0.0, 0.0, 0.0)\n"
    else:
        init = "    qv = tuple(float(q0[i]) for i in range(3))\n    xi = tuple(PHI[i] * qv[i] for i in range(3))\n"
    if fl["estimator"] == "integral":
        mhat = "    mhat = MCP0 + KM2 * I\n"
    else:
        mhat = "    i2 = I * I\n    mhat = MCP0 + G_C * (l - l0) / KM1 + KM2 * i2 / (1.0 + i2) * el\n"
    if fl["scheduled"]:
        gains = """    # gains scheduled at (l, m̂_c): g = g0 exp(W φ) (per-axis), k_swing + W φ
    a = math.tanh((l - L_CENTER) / L_SCALE)
    b = math.tanh((mhat - M_CENTER) / M_SCALE)
    pa = (1.0, a, 1.5 * a * a - 0.5)
    pb = (1.0, b, 1.5 * b * b - 0.5)
    basis = [pa[i] * pb[j] for i in range(3) for j in range(3) if i or j]
    delta = []
    for r in range(17):
        acc = 0.0
        for j in range(8):
            acc += W[r][j] * basis[j]
        delta.append(acc)
    kp = [KP[i] * math.exp(delta[i]) for i in range(3)]
    kv1 = [KV1[i] * math.exp(delta[3 + i]) for i in range(3)]
    kv2 = [KV2[i] * math.exp(delta[6 + i]) for i in range(3)]
    phi = [PHI[i] * math.exp(delta[9 + i]) for i in range(3)]
    mv = [MV[i] * math.exp(delta[12 + i]) for i in range(3)]
    ksw = (K_SWING[0] + delta[15], K_SWING[1] + delta[16])
"""
        zoh = """        tau = -0.5 * phi[i] / mv[i]
        d2 = (tau * tau - K / mv[i]) * H * H
        ec, es = _expm_terms(tau * H, d2)
        c11, c12, c21, c22 = ec + H * es * tau, H * es / mv[i], -(H * es * K), ec - H * es * tau
"""
        expm = '''

def _expm_terms(th, d2):
    """(e^th cosh √d2, e^th sinh √d2/√d2) (cos, sin for d2 < 0; a series for |d2| < 1e-4)."""
    if abs(d2) < 1e-4:
        e = math.exp(th)
        return e * (1.0 + d2 / 2.0 + d2 * d2 / 24.0), e * (1.0 + d2 / 6.0 + d2 * d2 / 120.0)
    if d2 > 0:
        r = math.sqrt(d2)
        ep, em = math.exp(th + r), math.exp(th - r)
        return 0.5 * (ep + em), 0.5 * (ep - em) / r
    rn = math.sqrt(-d2)
    e = math.exp(th)
    return e * math.cos(rn), e * math.sin(rn) / rn
'''
    else:
        gains = "    kp, kv1, kv2, phi, mv, ksw = KP, KV1, KV2, PHI, MV, K_SWING\n"
        zoh = "        c11, c12, c21, c22 = ZOH[i]\n"
        expm = ""
    ff = ""
    if fl["friction_ff"]:
        ff = """    for i in range(3):  # friction feed-forward at the virtual velocities
        vv = (xi[i] - phi[i] * qv[i]) / mv[i]
        u[i] = u[i] + (FF_F1[i] * math.tanh(FF_F2[i] * vv) + FF_F3[i] * abs(vv) * vv)
"""
    comp, ia_step = "", ""
    if ci:
        comp = """    for i in range(3):  # Coulomb compensation on the position error
        u[i] = u[i] + -F_C[i] * math.tanh((q[i] - qd[i]) / EPS[i])
    for i in range(2):  # clamped integral, the value from before this sample
        u[i] = u[i] - K_I[i] * ia[i]
"""
        ia_step = """    nia = []
    for i in range(2):  # I_a <- clip(I_a + H e_a, -I_LIMIT/K_I, I_LIMIT/K_I)
        lim = I_LIMIT[i] / K_I[i]
        nia.append(min(max(ia[i] + H * (q[i] - qd[i]), -lim), lim))
"""
    if dz:
        comp += """    sd = 0.0 if dk == 0.0 else (1.0 if dk <= DITHER_PERIODS else -1.0)
    if DITHER_GATE > 0.0:  # faded with the swing's peak from before this sample
        sd = min(1.0, env / DITHER_GATE) * sd
    for i in range(3):  # dither, the phase from before this sample
        u[i] = u[i] + DITHER[i] * sd
"""
    unpack = "qv, xi, I, l0, qd, ia = state" if ci else "qv, xi, I, l0, qd = state"
    doc_state = "(qv, xi, I, l0, qd, Ia)" if ci else "(qv, xi, I, l0, qd)"
    init_extra = ", (0.0, 0.0)" if ci else ""
    ret_extra = ", tuple(nia)" if ci else ""
    if dz:
        unpack = "qv, xi, I, l0, qd, ia, dk, env = state"
        doc_state = "(qv, xi, I, l0, qd, Ia, dk, E)"
        init_extra += ", 0.0, max(abs(float(q0[3])), abs(float(q0[4])))"
        ret_extra += (", math.fmod(dk, 2.0 * DITHER_PERIODS) + 1.0"
                      ", max(max(abs(q[3]), abs(q[4])), env * DITHER_DECAY)")
    return f"""{consts}
N_MEAS = 5
{expm}

def init(q0, qd):
    \"\"\"The state at t = 0: {doc_state} for positions q0 (5) and target qd (3).\"\"\"
{init}    return (qv, xi, 0.0, float(q0[2]), tuple(float(x) for x in qd){init_extra})


def step(state, meas):
    \"\"\"One control period: (state one period later, u = (τs, Fx, Fl) to hold).
    meas: the measured (θs, x, l, θ1, θ2), rad and m.\"\"\"
    {unpack}
    q = [float(x) for x in meas]
    l = q[2]
    el = l - qd[2]
    sig = (q[0] + LAM[0] * q[4], q[1] + LAM[1] * q[3], q[2])
{mhat}{gains}    u = [-kp[0] * (sig[0] - qd[0]) + kv1[0] * (qv[0] - sig[0]) + ksw[0] * q[4],
         -kp[1] * (sig[1] - qd[1]) + kv1[1] * (qv[1] - sig[1]) + ksw[1] * q[3],
         -kp[2] * (sig[2] - qd[2]) + kv1[2] * (qv[2] - sig[2]) + 0.0]
    a = math.atan(l - L_MIN)
    b = math.atan(L_MAX - l)
    nm = b / (1.0 + (l - L_MIN) * (l - L_MIN)) - a / (1.0 + (L_MAX - l) * (L_MAX - l))
    y = -KL * nm / (a * a * b * b) * el * el + 2.0 * KL * el / (a * b)  # barrier, eq. (15)
    u[2] = u[2] + (-y - mhat * G_C)
{ff}{comp}    u = tuple(min(max(u[i], -U_MAX[i]), U_MAX[i]) for i in range(3))
    nqv, nxi = [], []
    for i in range(3):  # the filter over one period with the sample held: exact ZOH (eq. 6)
        K = kv1[i] + kv2[i]
        w = kv1[i] * sig[i] + kv2[i] * qd[i]
        qs = w / K
        dqv = qv[i] - qs
        dxi = xi[i] - phi[i] * qs
{zoh}        nqv.append(qs + c11 * dqv + c12 * dxi)
        nxi.append(phi[i] * qs + c21 * dqv + c22 * dxi)
{ia_step}    return (tuple(nqv), tuple(nxi), I + H * el, l0, qd{ret_extra}), u
"""


def _lqr(spec: Spec) -> str:
    v = spec.values
    return f"""K = {_vec(v['k'])}
M_NOMINAL = {_lit(v['m_nominal'])}
G_C = {_lit(v['g_c'])}
U_MAX = {_vec(spec.u_max)}
H = {_lit(spec.period)}  # control period, s
N_MEAS = 10


def init(q0, qd):
    \"\"\"The state: the target qd (3,) alone (the LQR is static).\"\"\"
    return (tuple(float(x) for x in qd),)


def step(state, meas):
    \"\"\"(state, u): Section IV's LQR; meas = 5 positions then 5 velocities.\"\"\"
    (qd,) = state
    q = [float(x) for x in meas[:5]]
    dq = [float(x) for x in meas[5:10]]
    u = (-K[0] * (q[0] - qd[0]) - K[1] * dq[0] - K[2] * q[4] - K[3] * dq[4],
         -K[4] * (q[1] - qd[1]) - K[5] * dq[1] - K[6] * q[3] - K[7] * dq[3],
         -K[8] * (q[2] - qd[2]) - K[9] * dq[2] - M_NOMINAL * G_C)
    return state, tuple(min(max(u[i], -U_MAX[i]), U_MAX[i]) for i in range(3))
"""


def module(spec: Spec, name: str) -> str:
    body = _lqr(spec) if spec.family == "lqr" else _adaptive(spec)
    return f'''"""{name}: the cranejax controller law "{spec.law}", exported by `cranejax export`
(see {name}.md).  Pure Python (the standard library's math only).  SI units, rad.

    state = init(q0, qd)          # q0: (θs, x, l, θ1, θ2) at t = 0, qd: (θsd, x_d, l_d)
    state, u = step(state, meas)  # once per control period H; hold u = (τs, Fx, Fl)
"""

import math

{body}'''


def write(spec: Spec, name: str, out) -> list:
    path = out / f"{name}.py"
    path.write_text(module(spec, name))
    return [path]
