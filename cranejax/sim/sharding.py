"""Scale-out and cache blocking: split a scenario batch across devices with
``jax.sharding``, and each device's share into cache-sized tiles.

Scenarios are independent, so a batched rollout is embarrassingly parallel:
``shard_batch`` wraps a rollout in ``jax.shard_map`` over a one-axis ``Mesh``
of the devices, each device simulating its slice of the batch with no
communication at all (the controller and the time settings are replicated).
A batch that does not divide evenly is padded with copies of its last
scenario, and the padding is stripped from the results.

Tiles: on XLA:CPU every kernel of a plant step streams its operands through
the cache, and a step's ~50 intermediate rows of B floats stop fitting in L2
beyond a few hundred scenarios (measured, float32: 1.6·10⁷ scenario-steps
per CPU-second at B = 256–512, 1.0·10⁷ at B ≥ 1024).  ``tile_batch``
therefore runs a large batch as consecutive tiles of at most ``TILE_MAX``
scenarios (``lax.map``), each tile's whole rollout staying cache-resident.
Not on GPUs, which want the whole batch at once.

Why sharding helps on a CPU: XLA:CPU's thunk executor runs the kernels of a
loop body one after another on one thread when all their buffers are small
(at most 512 bytes), and otherwise hands them out over its thread pool, which
for kernels this small costs about as much as it gains (measured: the same
512-scenario plant loop ran 2× faster pinned to one core with ``taskset``).
Either way one program keeps about one core busy.  With
``XLA_FLAGS=--xla_force_host_platform_device_count=N`` JAX exposes N CPU
devices, each of which runs its shard's program on its own thread
(``cranejax.use_all_cores()`` and the command line set that count from the
usable cores, ``cranejax.common.devices``).  On one GPU (one device) nothing
changes.

Processes (``jax.distributed``): a ``simulate`` call splits its batch over
this process's own devices (``jax.local_devices()``): each process of a
robustness study runs its own batches.  Inside ``across_processes()`` it
splits over every process's devices (``jax.devices()``), the global mesh of
data-parallel tuning, whose inputs are then global arrays.
"""

from __future__ import annotations

import contextlib
import threading

import jax
import jax.numpy as jnp
from jax.sharding import Mesh
from jax.sharding import PartitionSpec as P

AXIS = "batch"
#: Smallest batch per device worth a shard (below it one device is faster:
#: the per-kernel overhead dominates and the devices only add dispatch).
MIN_PER_DEVICE = 32


_GLOBAL = []  # non-empty inside across_processes()


@contextlib.contextmanager
def across_processes():
    """Inside this context (at trace time), a batched ``simulate`` splits its
    batch over ``jax.devices()``, every process's devices, whatever the batch
    size (padded up to a multiple of the device count); its inputs must be
    global arrays (``jax.make_array_from_callback``).  Outside: this
    process's devices only."""
    _GLOBAL.append(True)
    try:
        yield
    finally:
        _GLOBAL.pop()


_PINNED = threading.local()


@contextlib.contextmanager
def one_device():
    """Inside this context (this thread, at trace time), a batched
    ``simulate`` runs whole on one device, the default one
    (``jax.default_device``): how a robustness study runs its batches side
    by side, one per device and thread."""
    before = getattr(_PINNED, "on", False)
    _PINNED.on = True
    try:
        yield
    finally:
        _PINNED.on = before


def _mesh_devices(n_shards: int = 0) -> list:
    """The devices a batch is split over: this process's, or every
    process's inside ``across_processes`` (or when ``n_shards`` exceeds the
    local count, as only a global split can)."""
    local = jax.local_devices()
    return jax.devices() if _GLOBAL or n_shards > len(local) else local


def shard_count(batch: int, devices=None) -> int:
    """How many devices a batch of ``batch`` scenarios is split over: all of
    this process's devices (or ``devices``) when there are several and every
    shard gets at least ``MIN_PER_DEVICE`` scenarios, else 1; inside
    ``across_processes``, every process's devices."""
    if getattr(_PINNED, "on", False) and devices is None:
        return 1
    if _GLOBAL and devices is None:
        return jax.device_count()
    n = len(_mesh_devices() if devices is None else devices)
    if n <= 1 or batch < n * MIN_PER_DEVICE:
        return 1
    return n


#: Largest tile (scenarios) simulated at once on XLA:CPU; see the module docstring.
TILE_MAX = 512


def tile_size(batch: int) -> int:
    """Scenarios per tile for a per-device batch of ``batch`` on this
    backend, or 0 for no tiling (GPU, or a batch that fits one tile).  The
    tiles are as even as possible (a multiple of 16, the float32 AVX-512
    width) so that padding stays small."""
    if jax.default_backend() != "cpu" or batch <= TILE_MAX:
        return 0
    n = -(-batch // TILE_MAX)
    return -(-batch // (16 * n)) * 16


def tile_batch(fn, batch: int, tile: int):
    """``fn(batched)`` (leaves with a leading axis ``batch``; outputs too) run
    as ``lax.map`` over tiles of ``tile`` scenarios (padded with copies of the
    last scenario, padding stripped), or directly when ``tile`` is 0."""
    if not tile or tile >= batch:
        return fn
    n = -(-batch // tile)
    pad = n * tile - batch

    def tiled(batched):
        batched = jax.tree.map(lambda x: _pad(x, pad).reshape((n, tile) + jnp.shape(x)[1:]), batched)
        out = jax.lax.map(fn, batched)
        return jax.tree.map(lambda x: x.reshape((n * tile,) + x.shape[2:])[:batch], out)

    return tiled


def _pad(x, pad):
    x = jnp.asarray(x)
    return jnp.concatenate([x, jnp.repeat(x[-1:], pad, axis=0)], axis=0) if pad else x


def shard_batch(fn, n_shards: int, batch: int):
    """``fn(replicated, batched) -> (replicated_out, batched_out)`` run with
    ``batched`` (every leaf with a leading axis of length ``batch``) split over
    the first ``n_shards`` devices.  ``replicated_out`` must not depend on the
    shard.  Returns a function of the same signature."""
    if n_shards <= 1:
        return fn
    mesh = Mesh(_mesh_devices(n_shards)[:n_shards], (AXIS,))
    pad = (-batch) % n_shards

    def per_device(copies, batched):
        return fn(jax.tree.map(lambda x: x[0], copies), batched)

    def sharded(replicated, batched):
        batched = jax.tree.map(lambda x: _pad(x, pad), batched)
        # one copy of the replicated inputs per device, passed in sharded: its
        # cotangent is then per device and summed once, by the broadcast's
        # transpose below.  Passed in as replicated (``P()``), shard_map's
        # transpose all-reduces the cotangent at each use instead, inside
        # the time loop (measured: a 2-device gradient 3× slower than 1 device).
        copies = jax.tree.map(lambda x: jnp.broadcast_to(x, (n_shards,) + jnp.shape(x)), replicated)
        local = jax.shard_map(per_device, mesh=mesh, in_specs=(P(AXIS), P(AXIS)), out_specs=(P(), P(AXIS)))
        rep_out, bat_out = local(copies, batched)
        if pad:
            bat_out = jax.tree.map(lambda x: x[:batch], bat_out)
        return rep_out, bat_out

    return sharded
