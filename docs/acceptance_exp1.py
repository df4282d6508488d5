"""The acceptance measure of the shipped swing-law files on the paper's Exp. 1
(float32, 30 s, 5 ms sampling), frictionless and with the paper's friction.
Run from the repository root: python docs/acceptance_exp1.py (writes
docs/acceptance_exp1.json)."""
import json, numpy as np, jax.numpy as jnp
import cranejax as cj
from cranejax import experiments as ex
rows = {}
for name in ("paper_law", "swing_feedback", "enhanced_coupling", "scheduled"):
    ctrl = cj.load_controller(f"docs/tuning/swing_laws/{name}.json")
    for fr in (False, True):
        plant = cj.CraneParams(friction=cj.PAPER_FRICTION if fr else None)
        sc = ex.make_scenario(ex.get_experiment("1"), "proposed", plant)
        tr = cj.simulate(ctrl, sc, duration=30.0)
        s = cj.metrics.summary(tr)
        rows[f"{name}{' friction' if fr else ''}"] = {k: float(np.asarray(s[k])) for k in ("arrival_time", "sway_settling_after_arrival", "final_sway")} | {"failed": bool(tr.failed)}
        print(name, fr, rows[f"{name}{' friction' if fr else ''}"], flush=True)
json.dump(rows, open("docs/acceptance_exp1.json", "w"), indent=1)
