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
from tuning import cli, main_job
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
