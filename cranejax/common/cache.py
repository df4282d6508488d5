"""The persistent compilation cache: compile a program once per machine.

JAX can store every compiled XLA program on disk and load it in a later
process instead of compiling again (its "persistent compilation cache").
``enable_cache`` turns it on for cranejax: every command line (``cranejax
...``, ``python -m tuning.evaluate``, ``python -m tuning.report``, ``python -m
studies.NAME``) calls it through ``start`` before it starts JAX; Python code and
notebooks call ``cranejax.enable_cache()`` once, before the first simulation.

Where (first that applies):

1. ``enable_cache(path)``;
2. the environment variable ``CRANEJAX_CACHE_DIR``;
3. JAX's own setting, when the user set one (``JAX_COMPILATION_CACHE_DIR``
   or ``jax.config.update("jax_compilation_cache_dir", ...)``);
4. ``$XDG_CACHE_HOME/cranejax``, else ``~/.cache/cranejax``.

``CRANEJAX_CACHE=0`` (or ``off``, ``false``, ``no``) turns it off (the
commands then compile everything, as before).  Size cap:
``CRANEJAX_CACHE_MAX_MB`` (default ``DEFAULT_MAX_MB``); when the folder is
larger, the least recently used entries are deleted when a process enables
the cache, down to 3/4 of the cap.  Every program is cached, however short
its compilation (JAX's default keeps only those over 1 s).

Several processes: JAX writes entries only from process 0 of a
``jax.distributed`` run; the other processes only read.  On a shared
filesystem (a SLURM job over nodes) point ``CRANEJAX_CACHE_DIR`` at a folder
all nodes see: process 0 fills it, and the other processes compile
themselves until an entry is there (a cold first job), then load it.
Independent jobs running at once (an array job) each write as their own
process 0; entries are written in place, not atomically, so a job may meet a
half-written entry: JAX then warns and compiles instead.  A node-local
folder (``CRANEJAX_CACHE_DIR=$TMPDIR/cranejax``) avoids that at the price of
one cold start per node.

A loaded program is the same executable that was stored, so results are
bit-identical with and without the cache (tested).  The library's big
programs (the rollout, the metrics) are also stored whole in the same folder
(``stored.py``), so that a later process runs them without tracing.
"""

from __future__ import annotations

import os
import sys

#: Default size cap of the cache folder, MiB.
DEFAULT_MAX_MB = 2048

_OFF = ("0", "off", "false", "no")


def cache_dir() -> str | None:
    """The folder ``enable_cache()`` would use (see the module docstring),
    or None when ``CRANEJAX_CACHE`` turns the cache off."""
    if os.environ.get("CRANEJAX_CACHE", "").strip().lower() in _OFF:
        return None
    if os.environ.get("CRANEJAX_CACHE_DIR"):
        return os.environ["CRANEJAX_CACHE_DIR"]
    jax_dir = os.environ.get("JAX_COMPILATION_CACHE_DIR")
    if "jax" in sys.modules:
        jax_dir = sys.modules["jax"].config.jax_compilation_cache_dir or jax_dir
    if jax_dir:
        return jax_dir
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "cranejax")


def max_bytes() -> int:
    """The size cap, bytes (``CRANEJAX_CACHE_MAX_MB``; a bad value is
    refused naming the variable)."""
    raw = os.environ.get("CRANEJAX_CACHE_MAX_MB", str(DEFAULT_MAX_MB))
    try:
        mb = float(raw)
    except ValueError:
        mb = -1.0
    if not mb > 0:
        raise ValueError(f"CRANEJAX_CACHE_MAX_MB must be a number of MiB > 0, got {raw!r}")
    return int(mb * 2**20)


def entries(path: str) -> list[str]:
    """The cached programs in ``path`` (file names): JAX's compiled programs,
    ``<key>-cache``, and cranejax's stored programs, ``<key>-program``
    (``cranejax.common.stored``)."""
    try:
        return sorted(n for n in os.listdir(path) if n.endswith(("-cache", "-program")))
    except FileNotFoundError:
        return []


def prune(path: str, cap: int) -> int:
    """Delete the least recently used entries of ``path`` while it holds more
    than ``cap`` bytes, down to 3/4 of ``cap``; returns the number deleted.
    Entries another process deletes meanwhile are skipped."""
    stats = []
    for name in entries(path):
        try:
            st = os.stat(os.path.join(path, name))
        except FileNotFoundError:
            continue
        stats.append((max(st.st_atime, st.st_mtime), st.st_size, name))
    total = sum(s for _, s, _ in stats)
    if total <= cap:
        return 0
    deleted = 0
    for _, size, name in sorted(stats):
        if total <= 3 * cap // 4:
            break
        try:
            os.remove(os.path.join(path, name))
            deleted += 1
        except FileNotFoundError:
            pass
        total -= size
    return deleted


def enable_cache(path: str | os.PathLike | None = None) -> str | None:
    """Turn on JAX's persistent compilation cache for this process; returns
    the folder, or None when ``CRANEJAX_CACHE`` turns it off (and no
    ``path`` is given).

    Call it before the first simulation: before JAX starts, it sets JAX's
    environment variables (so the commands do not import JAX for it); after,
    it updates ``jax.config`` and resets JAX's cache state, so that programs
    compiled from then on are stored and loaded."""
    folder = os.fspath(path) if path is not None else cache_dir()
    if folder is None:
        return None
    folder = os.path.abspath(os.path.expanduser(folder))
    cap = max_bytes()
    os.makedirs(folder, exist_ok=True)
    prune(folder, cap)
    settings = {"jax_compilation_cache_dir": folder, "jax_persistent_cache_min_compile_time_secs": 0.0}
    jax = sys.modules.get("jax")
    if jax is None:
        for key, value in settings.items():
            os.environ[key.upper()] = str(value)
    else:
        from jax.experimental.compilation_cache import compilation_cache

        for key, value in settings.items():
            jax.config.update(key, value)
        compilation_cache.reset_cache()  # JAX decides once per process whether the cache is used
    return folder


def start(prog: str, error=None) -> str | None:
    """The cache as a command line ``prog`` starts it, after parsing its
    arguments and before any JAX work: ``enable_cache()``; a folder that
    cannot be made costs a one-line warning on stderr, not the run.  A bad
    ``CRANEJAX_CACHE_MAX_MB`` goes to ``error(message)`` (e.g. argparse's
    ``parser.error``: exit code 2), or is raised as ``ValueError`` naming it
    when ``error`` is None.  Returns the folder, or None."""
    try:
        return enable_cache()
    except ValueError as exc:
        if error is None:
            raise
        error(str(exc))
        raise
    except OSError as exc:
        print(f"{prog}: warning: no compilation cache ({exc}); compiling everything", file=sys.stderr)
        return None
