"""The worked example's last step: design a controller on the fitted plant and evaluate it on the true one.

    python configs/fit_example/tune_and_evaluate.py --fit out/fit_example/fit --out out/fit_example/evaluate.json

The controller is the LQR baseline designed (Section IV weights) on a plant: the nominal base plant the fit
started from, the fitted plant (DIR/plant.toml) and, for reference, the true plant. Each runs the same moves on
the true crane (true_plant.toml, cargo 1.3 kg, Table II sensors with noise), 20 s; the script writes final
errors, peak and residual swing per design. (The LQR's only plant knowledge is the model it is designed on, so
what a better model buys shows up directly.  The gradient-tuned step of the example is ``tune.toml`` here: a
law tuned by ``cranejax tune`` on the fitted plant, judged on the true one with ``python -m tuning.evaluate
--plant true_plant.toml``; docs/fit.md, "The worked example".)
"""

from __future__ import annotations

import argparse
import os

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
MOVES = [((0.0, 0.3, 0.3, 0.0, 0.0), (0.6, 0.6, 0.6)), ((0.0, 0.5, 0.6, 0.0, 0.0), (-0.4, 0.25, 0.35))]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--fit", default="out/fit_example/fit", help="the cranejax fit output folder")
    ap.add_argument("--out", default="out/fit_example/evaluate.json")
    ap.add_argument("--duration", type=float, default=20.0)
    a = ap.parse_args(argv)
    import jax

    jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp

    import cranejax as cj
    from cranejax.common import jsonio
    from cranejax.plant.description import load_plant

    true = load_plant(os.path.join(HERE, "true_plant.toml"))
    designs = {"base plant": load_plant(os.path.join(HERE, "base_plant.toml")).params,
               "fitted plant": load_plant(os.path.join(a.fit, "plant.toml")).params,
               "true plant": true.params}
    kw = true.scenario_kwargs()
    batch = cj.stack_scenarios([cj.scenario(**dict(kw, seed=i), start=s, target=t) for i, (s, t) in enumerate(MOVES)])
    results = {}
    for name, plant in designs.items():
        ctrl = cj.build_controller("lqr", params=plant, design_target=MOVES[0][1])
        tr = cj.simulate(ctrl, batch, duration=a.duration, dt=true.dt, control_period=true.control_period,
                         dtype=jnp.float64)
        m = cj.metrics.summary(tr)
        fe = np.abs(np.asarray(m["final_error"]))
        results[name] = {"design_m_c_kg": float(plant.m_c), "design_m_t_kg": float(plant.m_t),
                         "design_J_kgm2": float(plant.J),
                         "final_abs_error": {"theta_s_deg": np.degrees(fe[:, 0]).tolist(), "x_m": fe[:, 1].tolist(),
                                             "l_m": fe[:, 2].tolist()},
                         "peak_swing_deg": np.degrees(np.asarray(m["peak_swing"])).tolist(),
                         "residual_swing_deg": np.degrees(np.asarray(m["residual_swing"])).tolist(),
                         "failed": np.asarray(m["failed"]).tolist()}
        print(f"{name:>13}: |e_l| {fe[:, 2]} m, |e_x| {fe[:, 1]} m, |e_θs| {np.degrees(fe[:, 0])}°, "
              f"residual swing {np.degrees(np.asarray(m['residual_swing']))}°")
    jsonio.write(a.out, {"moves": MOVES, "true_plant": "true_plant.toml", "results": results})
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
