"""Check the worked example's fit against the truth it was made from.

    python configs/fit_example/check_targets.py --fit out/fit_example/fit [--out FILE.json]

Reads DIR/fit.json and reports, per parameter, the error against the true value (true_plant.toml and the cargo
of each log in make_logs.py), whether the truth lies within ±3 SE, and the flags. Then the held-out logs'
windowed prediction error at the true parameters, under the same windowing as the fit's validation (window
start velocities and the held-out log's m_c estimated, the rest held), against the fitted parameters' error.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))


def truth() -> dict:
    sys.path.insert(0, HERE)
    from make_logs import CARGO

    from cranejax.plant.description import load_plant

    p = load_plant(os.path.join(HERE, "true_plant.toml")).params
    t = {"m_t": float(p.m_t), "J": float(p.J)}
    for i, m in enumerate(CARGO.values()):
        t[f"m_c[{i}]"] = m
    for k, axis in enumerate(("slew", "trolley", "hoist")):
        for j, f in enumerate(("f1", "f2", "f3")):
            t[f"{axis}_{f}"] = float(np.asarray(getattr(p.friction, f))[k])
    return t


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--fit", default="out/fit_example/fit")
    ap.add_argument("--config", default=os.path.join(HERE, "fit.toml"))
    ap.add_argument("--out", default=None, help="default: DIR/targets.json")
    a = ap.parse_args(argv)
    import jax

    import cranejax

    cranejax.enable_cache()  # the compiled Jacobian pass of a cranejax fit of the same shapes is reused
    jax.config.update("jax_enable_x64", True)
    from cranejax.common import jsonio
    from cranejax.fit.config import load_fit_config
    from cranejax.fit.run import prepare, windowed_error

    with open(os.path.join(a.fit, "fit.json")) as fh:
        body = json.load(fh)
    t = truth()
    rows = []
    for r in body["parameters"]:
        true = t[r["name"]]
        err = (r["value"] - true) / true
        rob = r.get("se_robust")
        rows.append({"name": r["name"], "true": true, "value": r["value"], "se": r["se"], "rel_error": err,
                     "error_over_se": abs(r["value"] - true) / r["se"] if r["se"] > 0 else None,
                     "within_3se": bool(abs(r["value"] - true) <= 3 * r["se"]), "se_robust": rob,
                     "within_3se_robust": None if rob is None else bool(abs(r["value"] - true) <= 3 * rob),
                     "warning": r["warning"]})
        print(f"{r['name']:<12} true {true:<8.4g} fitted {r['value']:<10.5g} ± {r['se']:<9.2g} error {err:+.2%}  "
              f"{'inside' if rows[-1]['within_3se'] else 'OUTSIDE'} ±3 SE"
              + ("" if rob is None else f" (robust SE {rob:.2g}: "
                 f"{'inside' if rows[-1]['within_3se_robust'] else 'OUTSIDE'})") + f"  {r['warning']}")
    out = {"parameters": rows}
    cfg = load_fit_config(a.config)
    if cfg.validate_logs:
        _, logs, _, specs, pb = prepare(cfg)
        n_fit = len(logs)
        val_w = (pb.windows.log >= n_fit).astype(float)
        g_val = np.array([1.0 if s.log is not None and s.log >= n_fit else 0.0 for s in specs])
        true_vals = np.array([t[s.label] if s.label in t else t[s.name] for s in specs])
        for i, s in enumerate(specs):  # the held-out m_c starts where the fit's validation started it
            if g_val[i]:
                true_vals[i] = s.start
        zt = pb.z_of(true_vals)
        e_true = windowed_error(pb, zt, val_w, g_val, cfg)
        e_fit = body["validation"]["fitted"]
        out["validation"] = {"true": e_true, "fitted": e_fit, "start": body["validation"]["start"],
                             "ratio_fitted_over_true": e_fit["rms"] / e_true["rms"]}
        print(f"validation windowed RMS (σ units): true {e_true['rms']:.4g}, fitted {e_fit['rms']:.4g}, "
              f"start {body['validation']['start']['rms']:.4g}; ratio fitted/true {e_fit['rms'] / e_true['rms']:.3f}")
    path = a.out or os.path.join(a.fit, "targets.json")
    jsonio.write(path, out)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
