"""The main job's summary names every controller with its held-out numbers and
the best one; its task config is a valid `cranejax tune` config for each law.
(The job itself runs in about a minute or more; it is not run here.)"""

from __future__ import annotations

import os

from studies import main_job
from tuning import config as cfgmod


def _r(share, failed, n=32):
    return {"residual_swing_10s_deg": {"share_below_0.5deg": share}, "failed": failed, "n": n}


def test_summary_names_the_controllers_and_the_best():
    heldout = {"results": {"paper gains": _r(0.0, 32), "LQR (1 kg nominal)": _r(0.656, 11),
                           "paper's law, tuned": _r(0.375, 0), "swing feedback, tuned": _r(1.0, 0)}}
    tuning = {"paper's law, tuned": {"best_cost": 12.37, "iterations_done": 20},
              "swing feedback, tuned": {"best_cost": 0.715, "iterations_done": 20}}
    text = "\n".join(main_job.summary_lines(heldout, 32, 20.0, tuning))
    assert "| LQR (1 kg nominal) | 11 of 32 | 66 % |" in text
    assert "| swing feedback, tuned | 0 of 32 | 100 % |" in text
    assert "Best here: **swing feedback, tuned**" in text
    assert "best training cost 0.715 after 20 iterations" in text


def _f(share, ex_m, within, fx):
    tol = {"theta_s_deg": 0.5, "x_m": 0.01, "l_m": 0.01}
    return {**_r(share, 0), "final_error": {"x_m": {"max_abs": ex_m}},
            "share_within_tolerance": {"all": within, "tolerance": tol}, "peak_input": {"F_x_N": fx}}


def test_summary_shows_the_friction_section_when_given():
    heldout = {"results": {"swing feedback, tuned": _r(1.0, 0)}}
    tuning = {"swing feedback, tuned": {"best_cost": 0.715, "iterations_done": 20}}
    friction = {"results": {"swing feedback, tuned": _f(0.0, 0.59148, 0.0, 41.7),
                            "friction_swing (shipped)": _f(0.844, 0.00076, 1.0, 1174.7)}}
    without = "\n".join(main_job.summary_lines(heldout, 32, 20.0, tuning))
    text = "\n".join(main_job.summary_lines(heldout, 32, 20.0, tuning, friction))
    assert "friction" not in without.split("## Held-out")[1].split("Figures")[0]
    assert "## The same moves with the paper's friction" in text
    assert "within 0.5°, 10 mm, 10 mm" in text
    assert "| swing feedback, tuned | 0 of 32 | 0 % | 591.5 mm | 0 % | 42 N |" in text
    assert "| friction_swing (shipped) | 0 of 32 | 84 % | 0.8 mm | 100 % | 1175 N |" in text


def test_the_task_config_loads_for_both_laws(tmp_path):
    laws = []
    for law, _label, params in main_job.LAWS:
        path = tmp_path / f"{law}.toml"
        path.write_text(main_job.task_config(law, params, iterations=3))
        cfg, _ = cfgmod.load(str(path))
        laws.append(cfg["controller"]["law"])
        assert cfg["evaluation"]["n"] == 0 and cfg["scenarios"]["batch_size"] == 8
        assert not cfg["scenarios"].get("friction", False)
    assert laws == ["proposed", "swing_feedback"]
    path = tmp_path / "friction.toml"
    path.write_text(main_job.task_config("swing_feedback", main_job.LAWS[1][2], friction=True))
    cfg, _ = cfgmod.load(str(path))
    assert cfg["scenarios"]["friction"] is True


def test_the_shipped_friction_law_exists():
    label, path = main_job.FRICTION_LAW
    assert label.startswith("friction_swing") and os.path.isfile(path)
    assert main_job.FRICTION_BESIDE in [lab for _law, lab, _p in main_job.LAWS]
