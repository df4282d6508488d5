"""In a multi-process tuning run only the writing process (process 0) runs
the held-out check at the end; the others stop after the last step."""

from __future__ import annotations

import tomllib

from test_tuning_cli import TINY

from tuning import config as cfgmod
from tuning import distributed
from tuning import evaluate as evaluate_mod
from tuning.optimize import Tuner

CFG = TINY.replace("iterations = 6", "iterations = 1") + "[evaluation]\nn = 2\nduration = 0.5\nsettle_time = 0.3\n"


def test_only_the_writer_evaluates(tmp_path, monkeypatch):
    calls = []
    monkeypatch.setattr(evaluate_mod, "evaluate_run", lambda cfg, best, out: calls.append(out) or {"n": 2})
    cfg = cfgmod.validate(tomllib.loads(CFG))
    monkeypatch.setattr(distributed, "is_writer", lambda: False)
    other = Tuner(cfg, str(tmp_path / "other"))
    assert "evaluation" not in other.run() and calls == []
    monkeypatch.setattr(distributed, "is_writer", lambda: True)
    writer = Tuner(cfg, str(tmp_path / "writer"))
    writer._vg_cache = other._vg_cache  # the same config's compiled gradient: one compilation for both runs
    assert writer.run()["evaluation"] == {"n": 2} and calls == [str(tmp_path / "writer")]
