"""In a multi-process tuning run only the writing process (process 0) runs
the held-out check at the end; the others stop after the last step.

The gate is ``Tuner._finish``'s ``distributed.is_writer()``, not the
gradient: the two runs here take a stand-in for the jitted value and
gradient (J = |z|², and zeros shaped like the real aux), so nothing is
compiled (the real one cost a 14 s compilation); the real one is traced
(``jax.eval_shape``: ``Tuner.value_and_grad`` and ``tuning.problem.loss``
run, nothing compiles) to give the stand-in its output structure.  Every
other part of ``Tuner.run`` (the loop, the guard, history, checkpoint,
best/final gains, result.json) runs as usual.  Mutations that fail:
dropping ``and distributed.is_writer()`` (the other process evaluates),
or negating it (the writer does not)."""

from __future__ import annotations

import tomllib

import jax
import jax.numpy as jnp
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
    probe = Tuner(cfg, str(tmp_path / "probe"))
    (J, aux), grad = jax.eval_shape(probe.value_and_grad(cfgmod.stage_at(cfg, 0)[1]), probe.z0(), probe.batch(0))
    assert J.shape == () and grad.shape == probe.z0().shape and set(aux) >= {"n_failed", "terms"}

    def stand_in(self, stage):
        def vg(z, batch):
            return (jnp.sum(z * z), jax.tree.map(lambda s: jnp.zeros(s.shape, s.dtype), aux)), 2 * z
        return vg

    monkeypatch.setattr(Tuner, "value_and_grad", stand_in)
    monkeypatch.setattr(distributed, "is_writer", lambda: False)
    other = Tuner(cfg, str(tmp_path / "other"))
    assert "evaluation" not in other.run() and calls == []
    monkeypatch.setattr(distributed, "is_writer", lambda: True)
    writer = Tuner(cfg, str(tmp_path / "writer"))
    assert writer.run()["evaluation"] == {"n": 2} and calls == [str(tmp_path / "writer")]
