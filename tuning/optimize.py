"""The gradient-based tuning loop: optax optimiser, guards, history, resume.

``Tuner(cfg, out_dir).run()`` optimises the free parameters (``ParamSpace``
of ``[gains]``) of the config's law against ``Objective`` (``tuning.costs``)
on scenario batches drawn from the config's distribution.  Each iteration k:

1. picks the curriculum stage in force at k (its horizon and settle time);
2. takes the training batch (fixed, drawn once from ``run.seed``; or, with
   ``scenarios.resample``, a fresh one drawn from (seed, k));
3. evaluates J(z_k) and ∇J(z_k) in one jitted ``value_and_grad`` of
   ``tuning.problem.loss`` through ``cranejax.simulate``, then hands ∇J to the ``on_iteration`` callback, if
   any, which returns the gradient to use (the tests inject a NaN or slow a
   run down with it; see ``Tuner``);
4. **guard**: if J or any gradient entry is non-finite, or the update would
   make z non-finite, the step is *skipped* (z and the optimiser state stay
   as they were) and the history line says so (``skipped``, ``reason``);
5. otherwise applies the optax update (gradient clipping by global norm, then
   Adam by default, with the configured learning-rate schedule);
6. appends one JSON line to ``history.jsonl`` (flushed and fsync-ed), updates
   ``best_gains.json`` when J(z_k) is the best of the current stage, and
   writes ``checkpoint.npz`` atomically (temporary file + ``os.replace``).

Resume: the checkpoint holds z, the optimiser state, the best so far and the
counters after the last finished iteration.  ``--resume`` reloads it, drops
history lines past it (an iteration killed between its history line and its
checkpoint is redone, identically), and continues.  Because every input of an
iteration is a deterministic function of (config, checkpoint), a resumed run
ends with exactly the gains an uninterrupted run with the same seed reaches
(the test kills a run with SIGKILL and checks this).

Output folder::

  config.toml        the config text as given;  config.json  the resolved config
  history.jsonl      one line per iteration (+ a final line, "final": true)
  checkpoint.npz     resume state (atomic)
  best_gains.json    best controller so far, self-describing
                     (``cranejax.save_controller``: law, estimator, filter
                     options, parameters, and ``tuned_for``: the plant and the
                     scenario envelope it was tuned on); ``cranejax simulate
                     --gains`` replays it and warns outside that envelope
  final_gains.json   the controller after the last iteration (same format)
  result.json        summary: best cost/iteration, controller options, the
                     ``cranejax simulate`` command that replays the best controller
  evaluation.json, evaluation.md   held-out check (when [evaluation] n > 0)
"""

from __future__ import annotations

import io
import json
import math
import os
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
import optax

import cranejax
from cranejax.common import jsonio
from cranejax.common.io import atomic_write_bytes, existing, make_out_dir

from . import config as cfgmod
from . import distributed
from .history import read_history
from .problem import loss


class RunDirError(ValueError):
    """The output folder does not fit the request (exists without --resume, etc.)."""


# ------------------------------------------------------------------ optax
def make_schedule(ocfg: dict, iterations: int):
    lr = ocfg["learning_rate"]
    name = ocfg["schedule"]
    if name == "constant":
        sched = optax.constant_schedule(lr)
    elif name == "cosine":
        sched = optax.cosine_decay_schedule(lr, decay_steps=max(1, iterations), alpha=ocfg["final_fraction"])
    elif name == "exponential":
        sched = optax.exponential_decay(lr, transition_steps=max(1, iterations), decay_rate=ocfg["decay_rate"])
    else:  # warmup_cosine
        return optax.warmup_cosine_decay_schedule(0.0, lr, max(1, ocfg["warmup"]), max(2, iterations),
                                                  end_value=lr * ocfg["final_fraction"])
    if ocfg["warmup"] > 0:
        sched = optax.join_schedules([optax.linear_schedule(0.0, lr, ocfg["warmup"]), sched], [ocfg["warmup"]])
    return sched


def make_optimizer(ocfg: dict, iterations: int):
    """(optax transformation, schedule) from the [optimizer] section."""
    sched = make_schedule(ocfg, iterations)
    name = ocfg["name"]
    if name == "adam":
        opt = optax.adam(sched, b1=ocfg["b1"], b2=ocfg["b2"])
    elif name == "adamw":
        opt = optax.adamw(sched, b1=ocfg["b1"], b2=ocfg["b2"], weight_decay=ocfg["weight_decay"])
    elif name == "sgd":
        opt = optax.sgd(sched, momentum=ocfg["momentum"] or None)
    elif name == "rmsprop":
        opt = optax.rmsprop(sched)
    else:
        opt = optax.adabelief(sched, b1=ocfg["b1"], b2=ocfg["b2"])
    parts = [optax.clip_by_global_norm(ocfg["clip_norm"])] if ocfg["clip_norm"] > 0 else []
    return optax.chain(*parts, opt), sched


def guarded_update(optimizer, z, opt_state, J, grad):
    """Apply one optimiser step unless something is non-finite.

    Returns (z_new, opt_state_new, skipped, reason): when J or any gradient
    entry is NaN/inf, or the update would leave z non-finite, the inputs come
    back unchanged with ``skipped=True`` and a reason string."""
    if not bool(np.isfinite(np.asarray(J))):
        return z, opt_state, True, f"non-finite objective {float(J)}"
    g = np.asarray(grad)
    if not np.all(np.isfinite(g)):
        return z, opt_state, True, f"non-finite gradient ({int(np.sum(~np.isfinite(g)))} of {g.size} entries)"
    updates, new_state = optimizer.update(grad, opt_state, z)
    z_new = optax.apply_updates(z, updates)
    if not np.all(np.isfinite(np.asarray(z_new))):
        return z, opt_state, True, "update produced non-finite parameters"
    return z_new, new_state, False, None


# -------------------------------------------------------------- files
def _finite_or_none(x):
    x = float(x)
    return x if math.isfinite(x) else None


#: ``cranejax simulate``'s default control period, s.
SIMULATE_CONTROL_PERIOD = 5e-3


def simulate_command(gains_path, cfg) -> str:
    """The ``cranejax simulate`` command that replays the controller file
    ``gains_path`` on Exp. 1: the file fixes the law and its options, so the
    only flags are the plant's and the sampling's where they differ from the
    command's defaults (``--friction``, ``--continuous``, ``--control-period``),
    or, with a ``[plant]``, ``--plant`` and the ``plant.toml`` the run wrote
    beside ``gains_path`` (the plant file sets the friction and the period)."""
    parts = ["cranejax", "simulate", "--gains", gains_path]
    if cfg.get("plant") is not None:
        parts += ["--plant", os.path.join(os.path.dirname(gains_path), "plant.toml")]
        if cfg["simulation"]["continuous"]:
            parts.append("--continuous")
        return " ".join(parts)
    if cfgmod.scenario_distribution(cfg).friction:
        parts.append("--friction")
    if cfg["simulation"]["continuous"]:
        parts.append("--continuous")
    elif cfg["simulation"]["control_period"] != SIMULATE_CONTROL_PERIOD:
        parts += ["--control-period", repr(cfg["simulation"]["control_period"])]
    return " ".join(parts)


# -------------------------------------------------------------- tuner
class Tuner:
    """One tuning run writing to ``out_dir`` (see the module docstring).

    cfg: a resolved config (``tuning.config.validate``/``load``);
    config_text: the TOML text to store (default: the resolved config as JSON);
    resume: continue from ``out_dir/checkpoint.npz``;
    progress: show the tqdm bar (default: the config's ``run.progress``);
    on_iteration: ``callable(iteration, grad) -> grad`` called once per
      iteration with the iteration index k and ∇J(z_k) (a 1-D array over the
      free parameters), before the guarded update; the update uses what it returns.
      None: the gradient as computed.
    """

    def __init__(self, cfg: dict, out_dir: str, config_text: str | None = None, resume: bool = False,
                 progress: bool | None = None, on_iteration=None):
        self.cfg = cfg
        self.out = out_dir
        self.resume = resume
        self.progress = cfg["run"]["progress"] if progress is None else progress
        self.space = cfgmod.param_space(cfg)
        self.dist = cfgmod.scenario_distribution(cfg)
        self.iterations = cfg["run"]["iterations"]
        self.optimizer, self.schedule = make_optimizer(cfg["optimizer"], self.iterations)
        self.dtype = jnp.float64 if cfg["simulation"]["dtype"] == "float64" else jnp.float32
        self._vg_cache = {}
        self._train_batch = None
        self.paths = {k: os.path.join(out_dir, v) for k, v in dict(
            config="config.toml", config_json="config.json", history="history.jsonl", checkpoint="checkpoint.npz",
            best="best_gains.json", final="final_gains.json", result="result.json", plant="plant.toml").items()}
        self._prepare_dir(config_text)
        self.on_iteration = on_iteration

    # ---------------------------------------------------------- folder
    def _prepare_dir(self, config_text):
        make_out_dir(self.out, "--out")
        p = self.paths
        mine = existing(self.out, [os.path.basename(f) for f in p.values()] + ["evaluation.*"])
        if mine and not self.resume:  # never overwrite without --resume
            raise RunDirError(f"--out {self.out} already holds {', '.join(mine)} (files a tuning run writes); pass "
                              "--resume to continue that run or choose another --out")
        resolved = jsonio.loads(jsonio.dumps(self.cfg))
        if self.resume and os.path.exists(p["config_json"]):
            old = jsonio.load(p["config_json"])
            diff = _first_difference(old, resolved, ignore={("run", "iterations"), ("run", "progress")})
            if diff:
                raise RunDirError(f"--resume: config key {diff} differs from the run in {self.out}; "
                                  "only run.iterations and run.progress may change on resume")
        jsonio.write(p["config_json"], resolved)
        if config_text is None:
            config_text = jsonio.dumps(resolved, indent=2)
        if not (self.resume and os.path.exists(p["config"])):
            atomic_write_bytes(p["config"], config_text.encode())
        plant = cfgmod.plant(self.cfg)
        if plant is not None:  # the nominal crane as a plant file, for the replay command (simulate --plant)
            atomic_write_bytes(p["plant"], plant.dumps().encode())

    # ---------------------------------------------------------- pieces
    def objective(self, stage: dict):
        return cfgmod.build_objective(self.cfg, duration=stage["duration"], settle_time=stage["settle_time"])

    def value_and_grad(self, stage: dict):
        """Jitted (z, batch) -> ((J, aux), ∇J) for a curriculum stage."""
        key = (stage["duration"], stage["settle_time"])
        if key not in self._vg_cache:
            vg = jax.jit(jax.value_and_grad(loss(self.space, self.objective(stage)), has_aux=True))
            self._vg_cache[key] = distributed.data_parallel(vg)  # multi-process: over all devices
        return self._vg_cache[key]

    def batch(self, iteration: int):
        sc = self.cfg["scenarios"]
        if sc["resample"]:
            return self.dist.sample(sc["batch_size"], [self.cfg["run"]["seed"], iteration])
        if self._train_batch is None:
            self._train_batch = self.dist.sample(sc["batch_size"], self.cfg["run"]["seed"])
        return self._train_batch

    def z0(self):
        return jnp.asarray(self.space.start(), self.dtype)

    # ---------------------------------------------------------- state
    def _fresh_state(self):
        z = self.z0()
        return {"iteration": 0, "updates": 0, "skipped": 0, "z": z, "opt_state": self.optimizer.init(z),
                "best": {"stage": -1, "cost": None, "iteration": None, "z": np.asarray(z)}, "elapsed_s": 0.0}

    def _save_checkpoint(self, st):
        leaves = [np.asarray(x) for x in jax.tree.leaves(st["opt_state"])]
        meta = {"iteration": st["iteration"], "updates": st["updates"], "skipped": st["skipped"],
                "best": {k: v for k, v in st["best"].items() if k != "z"}, "elapsed_s": st["elapsed_s"],
                "n_opt_leaves": len(leaves)}
        arrays = {"z": np.asarray(st["z"]), "best_z": np.asarray(st["best"]["z"]), "meta": np.asarray(json.dumps(meta))}
        arrays.update({f"opt_{i}": x for i, x in enumerate(leaves)})
        buf = io.BytesIO()
        np.savez(buf, **arrays)
        atomic_write_bytes(self.paths["checkpoint"], buf.getvalue())

    def _load_checkpoint(self):
        with np.load(self.paths["checkpoint"]) as data:
            meta = json.loads(str(data["meta"]))
            z = jnp.asarray(data["z"], self.dtype)
            template = self.optimizer.init(z)
            treedef = jax.tree.structure(template)
            tleaves = jax.tree.leaves(template)
            leaves = [jnp.asarray(data[f"opt_{i}"], dtype=jnp.asarray(t).dtype) for i, t in enumerate(tleaves)]
            if len(leaves) != meta["n_opt_leaves"]:
                raise RunDirError("checkpoint does not match the optimizer of this config")
            best = dict(meta["best"])
            best["z"] = np.asarray(data["best_z"])
        return {"iteration": meta["iteration"], "updates": meta["updates"], "skipped": meta["skipped"], "z": z,
                "opt_state": jax.tree.unflatten(treedef, leaves), "best": best, "elapsed_s": meta["elapsed_s"]}

    def _truncate_history(self, n):
        rows = [r for r in read_history(self.paths["history"]) if r.get("iteration", 0) < n and not r.get("final")]
        text = "".join(jsonio.dumps(r) + "\n" for r in rows)
        atomic_write_bytes(self.paths["history"], text.encode())
        return rows

    def _append_history(self, row):
        with open(self.paths["history"], "a") as fh:
            fh.write(jsonio.dumps(row) + "\n")
            fh.flush()
            os.fsync(fh.fileno())

    # ---------------------------------------------------------- loop
    def run(self) -> dict:
        """Run (or continue) the optimisation; returns the result dict."""
        if self.resume and os.path.exists(self.paths["checkpoint"]):
            st = self._load_checkpoint()
            self._truncate_history(st["iteration"])
        else:
            st = self._fresh_state()
            self._truncate_history(0)
        bar = None
        if self.progress:
            from tqdm import tqdm

            bar = tqdm(total=self.iterations, initial=st["iteration"], desc="tune", unit="it", file=sys.stderr,
                       dynamic_ncols=True)
            bar.set_postfix_str("compiling (the first iteration compiles the rollout and its gradient)")
        try:
            while st["iteration"] < self.iterations:
                row = self._iterate(st)
                self._append_history(row)
                self._save_checkpoint(st)
                if bar is not None:
                    bar.update(1)
                    bar.set_postfix(cost=f"{row['cost']:.4g}" if row["cost"] is not None else "nan",
                                    best=f"{st['best']['cost']:.4g}" if st["best"]["cost"] is not None else "-",
                                    failed=row["n_failed"], skipped=st["skipped"])
        finally:
            if bar is not None:
                bar.close()
        return self._finish(st)

    def _save(self, z, which):
        """Write ``to_controller(z)`` to best_gains.json / final_gains.json
        (atomic), with the plant and envelope it is tuned on (``tuning.tuned_for``)."""
        from .tuned_for import tuned_for_record

        cranejax.save_controller(self.space.to_controller(jnp.asarray(np.asarray(z, dtype=float))), self.paths[which],
                                 tuned_for=tuned_for_record(self.cfg))

    def _params_row(self, z) -> dict:
        """History fields of z: "gains" (``Gains.to_dict()``) and, for a law
        with more parameters, "params" (the others, as lists)."""
        p = self.space.params(z)
        gains = p.pop("gains")
        return {"gains": gains, "params": p} if p else {"gains": gains}

    def _iterate(self, st) -> dict:
        k = st["iteration"]
        t0 = time.perf_counter()
        stage_idx, stage = cfgmod.stage_at(self.cfg, k)
        if stage_idx != st["best"]["stage"]:  # a new curriculum stage: costs are not comparable
            st["best"] = {"stage": stage_idx, "cost": None, "iteration": None, "z": np.asarray(st["z"])}
        vg = self.value_and_grad(stage)
        (J, aux), grad = vg(st["z"], self.batch(k))
        if self.on_iteration is not None:
            grad = self.on_iteration(k, grad)
        J_f = float(J)
        grad_norm = float(jnp.sqrt(jnp.sum(grad * grad)))
        lr = float(self.schedule(st["updates"]))
        z_before = st["z"]
        if math.isfinite(J_f) and (st["best"]["cost"] is None or J_f < st["best"]["cost"]):
            st["best"] = {"stage": stage_idx, "cost": J_f, "iteration": k, "z": np.asarray(z_before)}
            self._save(z_before, "best")
        z_new, opt_new, skipped, reason = guarded_update(self.optimizer, st["z"], st["opt_state"], J, grad)
        st["z"], st["opt_state"] = z_new, opt_new
        st["skipped" if skipped else "updates"] += 1
        st["iteration"] = k + 1
        dt_ = time.perf_counter() - t0
        st["elapsed_s"] += dt_
        n_failed = int(aux["n_failed"])
        if k == 0 and n_failed:
            print(
                f"cranejax tune: warning: the start gains fail (diverge, leave the cable bounds or swing to 90°) "
                f"in {n_failed} of {self.cfg['scenarios']['batch_size']} training scenarios; failures cost "
                f"cost.failure_penalty each and their gradients are "
                f"{'dropped' if self.cfg['cost']['failed'] == 'mask' else 'kept'}. "
                "Starting from sane gains ([controller.gains], see configs/tune_exp1.toml) or a short first curriculum "
                "stage usually helps.",
                file=sys.stderr,
            )
        return {
            "iteration": k, "stage": stage_idx, "duration": stage["duration"], "settle_time": stage["settle_time"],
            "cost": _finite_or_none(J_f), "terms": {n: _finite_or_none(v) for n, v in aux["terms"].items()},
            "n_failed": n_failed, "batch_size": self.cfg["scenarios"]["batch_size"],
            "grad_norm": _finite_or_none(grad_norm), "lr": lr, "skipped": skipped, "reason": reason,
            "best_cost": st["best"]["cost"], "time_s": dt_, "elapsed_s": st["elapsed_s"],
            **self._params_row(z_before),
        }

    def _finish(self, st) -> dict:
        stage_idx, stage = cfgmod.stage_at(self.cfg, max(0, self.iterations - 1))
        vg = self.value_and_grad(stage)
        (J, aux), _ = vg(st["z"], self.batch(self.iterations))
        J_f = float(J)
        if stage_idx == st["best"]["stage"] and math.isfinite(J_f) and (st["best"]["cost"] is None or J_f < st["best"]["cost"]):
            st["best"] = {"stage": stage_idx, "cost": J_f, "iteration": self.iterations, "z": np.asarray(st["z"])}
            self._save(st["z"], "best")
        if st["best"]["cost"] is None:  # every iteration non-finite: keep the start
            self._save(st["best"]["z"], "best")
        self._save(st["z"], "final")
        rows = read_history(self.paths["history"])
        if not rows or not rows[-1].get("final"):
            self._append_history({"iteration": self.iterations, "final": True, "stage": stage_idx,
                                  "cost": _finite_or_none(J_f),
                                  "terms": {n: _finite_or_none(v) for n, v in aux["terms"].items()},
                                  "n_failed": int(aux["n_failed"]), **self._params_row(st["z"])})
        result = {
            "iterations": self.iterations, "iterations_done": st["iteration"], "updates": st["updates"],
            "skipped": st["skipped"],
            "final_cost": _finite_or_none(J_f), "best_cost": st["best"]["cost"], "best_iteration": st["best"]["iteration"],
            "best_stage": st["best"]["stage"], "elapsed_s": st["elapsed_s"],
            "best_gains": self.paths["best"], "final_gains": self.paths["final"],
            "controller": dict(self.cfg["controller"]), "parameters": self.space.size,
            "simulate_command": simulate_command(self.paths["best"], self.cfg),
        }
        if self.cfg["evaluation"]["n"] and distributed.is_writer():  # the others would repeat process 0's check
            from .evaluate import evaluate_run

            result["evaluation"] = evaluate_run(self.cfg, self.paths["best"], self.out)
        jsonio.write(self.paths["result"], result)
        return result


def _first_difference(a, b, ignore=(), path=()):
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            if (path + (k,)) in ignore:
                continue
            if k not in a or k not in b:
                return ".".join(path + (k,))
            d = _first_difference(a[k], b[k], ignore, path + (k,))
            if d:
                return d
        return None
    return None if a == b else ".".join(path) or "config"
