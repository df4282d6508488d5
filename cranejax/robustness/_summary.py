"""Per-scenario metrics of a batch, success criteria and summary statistics."""

from __future__ import annotations

import math

import numpy as np

from ._config import METRICS, SIGNED_METRICS


def batch_metrics(traj, m_c_true, residual_after: float, sway_tolerance: float | None = None) -> dict:
    """Per-scenario metrics (see ``METRICS``, except ``success``) of a batched trajectory:
    ``cranejax.metrics.table``, the one metric table (float64 arrays of shape (B,);
    ``m_c_true`` (B,) kg; a failed scenario's final errors, residual swing, settling times
    and final m̂_c are NaN)."""
    from ..analysis.metrics import table

    return table(traj, m_c_true, residual_after, sway_tolerance)


def success(m: dict, criteria: dict) -> np.ndarray:
    """1.0 where a scenario did not fail and met every criterion, shape (N,).
    NaN metrics count as a miss."""
    with np.errstate(invalid="ignore"):
        ok = m["failed"] == 0
        ok &= np.abs(m["final_error_theta_s_deg"]) <= criteria["max_final_error_theta_s_deg"]
        ok &= np.abs(m["final_error_x_m"]) <= criteria["max_final_error_x_m"]
        ok &= np.abs(m["final_error_l_m"]) <= criteria["max_final_error_l_m"]
        ok &= m["residual_swing_deg"] <= criteria["max_residual_swing_deg"]
        ok &= m["peak_swing_deg"] <= criteria["max_peak_swing_deg"]
        for axis in ("theta_s", "x", "l"):
            ok &= m[f"settling_time_{axis}_s"] <= criteria["max_settling_time_s"]
        ok &= m["swing_settling_time_s"] <= criteria["max_swing_settling_time_s"]
        ok &= np.abs(m["m_hat_error_kg"]) <= criteria["max_abs_m_hat_error_kg"]
        if math.isfinite(criteria.get("max_sway_settling_after_arrival_s", math.inf)):
            ok &= m["sway_settling_after_arrival_s"] <= criteria["max_sway_settling_after_arrival_s"]
    return ok.astype(float)


def criteria_text(criteria: dict) -> str:
    parts = ["not failed"]
    names = {
        "max_final_error_theta_s_deg": "|final e_θs| <= {} deg", "max_final_error_x_m": "|final e_x| <= {} m",
        "max_final_error_l_m": "|final e_l| <= {} m", "max_residual_swing_deg": "residual swing <= {} deg",
        "max_peak_swing_deg": "peak swing <= {} deg", "max_settling_time_s": "settling times (θs, x, l) <= {} s",
        "max_swing_settling_time_s": "swing settling time <= {} s", "max_abs_m_hat_error_kg": "|m̂c error| <= {} kg",
        "max_sway_settling_after_arrival_s": "sway within tolerance <= {} s after arrival",
    }
    for k, fmt in names.items():
        if math.isfinite(criteria.get(k, math.inf)):
            parts.append(fmt.format(criteria[k]))
    return " and ".join(parts)


def percentile(values, q):
    """Linear-interpolation percentile that handles +inf exactly (the limit:
    inf as soon as the upper neighbour is inf and the weight on it is > 0).
    NaN values are dropped.  Returns nan for an empty array."""
    v = np.sort(np.asarray(values, dtype=float)[~np.isnan(values)])
    if v.size == 0:
        return math.nan
    pos = q / 100.0 * (v.size - 1)
    lo, hi = int(math.floor(pos)), int(math.ceil(pos))
    frac = pos - lo
    if frac == 0 or v[lo] == v[hi]:
        return float(v[lo])
    if math.isinf(v[hi]) or math.isinf(v[lo]):
        return math.inf if v[hi] > 0 else float(v[lo])
    return float(v[lo] + (v[hi] - v[lo]) * frac)


PERCENTILES = (5, 25, 50, 75, 95)


def describe(values) -> dict:
    """Percentiles p5..p95, min, max, mean (null when any value is inf) and
    n_inf of ``values``."""
    v = np.asarray(values, dtype=float)
    out = {f"p{q}": percentile(v, q) for q in PERCENTILES}
    finite = v[np.isfinite(v)]
    out["min"] = float(np.min(v)) if v.size else math.nan
    out["max"] = float(np.max(v)) if v.size else math.nan
    out["mean"] = float(np.mean(v)) if v.size and finite.size == v.size else None
    out["n_inf"] = int(np.sum(np.isinf(v)))
    return out


def controller_summary(m: dict, groups: np.ndarray, group_labels: list) -> dict:
    """Summary of one controller's per-scenario metrics ``m`` (arrays (N,),
    including ``success``); ``groups`` (N,) group index of each row."""
    n = len(m["failed"])
    failed = m["failed"] > 0
    ok = ~failed
    stats = {}
    for name in METRICS:
        if name in ("success", "failed", "nonfinite", "fail_time_s"):
            continue
        v = m[name][ok]
        if name in SIGNED_METRICS:
            v = np.abs(v)
        stats[name if name not in SIGNED_METRICS else f"abs_{name}"] = describe(v)
    by_group = {}
    for gi, label in enumerate(group_labels):
        sel = groups == gi
        if np.any(sel):
            by_group[label] = {"n": int(sel.sum()), "n_failed": int(failed[sel].sum()),
                               "success_rate": float(m["success"][sel].mean())}
    ft = m["fail_time_s"][failed]
    return {
        "n": n,
        "n_success": int(m["success"].sum()),
        "success_rate": float(m["success"].mean()) if n else math.nan,
        "n_failed": int(failed.sum()),
        "failure_rate": float(failed.mean()) if n else math.nan,
        "fail_time_s": describe(ft) if ft.size else None,
        "n_nonfinite": int((m["nonfinite"] > 0).sum()),
        "n_ok": int(ok.sum()),
        "metrics": stats,
        "by_group": by_group,
    }
