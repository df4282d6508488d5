"""A run shorter than the residual-swing window has no residual swing (NaN,
not 0: a tune run's short held-out check then shows none), and the held-out
tools refuse evaluations shorter than ``RESIDUAL_AFTER`` with one line naming
the key or flag (``tuning.report`` used to crash on them)."""

from __future__ import annotations

import numpy as np
import pytest

import cranejax as cj
from cranejax import metrics
from cranejax.common import jsonio
from studies import main_job
from tuning import cli
from tuning.figures import RESIDUAL_AFTER


def _fake(T, dt):
    t = np.arange(T) * dt
    q = np.zeros((T, 5))
    q[:, 3] = 0.01
    return cj.Trajectory(t=t, q=q, dq=np.zeros((T, 5)), u=np.zeros((T, 3)), m_hat=np.ones(T), controller_state=None,
                         target=np.zeros(3), failed=np.asarray(False), fail_time=np.asarray(np.inf))


def test_residual_swing_of_a_run_that_ends_too_early_is_nan():
    assert float(metrics.residual_swing(_fake(11, 1.0), 5.0)) == pytest.approx(0.01)
    assert np.isnan(float(metrics.residual_swing(_fake(5, 1.0), 5.0)))  # t ends at 4 s


def _config(tmp_path, duration, n=4):
    text = main_job.task_config("proposed", iterations=1)
    text = text.replace("[evaluation]\nn = 0\n", f"[evaluation]\nn = {n}\n").replace("duration = 20.0", f"duration = {duration}")
    path = tmp_path / "tune.toml"
    path.write_text(text)
    return str(path)


def test_evaluate_refuses_a_short_duration(tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        cli.evaluate_main(["--config", _config(tmp_path, 20.0, n=0), "--duration", "8", "--out", str(tmp_path / "o")])
    assert e.value.code == 2
    assert f"--duration: must be > {RESIDUAL_AFTER:g} s" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_report_refuses_a_run_with_a_short_evaluation(tmp_path, capsys):
    run = tmp_path / "run"
    run.mkdir()
    jsonio.write(str(run / "config.json"), {"evaluation": {"duration": 6.0, "n": 8}})
    jsonio.write(str(run / "best_gains.json"), cj.controller_to_dict(cj.build_controller("proposed")))
    with pytest.raises(SystemExit) as e:
        cli.report_main(["--run", f"tuned={run}", "--out", str(tmp_path / "o")])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert f"evaluation.duration: must be > {RESIDUAL_AFTER:g} s" in err and str(run) in err
    assert not (tmp_path / "o").exists()


def test_evaluate_judges_on_the_plant_of_plant(tmp_path, monkeypatch, capsys):
    """``--plant FILE``: the held-out moves run on that crane (its m_t, J and
    friction), the baselines are still designed on the config's plant; a
    missing file is one line naming --plant, exit 2, nothing written.
    Mutation that fails: dropping the ``cfg["plant"]`` replacement."""
    import os

    from cranejax.plant.description import load_plant
    from tuning import evaluate

    cfg = _config(tmp_path, 20.0, n=3)
    with open(cfg) as fh:  # friction from the plant, not named in [scenarios]
        text = fh.read().replace("friction = false\n", "")
    with open(cfg, "w") as fh:
        fh.write(text)
    with pytest.raises(SystemExit) as e:
        cli.evaluate_main(["--config", cfg, "--plant", str(tmp_path / "none.toml"), "--out", str(tmp_path / "o")])
    assert e.value.code == 2 and "--plant" in capsys.readouterr().err.strip().splitlines()[-1]
    assert not (tmp_path / "o").exists()

    true = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "configs", "fit_example",
                        "true_plant.toml")
    seen = {}
    monkeypatch.setattr(evaluate, "write_results", lambda out, c, ctrls, scen, setup: seen.update(scen=scen, setup=setup))
    assert cli.evaluate_main(["--config", cfg, "--plant", true, "--out", str(tmp_path / "o")]) == 0
    want = load_plant(true).params
    plant = seen["scen"].plant
    np.testing.assert_allclose(np.asarray(plant.m_t), want.m_t)
    np.testing.assert_allclose(np.asarray(plant.J), want.J)
    np.testing.assert_allclose(np.asarray(plant.friction.f1)[..., 1], want.friction.f1[1])
    assert seen["setup"]["plant"] == true
