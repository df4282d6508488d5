"""In a multi-process tuning run only the writing process (process 0) runs
the held-out check at the end; the others stop after the last step (that
process 0 does run it is checked by the CLI tests' evaluation files)."""

from __future__ import annotations

import tomllib

from test_tuning_cli import TINY

from tuning import config as cfgmod
from tuning import distributed
from tuning import evaluate as evaluate_mod
from tuning.optimize import Tuner

CFG = TINY.replace("iterations = 6", "iterations = 1") + "[evaluation]\nn = 2\nduration = 0.5\nsettle_time = 0.3\n"


def test_a_process_other_than_0_does_not_evaluate(tmp_path, monkeypatch):
    calls = []
    monkeypatch.setattr(evaluate_mod, "evaluate_run", lambda cfg, best, out: calls.append(out) or {"n": 2})
    monkeypatch.setattr(distributed, "is_writer", lambda: False)
    result = Tuner(cfgmod.validate(tomllib.loads(CFG)), str(tmp_path / "run")).run()
    assert calls == [] and "evaluation" not in result
