"""Stored programs: a warm process runs a compiled program without tracing it.

The persistent compilation cache (``cache.py``) saves XLA's compilation, but
JAX finds an entry by the lowered program, so every process still traces and
lowers it first: about half a second of a warm ``cranejax simulate`` for the
rollout alone.  ``call(jitted, name, dynamic, static)`` skips that for the
library's own big programs: the first process compiles ``jitted`` for the
call's signature and stores the executable
(``jax.experimental.serialize_executable``) in the cache folder; a later
process with the same signature loads it and calls it directly, no trace.
It is the executable the first process compiled and ran, so results are
bit-identical (tested).

The key of a stored program is what decides its trace and compilation:

- the code: a digest of every file of the ``cranejax`` package (any edit
  is a new key), the versions of Python, jax, jaxlib and numpy;
- the machine and JAX's settings: platform, its version, device kind and
  count, ``XLA_FLAGS``, and JAX's tracing configuration (x64, matmul
  precision, dtype promotion, ...);
- the call: the static arguments and the pytree structure of the dynamic
  ones (node types and their static fields), and each leaf's shape, dtype
  and weak type.

A call the key cannot describe exactly goes the usual way (``jitted(...)``):
a pytree node or static value whose type is not Python's or cranejax's (a
user's controller class is code outside the digest), a traced argument
(``simulate`` under the user's ``jit`` or ``grad``) or one placed on a
device, no cache folder (the cache is off), several processes, a default
device set (a robustness study's batches side by side).  A program split over
several devices is run but not stored.  A stored file that cannot be loaded
(a half-written or foreign file) is compiled and stored again; a program
that cannot be serialized leaves a marker file (``NOT_STORABLE``), and later
processes call it the usual way.  Files are
written atomically (a temporary name, then renamed), named
``stored_<name>-<key>-program``, and pruned with JAX's entries
(``cache.entries``).

A program to store is compiled with JAX's persistent cache off
(``_compile_fresh``: XLA:CPU cannot serialize again an executable it loaded),
so after any edit of the package the first run compiles these programs again
even where JAX's cache still holds them.

Every load from a file records the ``jax.monitoring`` event ``LOADED``,
every store ``STORED`` (``tests/compile_events.py`` counts them): a loaded
program fires none of JAX's compile events.
"""

from __future__ import annotations

import dataclasses
import enum
import hashlib
import os
import pickle
import sys
import zlib

import jax
import numpy as np

from .io import atomic_write_bytes

LOADED = "/cranejax/stored_program/loaded"
STORED = "/cranejax/stored_program/stored"

#: bump when the key or the file's layout changes
FORMAT = 1
_PACKAGE = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
_MEMO: dict = {}  # key -> Compiled, this process
_DIGEST: list = []  # the code digest, once per process


class Unstorable(Exception):
    """The call has a part the key cannot describe exactly."""


def code_digest() -> str:
    """sha256 of every file of the ``cranejax`` package (paths and bytes,
    ``__pycache__`` left out), once per process (about 1 ms)."""
    if not _DIGEST:
        h = hashlib.sha256()
        for folder, subs, files in os.walk(_PACKAGE):
            subs[:] = sorted(s for s in subs if s != "__pycache__")
            for name in sorted(files):
                path = os.path.join(folder, name)
                h.update(os.path.relpath(path, _PACKAGE).encode() + b"\0")
                with open(path, "rb") as fh:
                    h.update(hashlib.sha256(fh.read()).digest())
        _DIGEST.append(h.hexdigest())
    return _DIGEST[0]


def _ours(t: type) -> bool:
    mod = getattr(t, "__module__", "")
    return mod == "builtins" or mod == "cranejax" or mod.startswith("cranejax.")


def _type(t: type) -> str:
    if not _ours(t):
        raise Unstorable(f"{t.__module__}.{t.__qualname__} is not a cranejax type")
    return f"{t.__module__}.{t.__qualname__}"


def describe(x) -> str:
    """A text that determines ``x`` (a static argument or a pytree node's
    static data): exact for Python's scalars, strings, tuples, lists, dicts,
    cranejax's dataclasses, named tuples and enums, NumPy scalars and dtypes;
    anything else raises ``Unstorable``."""
    if x is None or isinstance(x, (bool, int, float, str, bytes)):
        return f"{type(x).__name__}:{x!r}"
    if isinstance(x, type):
        return f"type:{_type(x)}"
    if isinstance(x, enum.Enum):
        return f"{_type(type(x))}.{x.name}"
    if isinstance(x, np.dtype):
        return f"dtype:{x.str}"
    if isinstance(x, np.generic):
        return f"{x.dtype.str}:{x.item()!r}"
    if isinstance(x, (tuple, list)):
        return f"{_type(type(x))}(" + ",".join(describe(v) for v in x) + ")"
    if isinstance(x, dict) and type(x) is dict:
        return "{" + ",".join(f"{describe(k)}:{describe(v)}" for k, v in x.items()) + "}"
    if dataclasses.is_dataclass(x) and not isinstance(x, type):
        return (f"{_type(type(x))}(" + ",".join(f"{f.name}={describe(getattr(x, f.name))}"
                                                for f in dataclasses.fields(x)) + ")")
    raise Unstorable(f"a value of type {type(x).__module__}.{type(x).__qualname__}")


def _tree(treedef) -> str:
    data = treedef.node_data()
    if data is None:  # a leaf
        return "*"
    kind, aux = data
    return f"{_type(kind)}[{describe(aux)}](" + ",".join(_tree(c) for c in treedef.children()) + ")"


def _aval(x) -> str:
    if isinstance(x, jax.core.Tracer):
        raise Unstorable("a traced argument")
    if getattr(x, "committed", False):
        raise Unstorable("an argument placed on a device")
    a = jax.typeof(x)
    return f"{a.str_short()}{'~' if getattr(a, 'weak_type', False) else ''}"


def _settings() -> str:
    """JAX's tracing configuration (``config.trace_context``), its plain values."""
    from jax._src import config

    plain = (type(None), bool, int, float, str, tuple, enum.Enum)
    return repr([v if isinstance(v, plain) else type(v).__name__ for v in config.trace_context()])


def key(name: str, dynamic: tuple, static: tuple) -> str:
    """The stored program's key (see the module doc); ``Unstorable`` when the
    call cannot be described exactly."""
    import jaxlib

    leaves, treedef = jax.tree.flatten(dynamic)
    dev = jax.devices()
    parts = [
        f"format {FORMAT}", name, code_digest(), sys.version, jax.__version__, jaxlib.version.__version__,
        np.__version__, dev[0].platform, dev[0].client.platform_version, dev[0].device_kind, str(len(dev)),
        os.environ.get("XLA_FLAGS", ""), _settings(), describe(tuple(static)), _tree(treedef),
        ",".join(_aval(x) for x in leaves),
    ]
    return hashlib.sha256("\n".join(parts).encode()).hexdigest()


def _folder() -> str | None:
    """The compilation cache's folder, or None (cache off, or a setting where
    a program is not stored: several processes, a default device set, JIT
    disabled)."""
    folder = jax.config.jax_compilation_cache_dir
    if (not folder or not jax.config.jax_enable_compilation_cache or jax.config.jax_disable_jit
            or jax.config.jax_default_device is not None or jax.process_count() != 1):
        return None
    return folder


def path_of(folder: str, name: str, k: str) -> str:
    return os.path.join(folder, f"stored_{name}-{k}-program")


#: the content of a stored file for a program that cannot be serialized: later
#: processes call it the usual way (traced, then JAX's cache), not compile it again
NOT_STORABLE = b"cranejax: not storable\n"
_PLAIN = object()  # _load's answer for such a file


def _load(path: str):
    from jax.experimental import serialize_executable

    try:
        with open(path, "rb") as fh:
            blob = fh.read()
    except OSError:
        return None
    if blob == NOT_STORABLE:
        return _PLAIN
    try:
        exe, in_tree, out_tree, ids = pickle.loads(zlib.decompress(blob))
        by_id = {d.id: d for d in jax.devices()}
        compiled = serialize_executable.deserialize_and_load(exe, in_tree, out_tree,
                                                             execution_devices=[by_id[i] for i in ids])
    except Exception:  # noqa: BLE001 - a foreign or damaged file: compile and store again
        return None
    try:
        os.utime(path)  # recently used, for the cache's pruning
    except OSError:
        pass
    jax.monitoring.record_event(LOADED)
    return compiled


def _store(path: str, compiled, device) -> None:
    from jax.experimental import serialize_executable

    try:
        blob = zlib.compress(pickle.dumps((*serialize_executable.serialize(compiled), [device.id])), 1)
    except (ValueError, NotImplementedError, TypeError, AttributeError, pickle.PicklingError):
        blob = NOT_STORABLE  # e.g. a program with constants (JAX cannot serialize those yet)
    try:
        atomic_write_bytes(path, blob)
    except OSError:  # a read-only or full cache folder: the program just is not stored
        return
    if blob != NOT_STORABLE:
        jax.monitoring.record_event(STORED)


_BUILT, _HIT = "/jax/core/compile/backend_compile_duration", "/jax/compilation_cache/cache_hits"
_EVENTS = {_BUILT: 0, _HIT: 0}


def _count(event, *args, **kwargs):
    if event in _EVENTS:
        _EVENTS[event] += 1


jax.monitoring.register_event_listener(_count)
jax.monitoring.register_event_duration_secs_listener(_count)


def _compile_fresh(jitted, dynamic: tuple, static: tuple):
    """(``jitted`` compiled for the call, whether XLA compiled it here).

    JAX's persistent cache is off for this compilation: XLA:CPU cannot
    serialize again an executable it deserialized (a process that loads the
    copy fails when it runs it: ``NOT_FOUND: Function ..._fusion not
    found``), so a stored program must come from a compilation, never from
    JAX's cache.  "Compiled here" also rules out JAX's in-memory caches (the
    same program already built in this process): JAX's compile event fired,
    its cache-hit event did not."""
    from jax.experimental.compilation_cache import compilation_cache

    built, hits = _EVENTS[_BUILT], _EVENTS[_HIT]
    was = jax.config.jax_enable_compilation_cache
    jax.config.update("jax_enable_compilation_cache", False)
    compilation_cache.reset_cache()  # JAX decides once per process whether its cache is used
    try:
        compiled = jitted.lower(*dynamic, *static).compile()
    finally:
        jax.config.update("jax_enable_compilation_cache", was)
        compilation_cache.reset_cache()
    return compiled, _EVENTS[_BUILT] > built and _EVENTS[_HIT] == hits


def call(jitted, name: str, dynamic: tuple, static: tuple = ()):
    """``jitted(*dynamic, *static)`` (``jitted`` a ``jax.jit`` whose static
    arguments are the last ones), through a stored program where the module
    doc allows: loaded from the cache folder, or compiled and stored."""
    folder = _folder()
    if folder is None:
        return jitted(*dynamic, *static)
    try:
        k = key(name, dynamic, static)
    except Unstorable:
        return jitted(*dynamic, *static)
    compiled = _MEMO.get(k)
    if compiled is None:
        path = path_of(folder, name, k)
        compiled = _load(path)
        if compiled is None:
            compiled, fresh = _compile_fresh(jitted, dynamic, static)
            devices = {d for s in jax.tree.leaves(compiled.input_shardings) for d in s.device_set}
            if fresh and len(devices) == 1:  # not a program split over devices
                _store(path, compiled, devices.pop())
        _MEMO[k] = compiled
    if compiled is _PLAIN:
        return jitted(*dynamic, *static)
    return compiled(*dynamic)
