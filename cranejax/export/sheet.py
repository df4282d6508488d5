"""The one-page data sheet (Markdown) of an exported controller: law, gains
with units, control period, limits, and what it was tuned for."""

from __future__ import annotations

import numpy as np

from .spec import Spec

#: Units of each exported value, (θs, x, l) for per-axis gains.
UNITS = {
    "kp": ("N·m/rad", "N/m", "N/m"), "kv1": ("N·m/rad", "N/m", "N/m"), "kv2": ("N·m/rad", "N/m", "N/m"),
    "phi": ("filter damping, 1/s·m_v",) * 3, "mv": ("filter mass (unit-agnostic)",) * 3,
    "km1": "m²/(s²·kg)", "kl": "N·m (barrier gain)",
    "g_c": "m/s²", "l_min": "m", "l_max": "m", "mcp0": "kg", "lam": ("rad/rad (θ2 into θs)", "m/rad (θ1 into x)"),
    "k_swing": ("N·m/rad (θ2 into τs)", "N/rad (θ1 into Fx)"), "m_nominal": "kg", "k": ("see below",) * 10,
    "l_center": "m", "l_scale": "m", "m_center": "kg", "m_scale": "kg",
    "f_c": ("N·m", "N", "N"), "eps": ("rad", "m", "m"), "k_i": ("N·m/(rad·s) on θs", "N/(m·s) on x"),
    "i_limit": ("N·m on θs", "N on x"), "dither": ("N·m", "N", "N"),
    "dither_periods": "control periods per sign of the dither",
    "dither_gate": "rad (swing peak below which the dither fades; 0: never)", "dither_tau": "s (decay of that peak)",
    "ff_f1": ("N·m", "N", "N"), "ff_f2": ("s/rad", "s/m", "s/m"), "ff_f3": ("N·m·s²/rad²", "N·s²/m²", "N·s²/m²"),
}
DESCRIPTION = {
    "proposed": "the paper's adaptive output-feedback law (virtual spring-mass filter, eq. 6; "
                "control eqs. 10–12; mass estimate eq. 14; cable barrier eq. 15)",
    "swing_feedback": "the paper's law plus swing-angle feedback τs += k_swing[0]·θ2, Fx += k_swing[1]·θ1",
    "enhanced_coupling": "the paper's law on composite signals θs + lam[0]·θ2, x + lam[1]·θ1",
    "scheduled": "swing feedback with its 17 gains scheduled on (l, m̂_c): g = g₀·exp(W·φ(l, m̂_c))",
    "friction_swing": "swing feedback plus an error-driven Coulomb compensation u += −f_c·tanh(e/eps) on "
                      "(θs, x, l) and a clamped integral (τs, Fx) += −k_i·I_a, I_a ← clip(I_a + T_s·e, ±i_limit/k_i) "
                      "on (θs, x), e = q − q_d (positions only); with a dither, u += d·s, s = 0, then ±1 "
                      "alternating every dither_periods samples (open loop)",
    "lqr": "the full-state LQR of the paper's Section IV (reads velocities)",
}
LQR_NAMES = ("k1 e_θs (N·m/rad)", "k2 θ̇s (N·m·s/rad)", "k3 θ2 (N·m/rad)", "k4 θ̇2 (N·m·s/rad)", "k5 e_x (N/m)",
             "k6 ẋ (N·s/m)", "k7 θ1 (N/rad)", "k8 θ̇1 (N·s/rad)", "k9 e_l (N/m)", "k10 l̇ (N·s/m)")


def _fmt(x) -> str:
    return format(float(x), ".10g")


def _rows(spec: Spec):
    for name, value in spec.values.items():
        if name in ("zoh", "schedule"):
            continue
        a = np.asarray(value, dtype=float)
        if spec.family == "lqr" and name == "k":
            for label, v in zip(LQR_NAMES, a):
                yield label, _fmt(v), ""
            continue
        unit = UNITS.get(name, "")
        if name == "km2":
            unit = "kg/(m·s) (integral estimator)" if spec.flags.get("estimator") == "integral" else "kg/m"
        if a.ndim == 0:
            yield name, _fmt(a), unit
        else:
            units = unit if isinstance(unit, tuple) else (unit,) * a.shape[0]
            yield name, ", ".join(_fmt(v) for v in a), "; ".join(dict.fromkeys(units))


def _tuned(tuned_for) -> list:
    if not tuned_for:
        return ["Not recorded: this controller file says nothing about the plant or the scenarios it was "
                "tuned on (files written before the record existed, or built by hand)."]
    out = []
    for section in ("plant", "envelope"):
        part = tuned_for.get(section)
        if not part:
            continue
        out += [f"**{section}**", "", "| key | value |", "|---|---|"]
        out += [f"| {k} | {v} |" for k, v in part.items()]
        out.append("")
    if tuned_for.get("source"):
        out.append(f"Source: {tuned_for['source']}")
    return out


def sheet(spec: Spec, name: str, tuned_for=None) -> str:
    lines = [f"# {name}: controller data sheet", "",
             f"Law: **{spec.law}**, {DESCRIPTION.get(spec.law, '')}.", "",
             f"Control period T_s = {_fmt(spec.period)} s: call `{name}_step` (C) or `step` (Python) once per "
             "period with the newest sample and hold the returned u = (τs N·m, Fx N, Fl N) until the next.", "",
             "Measurement: (θs rad, x m, l m, θ1 rad, θ2 rad)" +
             (", then (θ̇s, ẋ, l̇, θ̇1, θ̇2) in rad/s and m/s." if spec.family == "lqr" else
              "; positions only (the law reads no velocity)."), "",
             "Limits |u| ≤ u_max = (" + ", ".join(_fmt(v) for v in spec.u_max) + ") (N·m, N, N; inf: no clamp)", ""]
    if spec.family == "adaptive":
        lines += [f"Estimator: {spec.flags['estimator']}; filter start: {spec.flags['filter_init']}; "
                  f"friction feed-forward: {'on' if spec.flags['friction_ff'] else 'off'}; "
                  f"gain schedule: {'on (17 × 8 weights in the code)' if spec.flags['scheduled'] else 'off'}.", ""]
        if spec.flags["friction_ff"]:
            lines += ["**Build in double.** The friction feed-forward f1·tanh(f2·v) at the virtual velocity v is "
                      "ill-conditioned near v = 0 (trolley f1·f2 ≈ 2.9·10⁵ N·s/m): in a stalled run under friction "
                      "a float build was off by a third of the peak input, the double build by 4·10⁻⁸ N.", ""]
    if spec.flags.get("coulomb_integral"):
        lim = np.asarray(spec.values["i_limit"]) / np.asarray(spec.values["k_i"])
        lines += ["Coulomb compensation f_c (N·m, N, N) over the error width eps (rad, m, m) on (θs, x, l); "
                  "integral gains k_i on (θs, x) with the clamp |k_i·I_a| ≤ i_limit (N·m, N), i.e. "
                  f"|I_a| ≤ ({_fmt(lim[0])} rad·s, {_fmt(lim[1])} m·s). The integral term uses I_a from before "
                  "the sample; the step then updates and clamps it.", ""]
    if spec.flags.get("dither"):
        n = int(spec.values["dither_periods"])
        lines += [f"Dither d (N·m, N, N) on (θs, x, l): u += d·s with s = 0 at the first sample, then +1 for {n} "
                  f"sample(s), −1 for {n}, +1, … (a square wave of period {2 * n}·T_s = "
                  f"{_fmt(2 * n * spec.period)} s; the drive must pass it)"
                  + (f", faded by min(1, E/{_fmt(spec.values['dither_gate'])} rad) with E the swing's peak "
                     f"max(|θ1|, |θ2|) decaying over {_fmt(spec.values['dither_tau'])} s."
                     if float(spec.values["dither_gate"]) > 0 else "."), ""]
    lines += ["## Gains", "", "| name | value (θs, x, l) | unit |", "|---|---|---|"]
    lines += [f"| {n} | {v} | {u} |" for n, v, u in _rows(spec)]
    if "zoh" in spec.values:
        lines += ["", "Exact zero-order-hold filter transition over T_s per axis (c11, c12, c21, c22): " +
                  "; ".join(", ".join(_fmt(v) for v in row) for row in spec.values["zoh"].reshape(3, 4)) + "."]
    lines += ["", "## Tuned for", ""] + _tuned(tuned_for)
    lines += ["", "The exported code was checked against cranejax's own controller on recorded closed-loop "
              "measurement sequences (see cranejax's docs/export.md)."]
    return "\n".join(lines) + "\n"


def write(spec: Spec, name: str, out, tuned_for=None) -> list:
    path = out / f"{name}.md"
    path.write_text(sheet(spec, name, tuned_for))
    return [path]
