"""Scale-out set-up: every local core as a JAX CPU device, and several
processes (one machine or many) joined by ``jax.distributed``.

XLA:CPU runs one program on about one core (``cranejax.sim.sharding``), so a
batch only uses the machine when JAX exposes several CPU devices and the
batch is split over them.  Both settings must be made **before JAX starts
its backend** (the first array, ``jax.devices()``, a jitted call): the
command line does it first thing; from Python or a notebook call
``cranejax.use_all_cores()`` right after ``import cranejax``.  Called too
late it changes nothing and warns (``RuntimeWarning``), naming the device
count in force.

Processes: ``start_processes(coordinator, num_processes, process_id)`` calls
``jax.distributed.initialize`` (CPU collectives through gloo, so that
tuning's gradient can be reduced across processes); with no arguments it
does so only under a launcher that JAX detects by itself (SLURM's ``srun``
or Open MPI's ``mpirun`` with more than one task).  The processes of one
machine share its cores: each takes ``usable_cores() // processes on this
machine`` devices, known for a coordinator on the loopback address (all
processes local) and from SLURM's per-node task count.
"""

from __future__ import annotations

import ipaddress
import os
import re
import socket
import sys
import warnings

FLAG = "--xla_force_host_platform_device_count"


def usable_cores() -> int:
    """Cores this process may run on (its CPU affinity; ``os.cpu_count()``
    where the platform has no affinity)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def flag_count() -> int | None:
    """The device count the user's ``XLA_FLAGS`` sets, or None."""
    m = re.search(FLAG + r"=(\d+)", os.environ.get("XLA_FLAGS", ""))
    return int(m.group(1)) if m else None


def backend_started() -> bool:
    """Whether JAX has started its backends (device settings are then fixed).

    JAX has no public query for this (jax-ml/jax issue 23320).  So: JAX not
    imported yet means not started, and asking never imports it; otherwise
    the answer is ``jax._src.xla_bridge.backends_are_initialized()``, read
    only if that module is already loaded and still has the function, and
    "started" (the cautious answer: settings are then not changed but
    checked) when a JAX release renames it."""
    if "jax" not in sys.modules:
        return False
    bridge = sys.modules.get("jax._src.xla_bridge")
    probe = getattr(bridge, "backends_are_initialized", None)
    return True if probe is None else bool(probe())


def use_all_cores(n: int | None = None, *, processes_here: int = 1) -> int:
    """Expose ``n`` JAX CPU devices (default: ``usable_cores() //
    processes_here``, unless ``XLA_FLAGS`` already sets
    ``--xla_force_host_platform_device_count``, which is then kept).
    Returns the device count that will be in force.

    Must run before JAX starts its backend.  Afterwards it changes nothing:
    it warns (``RuntimeWarning``) when the devices in force differ from the
    request, and returns their count.  Results equal one device's to float32
    rounding (docs/running-bigger.md)."""
    import jax

    if n is not None and (not isinstance(n, int) or n < 1):
        raise ValueError(f"device count must be an integer >= 1, got {n!r}")
    want = n if n is not None else flag_count() or max(1, usable_cores() // max(1, processes_here))
    if backend_started():
        have = jax.local_device_count("cpu") if jax.default_backend() == "cpu" else jax.local_device_count()
        if have != want and jax.default_backend() == "cpu":
            warnings.warn(f"cranejax.use_all_cores: JAX has already started with {have} CPU device(s); call it "
                          "right after 'import cranejax', before any JAX work (the first array or jax.devices())",
                          RuntimeWarning, stacklevel=2)
        return have
    if n is not None or flag_count() is None:
        jax.config.update("jax_num_cpu_devices", want)
    return want


# ---------------------------------------------------------------- processes
def _loopback(host: str) -> bool:
    try:
        return ipaddress.ip_address(socket.gethostbyname(host)).is_loopback
    except (OSError, ValueError):
        return False


def cluster_processes() -> int:
    """Tasks of the launcher JAX auto-detects (SLURM, Open MPI), 1 outside one."""
    for var in ("SLURM_NTASKS", "OMPI_COMM_WORLD_SIZE"):
        if os.environ.get(var, "").isdigit() and (var != "SLURM_NTASKS" or "SLURM_JOB_ID" in os.environ):
            return int(os.environ[var])
    return 1


def _processes_here(coordinator: str | None, num_processes: int) -> int:
    if coordinator is not None:
        return num_processes if _loopback(coordinator.rsplit(":", 1)[0]) else 1
    if os.environ.get("SLURM_CPUS_PER_TASK"):  # SLURM bound each task to its own cores already
        return 1
    if os.environ.get("OMPI_COMM_WORLD_LOCAL_SIZE", "").isdigit():
        return int(os.environ["OMPI_COMM_WORLD_LOCAL_SIZE"])
    nodes = os.environ.get("SLURM_JOB_NUM_NODES") or os.environ.get("SLURM_NNODES") or "1"
    return -(-num_processes // max(1, int(nodes))) if nodes.isdigit() else 1


def start_processes(coordinator: str | None = None, num_processes: int | None = None,
                    process_id: int | None = None, *, devices: int | None = None,
                    timeout_s: int = 120) -> tuple[int, int]:
    """Join this process to a multi-process run and set its CPU devices;
    returns (process index, process count).

    coordinator ("HOST:PORT" of process 0), num_processes, process_id: all
    three, or none under a launcher JAX detects (``srun``, ``mpirun``); with
    none outside a launcher this is a one-process run (no
    ``jax.distributed``).  devices: CPU devices of this process (default:
    its share of this machine's cores, see ``use_all_cores``).  Waits at
    most ``timeout_s`` for all processes to join.  Must run before JAX
    starts its backend."""
    import jax

    given = [v is not None for v in (coordinator, num_processes, process_id)]
    if any(given) and not all(given):
        raise ValueError("--coordinator, --num-processes and --process-id go together (or none of them, "
                         "under srun/mpirun)")
    n = num_processes if all(given) else cluster_processes()
    if n > 1 and backend_started():
        raise RuntimeError("start_processes must run before JAX starts its backend (the first JAX operation)")
    use_all_cores(devices, processes_here=_processes_here(coordinator, n) if n > 1 else 1)
    if n <= 1:
        return 0, 1
    jax.config.update("jax_cpu_collectives_implementation", "gloo")
    _drop_gloo_lines()
    jax.distributed.initialize(coordinator, num_processes, process_id, initialization_timeout=timeout_s,
                               shutdown_timeout_seconds=3600)
    return jax.process_index(), jax.process_count()


#: Exit code of a process whose multi-process run lost another process.
LOST_PROCESS = 3
#: Texts of the errors a collective raises once another process has died:
#: gloo's broken connection, the coordination service's missed heartbeats.
_LOST_SIGNS = ("Gloo", "Connection reset by peer", "heartbeat", "coordination service")


def lost_process(exc: BaseException) -> str | None:
    """Which process a multi-process run lost, when ``exc`` is what a
    collective raised after another process died ("process 1 of 2"; with
    more processes the others, as JAX does not say which one), else None
    (also in a one-process run, or before JAX started)."""
    jax = sys.modules.get("jax")
    if jax is None or not backend_started() or type(exc).__name__ != "JaxRuntimeError":
        return None
    n, me = jax.process_count(), jax.process_index()
    if n <= 1 or not any(sign in str(exc) for sign in _LOST_SIGNS):
        return None
    others = [str(i) for i in range(n) if i != me]
    return f"process {others[0]} of {n}" if n == 2 else f"one of processes {', '.join(others)} (of {n})"


def leave_now(code: int) -> None:
    """End this process at once with ``code``, after flushing its output,
    without ``jax.distributed``'s shutdown: that waits at a barrier for every
    process, a lost one too, until the heartbeat timeout (about a minute
    here), then aborts with a C++ stack trace."""
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):
            pass
    if _close_stdout_filter is not None:
        _close_stdout_filter()
    os._exit(code)


#: Set by ``_drop_gloo_lines``: restores fd 1 and drains the filter.
_close_stdout_filter = None


def _drop_gloo_lines() -> None:
    """Keep gloo's "[Gloo] Rank r is connected to n peer ranks" off the
    user's terminal.  gloo writes it from C++ to the process's standard
    output (fd 1) when the collectives connect, with no switch to turn it
    off, so fd 1 becomes a pipe whose reader thread forwards every other
    byte to the real standard output, line by line.  At exit the pipe is
    closed and drained (a partial last line is forwarded too)."""
    import atexit
    import threading

    read_fd, write_fd = os.pipe()
    real = os.dup(1)
    sys.stdout.flush()
    os.dup2(write_fd, 1)
    os.close(write_fd)

    def forward():
        rest = b""
        while chunk := os.read(read_fd, 65536):
            *lines, rest = (rest + chunk).split(b"\n")
            kept = b"".join(line + b"\n" for line in lines if not line.startswith(b"[Gloo]"))
            if kept:
                os.write(real, kept)
        if rest and not rest.startswith(b"[Gloo]"):
            os.write(real, rest)

    thread = threading.Thread(target=forward, name="cranejax-stdout", daemon=True)
    thread.start()

    def close():
        global _close_stdout_filter
        if _close_stdout_filter is None:
            return
        _close_stdout_filter = None
        try:
            sys.stdout.flush()
        finally:
            os.dup2(real, 1)  # the pipe's last writer goes: the reader sees its end
            thread.join(timeout=5)

    global _close_stdout_filter
    _close_stdout_filter = close
    atexit.register(close)


class ProcessError(ValueError):
    """Another process of a multi-process run stopped (its own error says why)."""


def agree(fn, what: str = "setup"):
    """``fn()`` on every process of a multi-process run, then a collective
    check that it succeeded everywhere: the local exception is re-raised,
    and a process whose own ``fn`` succeeded raises ``ProcessError`` naming
    the first process that failed (so that no process goes on alone into a
    collective that would never complete).  One process: just ``fn()``."""
    import jax

    if jax.process_count() == 1:
        return fn()
    import numpy as np
    from jax.experimental import multihost_utils

    try:
        out, err = fn(), None
    except Exception as exc:  # noqa: BLE001 - re-raised below, on this process
        out, err = None, exc
    failed = np.asarray(multihost_utils.process_allgather(np.int32(err is not None))).ravel()
    if err is not None:
        raise err
    if failed.any():
        raise ProcessError(f"process {int(np.argmax(failed))} of {len(failed)} failed in its {what} "
                           "(see its error); stopping")
    return out
