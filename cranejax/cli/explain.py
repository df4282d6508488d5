"""Why a simulated run failed, in words: which limit was hit (the value and
the bound), when, and what to try next.  Pure functions of NumPy values, so
``cranejax simulate`` and ``cranejax plot`` say the same thing.

The simulator stops integrating a scenario at the end of the control period
in which its state went non-finite, its cable left (l_min, l_max) or a swing
angle reached ±90° (Assumption 1 of the paper: the cargo stays below the
jib), and freezes it at the last good state (``Trajectory.fail_reason``
codes 1, 2, 3).  The crossing itself happened within that period, so the
value reported is the last recorded one next to the bound.
"""

from __future__ import annotations

import numpy as np

from ..common.units import DEG_PER_RAD

#: exit code of ``cranejax simulate --check`` when a run failed (2 is a bad input)
CHECK_FAILED = 1

#: a shipped tuned controller file that passes Exp. 1 (repository path)
TUNED_FILE = "docs/tuning/swing_laws/swing_feedback.json"


def limit_hit(reason: int, q_last, l_min: float, l_max: float) -> str:
    """The limit a failed run hit, e.g. ``swing angle θ1 reached the ±90°
    limit (last good value 88.3°)``; ``q_last``: (5,) the frozen state."""
    q = np.asarray(q_last, dtype=float)
    if reason == 3:
        i = int(np.argmax(np.abs(q[3:])))
        return (f"swing angle θ{i + 1} reached the ±90° limit (last good value {q[3 + i] * DEG_PER_RAD:.1f}°; "
                "the cargo would rise above the jib)")
    if reason == 2:
        near = l_min if abs(q[2] - l_min) < abs(q[2] - l_max) else l_max
        return (f"cable length l left ({l_min:g}, {l_max:g}) m at the {'lower' if near == l_min else 'upper'} bound "
                f"{near:g} m (last good value {q[2]:.4g} m)")
    if reason == 1:
        return "the state became non-finite (inf or NaN)"
    return ""


def failure_lines(name: str, reason: int, fail_time: float, q_last, l_min: float, l_max: float, *,
                  peak_swing_deg: float, paper_gains: bool, friction: bool, law: str) -> list:
    """The lines ``cranejax simulate`` prints for a failed run ``name``:
    what happened, why (when it is known), what to try next."""
    lines = [(f"{name}: FAILED at {fail_time:.2f} s: {limit_hit(reason, q_last, l_min, l_max)}; peak swing "
             f"{peak_swing_deg:.3g}° up to then")]
    if paper_gains and law == "proposed" and not friction:
        lines.append("  why: the paper's printed gains destabilise its experiments in this frictionless model: "
                     "they were tuned on hardware with heavy friction, and here the only damping is the virtual "
                     "damper φ = 0.1 (far below critical), so the swing is pumped past 90° (docs/findings/)")
    elif reason == 1:
        lines.append("  why: the integration blew up; a smaller --dt or --x64 tells a stiff step from a real "
                     "instability")
    tries = [f"--gains {TUNED_FILE} (a tuned swing-aware law shipped with the repository)"]
    if law != "lqr":
        tries.append("--controller lqr (the full-state baseline)")
    if reason == 2:
        tries.append("a target cable length farther from the bounds, or a larger barrier gain kl")
    lines.append("  try: " + "; ".join(tries) + f". --check makes a failed run exit with code {CHECK_FAILED}")
    return lines

