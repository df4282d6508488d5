"""The acceptance measure of the shipped swing-law files on the paper's Exp. 1
(float32, 30 s, 5 ms sampling), frictionless and with the paper's friction,
and on Exp. 3 case 1 (initial swings 13.78°, −16.99°), frictionless.
Run from the repository root: python docs/acceptance_exp1.py (writes
docs/acceptance_exp1.json)."""
import json

import numpy as np

import cranejax as cj
from cranejax import experiments as ex

rows = {}
for name in ("paper_law", "swing_feedback", "enhanced_coupling", "scheduled"):
    ctrl = cj.load_controller(f"docs/tuning/swing_laws/{name}.json")
    for exp, fr in (("1", False), ("1", True), ("3a", False)):
        plant = cj.CraneParams(friction=cj.PAPER_FRICTION if fr else None)
        sc = ex.make_scenario(ex.get_experiment(exp), "proposed", plant)
        tr = cj.simulate(ctrl, sc, duration=30.0)
        s = cj.metrics.summary(tr)
        key = f"{name} exp{exp}{' friction' if fr else ''}"
        rows[key] = {k: float(np.asarray(s[k])) for k in ("arrival_time", "sway_settling_after_arrival", "final_sway")}
        rows[key].update(failed=bool(tr.failed), peak_sway=float(np.max(np.asarray(cj.metrics.cargo_sway(tr)))))
        print(key, rows[key], flush=True)
json.dump(rows, open("docs/acceptance_exp1.json", "w"), indent=1)
