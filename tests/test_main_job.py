"""The main job's summary names every controller with its held-out numbers and
the best one; its task config is a valid `cranejax tune` config for each law.
(The job itself runs in about a minute or more; it is not run here.)"""

from __future__ import annotations

from tuning import config as cfgmod
from tuning import main_job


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


def test_the_task_config_loads_for_both_laws(tmp_path):
    laws = []
    for law, _label, params in main_job.LAWS:
        path = tmp_path / f"{law}.toml"
        path.write_text(main_job.QUICK_TUNE.format(iterations=3, law=law, params=params))
        cfg, _ = cfgmod.load(str(path))
        laws.append(cfg["controller"]["law"])
        assert cfg["evaluation"]["n"] == 0 and cfg["scenarios"]["batch_size"] == 8
    assert laws == ["proposed", "swing_feedback"]
