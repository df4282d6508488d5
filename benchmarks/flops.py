"""Flop counts per scenario-step and the CPU's theoretical peak, for fraction-of-ceiling.

How flops are counted: one control period of one scenario (the controller, its 5 ms RK4
filter step and 5 plant RK4 steps, the substeps unrolled in Python so no XLA loop hides
work) is jitted for B = 1 and XLA's ``compiled.cost_analysis()['flops']`` is read, then
divided by 5 plant steps.  XLA counts elementwise arithmetic as flops and sin, cos, atan,
sqrt, ... as 'transcendentals' (reported apart, not in the flops); a LAPACK custom call
(``jnp.linalg.solve``'s LU) counts zero, so each getrf call found in the compiled HLO adds
the textbook LU count for n = 5: sum_k [(n-k) + 2 (n-k)^2] = 70 flops.

Two counts are given: ``reference`` (the autodiff version as XLA compiles it) and
``closed_form`` (hand-derived M, b and an unrolled Cholesky: closer to the work a tight
implementation must do).  Records use the closed-form count as the common yardstick.

Peak: cores x clock [GHz] x 32 float32 flop/cycle (one 512-bit FMA = 16 lanes x 2; 16
for float64), the clock read from /proc/cpuinfo ('cpu MHz') or lscpu.  An upper bound:
turbo, a second FMA port or AVX-512 down-clocking change it.
"""

from __future__ import annotations

import os
import re
import subprocess

LU5_FLOPS = 70


def _period_fn(accel):
    """One control period of one scenario as a pure function (q, dq, ctrl, target, l0)."""
    import jax.numpy as jnp

    from . import controller as ctl
    from .scenario import DT, SUBSTEPS, TS

    def rk4(q, dq, u):
        def f(q_, dq_):
            return dq_, accel(q_, dq_, u)
        k1 = f(q, dq)
        k2 = f(q + 0.5 * DT * k1[0], dq + 0.5 * DT * k1[1])
        k3 = f(q + 0.5 * DT * k2[0], dq + 0.5 * DT * k2[1])
        k4 = f(q + DT * k3[0], dq + DT * k3[1])
        return (q + DT / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0]),
                dq + DT / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1]))

    def period(q, dq, ctrl, target, l0):
        u = ctl.control_law(jnp, q[:3], target, l0, ctrl)
        ctrl = ctl.ctrl_zoh(jnp, ctrl, q[:3], target, TS)
        for _ in range(SUBSTEPS):
            q, dq = rk4(q, dq, u)
        return q, dq, ctrl

    return period


def count_period(accel, dtype="float32") -> dict:
    """XLA cost analysis of one period with dynamics ``accel(q, dq, u)`` (jnp, (5,) each).

    Returns {'flops_per_step', 'transcendentals_per_step', 'lapack_calls_per_step'}.
    """
    import jax
    import jax.numpy as jnp

    from . import controller as ctl
    from .scenario import Q0_EXP1, SUBSTEPS, TARGET_EXP1

    q = jnp.asarray(Q0_EXP1, dtype)
    args = (q, jnp.zeros_like(q), ctl.initial_ctrl_state(jnp, q),
            jnp.asarray(TARGET_EXP1, dtype), q[2])
    compiled = jax.jit(_period_fn(accel)).lower(*args).compile()
    cost = compiled.cost_analysis()
    cost = cost[0] if isinstance(cost, (list, tuple)) else cost
    n_lu = len(re.findall(r'custom_call_target="[^"]*getrf', compiled.as_text()))
    return {
        "flops_per_step": (float(cost.get("flops", 0.0)) + LU5_FLOPS * n_lu) / SUBSTEPS,
        "transcendentals_per_step": float(cost.get("transcendentals", 0.0)) / SUBSTEPS,
        "lapack_calls_per_step": n_lu / SUBSTEPS,
    }


def flop_counts(dtype="float32") -> dict:
    """Counts for the reference (autodiff) and the closed-form dynamics, per scenario-step."""
    import jax.numpy as jnp

    from . import closed_form, reference_jax

    return {
        "reference": count_period(reference_jax.accel, dtype),
        "closed_form": count_period(lambda q, dq, u: closed_form.accel(jnp, q, dq, u), dtype),
        "method": __doc__.split("\n\n")[1].replace("\n", " "),
    }


def cpu_ghz() -> float:
    """CPU clock [GHz] from /proc/cpuinfo ('cpu MHz'), else lscpu's max MHz, else 0."""
    try:
        with open("/proc/cpuinfo") as fh:
            mhz = [float(m) for m in re.findall(r"cpu MHz\s*:\s*([\d.]+)", fh.read())]
        if mhz:
            return max(mhz) / 1e3
    except OSError:
        pass
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, timeout=10).stdout
        m = re.search(r"CPU max MHz:\s*([\d.]+)", out)
        return float(m.group(1)) / 1e3 if m else 0.0
    except (OSError, subprocess.SubprocessError):
        return 0.0


def peak_flops(dtype="float32", cores: int | None = None, ghz: float | None = None) -> dict:
    """Theoretical peak [flop/s]: cores x GHz x (32 float32 | 16 float64) flop/cycle."""
    cores = cores or os.cpu_count() or 1
    ghz = ghz if ghz is not None else cpu_ghz()
    per_cycle = 32 if dtype == "float32" else 16
    return {"cores": cores, "ghz": ghz, "flop_per_cycle_per_core": per_cycle,
            "peak_flops": cores * ghz * 1e9 * per_cycle}
