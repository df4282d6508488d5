"""``cranejax fit`` against ``scipy.optimize.least_squares`` on the same problem, in one process.

    python -m benchmarks.fit_vs_scipy --config configs/fit_example/fit.toml --out FILE.json

Both minimise the same scaled windowed residual from the same start (the
config's), over the same unconstrained variables (the fit's z: globals
through the constraint layer, window start velocities): ours with
Levenberg–Marquardt from optimistix's parts (``cranejax.fit.model``) and the block
forward-mode Jacobian;
scipy's ``least_squares`` (trust-region reflective, ``jac="2-point"``: a
finite-difference Jacobian, one residual evaluation per variable) calling
the same compiled residual as NumPy.  Writes both final costs (½Σr²), wall
times (solve only, and the first compile of each residual apart) and the
ratio of wall times; ``reached`` says whether our final cost is at most
scipy's (+1e-6 relative).

Ours runs as ``cranejax fit`` does (``release=True``: release-and-refit of
parameters pinned at a bound).  scipy's residual is the same one restricted
to the fit's windows and free globals (``Problem.restricted``), so that its
evaluations do not also simulate the held-out windows (ours does: its pass
covers every window, the held-out ones masked).  Both cost traces are kept
(wall time from the start of each solve, ½Σr² of every evaluation), and
``ours.reach_s`` is when ours first reached scipy's final cost:
``reach_ratio`` = ours.reach_s / scipy.solve_s is the issue's speed target
(≤ 0.1).  ``--max-nfev`` stops scipy early (then say so: its final cost is
not its optimum).
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", default="configs/fit_example/fit.toml")
    ap.add_argument("--out", default="out/fit_vs_scipy.json")
    ap.add_argument("--max-nfev", type=int, default=None, help="scipy's evaluation limit (default: its own)")
    a = ap.parse_args(argv)
    import jax

    import cranejax

    cranejax.enable_cache()  # the compiled Jacobian pass of a cranejax fit of the same shapes is reused
    jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp
    from scipy.optimize import least_squares

    from cranejax.common import jsonio
    from cranejax.fit.config import load_fit_config
    from cranejax.fit.run import prepare

    cfg = load_fit_config(a.config)
    _, logs, _, specs, pb = prepare(cfg)
    n_fit = len(logs)
    wmask = (pb.windows.log < n_fit).astype(float)
    gmask = np.array([1.0 if s.log is None or s.log < n_fit else 0.0 for s in specs])
    keep = gmask > 0
    z0 = pb.z_start()
    zv0 = pb.zv_start()
    fit_rows = wmask > 0
    # ours (the compile timed apart: the first evaluation of the Jacobian pass)
    t0 = time.perf_counter()
    pb.wmask, pb.gmask = jnp.asarray(wmask), jnp.asarray(gmask)
    cost0 = pb.cost(z0, zv0)
    ours_compile = time.perf_counter() - t0
    trace = []
    blocks = pb.blocks

    def traced(*args):
        out = blocks(*args)
        r = np.asarray(out[0])
        trace.append((time.perf_counter() - t_start, 0.5 * float(np.sum(r * r))))
        return out

    pb.blocks = traced
    t_start = t0 = time.perf_counter()
    zg, zv, info = pb.solve(z0, zv0, cfg.max_steps, cfg.rtol, cfg.atol, wmask, gmask, release=True)
    ours_s = time.perf_counter() - t0
    pb.blocks = blocks
    ours_cost = pb.cost(zg, zv)
    # scipy: the same residual (forward only) over the fit's windows and free globals only
    sp = pb.restricted(wmask, gmask)
    c = sp._consts
    ones = jnp.ones((sp.windows.count,))
    n_free = int(keep.sum())
    straces = []

    def fun(x):
        r = np.asarray(sp.forward(jnp.asarray(x[:n_free]), jnp.asarray(x[n_free:].reshape(-1, pb.n_l)), ones, c)).ravel()
        straces.append((time.perf_counter() - s_start, 0.5 * float(r @ r)))
        return r

    x0 = np.concatenate([z0[keep], zv0[fit_rows].ravel()])
    t0 = time.perf_counter()
    s_start = t0
    f0 = fun(x0)
    scipy_compile = time.perf_counter() - t0
    straces.clear()
    s_start = t0 = time.perf_counter()
    sol = least_squares(fun, x0, jac="2-point", method="trf", x_scale="jac", max_nfev=a.max_nfev)
    scipy_s = time.perf_counter() - t0
    scipy_cost = float(sol.cost)
    target = scipy_cost * (1 + 1e-6)
    reach = next((t for t, f in trace if f <= target), None)

    def values_of(zgf):
        return dict(zip([s.label for s in specs if s.log is None or s.log < n_fit],
                        np.asarray(pb.values(jnp.asarray(zgf)))[keep].tolist()))

    zs = z0.copy()
    zs[keep] = sol.x[:n_free]
    body = {"config": a.config, "variables": int(x0.size), "residuals": int(f0.size),
            "windows": int(fit_rows.sum()), "free_globals": n_free,
            "start_cost": float(cost0), "ours": {"cost": ours_cost, "solve_s": ours_s, "compile_s": ours_compile,
                                                 "reach_s": reach, "steps": info["steps"],
                                                 "jacobians": info["evaluations"], "released": info["released"],
                                                 "converged": info["converged"], "message": info["message"],
                                                 "solver": "LM (optimistix parts), block Jacobian, release-and-refit",
                                                 "trace": trace},
            "scipy": {"cost": scipy_cost, "solve_s": scipy_s, "compile_s": scipy_compile, "nfev": int(sol.nfev),
                      "njev": int(sol.njev or 0), "status": int(sol.status), "message": str(sol.message),
                      "max_nfev": a.max_nfev, "solver": "scipy.optimize.least_squares trf, jac='2-point'",
                      "trace_every_10th": straces[::10]},
            "time_ratio_ours_over_scipy": ours_s / scipy_s,
            "reach_ratio": None if reach is None else reach / scipy_s,
            "reached": bool(ours_cost <= target),
            "values": {"ours": values_of(zg), "scipy": values_of(zs)}}
    jsonio.write(a.out, body)
    print(f"ours: cost {ours_cost:.6g} in {ours_s:.1f} s (scipy's final cost reached at "
          f"{'never' if reach is None else f'{reach:.1f} s'}); scipy: cost {scipy_cost:.6g} in {scipy_s:.1f} s "
          f"({sol.nfev} evaluations); ratio {ours_s / scipy_s:.3f}, to reach {body['reach_ratio']}; wrote {a.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
