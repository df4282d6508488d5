"""In a multi-process tuning run only the writing process (process 0) runs
the held-out check at the end; the others stop after the last step.

The gate is ``Tuner._finish``'s ``distributed.is_writer()``, not the
gradient: the runs here take a stand-in for the jitted value and gradient
(a quadratic of z, no simulation, nothing to compile; the real one cost a
14 s compilation), so every other part of ``Tuner.run`` (the loop, the
guard, history, checkpoint, best/final gains, result.json) runs as usual.
Mutations that fail: dropping ``and distributed.is_writer()`` (the other
process evaluates), or negating it (the writer does not)."""

from __future__ import annotations

import tomllib

import jax.numpy as jnp
from test_tuning_cli import TINY

from tuning import config as cfgmod
from tuning import distributed
from tuning import evaluate as evaluate_mod
from tuning.optimize import Tuner

CFG = TINY.replace("iterations = 6", "iterations = 1") + "[evaluation]\nn = 2\nduration = 0.5\nsettle_time = 0.3\n"


def _quadratic_value_and_grad(self, stage):
    """(z, batch) -> ((J, aux), ∇J) of J = |z|², in the shape of ``Tuner.value_and_grad``'s."""
    def vg(z, batch):
        J = jnp.sum(z * z)
        return (J, {"n_failed": jnp.asarray(0), "terms": {"tracking": J}}), 2 * z
    return vg


def test_only_the_writer_evaluates(tmp_path, monkeypatch):
    calls = []
    monkeypatch.setattr(evaluate_mod, "evaluate_run", lambda cfg, best, out: calls.append(out) or {"n": 2})
    monkeypatch.setattr(Tuner, "value_and_grad", _quadratic_value_and_grad)
    cfg = cfgmod.validate(tomllib.loads(CFG))
    monkeypatch.setattr(distributed, "is_writer", lambda: False)
    other = Tuner(cfg, str(tmp_path / "other"))
    assert "evaluation" not in other.run() and calls == []
    monkeypatch.setattr(distributed, "is_writer", lambda: True)
    writer = Tuner(cfg, str(tmp_path / "writer"))
    assert writer.run()["evaluation"] == {"n": 2} and calls == [str(tmp_path / "writer")]
