"""Data-parallel tuning over the processes of a ``jax.distributed`` run
(``cranejax tune --coordinator HOST:PORT --num-processes N --process-id I``,
or under ``srun``; set up by ``cranejax.common.devices.start_processes``).

Every process holds the same config, draws the same scenario batch and keeps
the same optimiser state.  Each iteration's objective and gradient are one
program over the global mesh of all processes' devices: the batch enters as a
global array, ``cranejax.simulate`` splits it over every device
(``cranejax.sim.sharding.across_processes``), and the reduction of the cost
over the batch, hence of its gradient, runs across processes (gloo on CPUs).
The result comes back to every process as the same local values, so every
process takes the same optimiser step.  Only process 0 writes the run folder
(history, checkpoint, gains, result); the others write into a scratch copy
(``process_out``) that holds what ``--resume`` reads, removed at the end.

With one process every function here is the identity.
"""

from __future__ import annotations

import os
import shutil
import tempfile

import jax
import jax.numpy as jnp
import numpy as np

#: what a resumed run reads from its folder
RESUME_FILES = ("config.json", "config.toml", "checkpoint.npz", "history.jsonl")


def is_writer() -> bool:
    """Whether this process writes the run folder (process 0)."""
    return jax.process_index() == 0


def data_parallel(value_and_grad):
    """``value_and_grad(z, batch) -> ((J, aux), ∇J)`` (jitted) run as one
    program over every process's devices, returning local arrays; the
    function itself with one process."""
    if jax.process_count() == 1:
        return value_and_grad
    from jax.sharding import Mesh, NamedSharding, PartitionSpec

    from cranejax.sim.sharding import across_processes

    replicated = NamedSharding(Mesh(np.array(jax.devices()), ("batch",)), PartitionSpec())

    def global_array(x):
        x = np.asarray(x)  # the same value on every process
        return jax.make_array_from_callback(x.shape, replicated, lambda idx: x[idx])

    def run(z, batch):
        with across_processes():  # simulate splits the batch over the global mesh
            out = value_and_grad(global_array(z), jax.tree.map(global_array, batch))
        return jax.tree.map(lambda a: jnp.asarray(np.asarray(a)), out)  # replicated -> local

    return run


def process_out(out: str, resume: bool) -> str:
    """The folder this process's ``Tuner`` writes: ``out`` on process 0; on
    the others a scratch folder, holding copies of ``RESUME_FILES`` from
    ``out`` when resuming (taken before process 0 changes any of them:
    before setup it only rewrites config.json, with the same text; history
    and checkpoint change once every process has set up, ``agree``)."""
    if is_writer():
        return out
    scratch = tempfile.mkdtemp(prefix=f"cranejax-tune-p{jax.process_index()}-")
    if resume:
        for name in RESUME_FILES:
            if os.path.exists(os.path.join(out, name)):
                shutil.copy2(os.path.join(out, name), os.path.join(scratch, name))
    return scratch


def release(out: str, scratch: str) -> None:
    """Remove ``process_out``'s scratch folder (nothing on process 0)."""
    if scratch != out:
        shutil.rmtree(scratch, ignore_errors=True)
