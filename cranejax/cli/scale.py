"""Command-line flags for running bigger: ``--devices`` (simulate, robustness,
tune) and ``--coordinator``, ``--num-processes``, ``--process-id``
(robustness, tune), applied by ``setup`` before the command touches JAX
(``cranejax.common.devices``)."""

from __future__ import annotations


def add_args(parser, processes: bool = True) -> None:
    """Add the scale-out flags to a subcommand's parser."""
    g = parser.add_argument_group("running bigger (docs/running-bigger.md)")
    g.add_argument("--devices", type=int, metavar="N",
                   help="JAX CPU devices of this process (default: its share of the usable cores, or what "
                        "XLA_FLAGS=--xla_force_host_platform_device_count sets)")
    if processes:
        g.add_argument("--coordinator", metavar="HOST:PORT", help="address of process 0 of a multi-process run "
                       "(with --num-processes and --process-id; none of them under srun/mpirun)")
        g.add_argument("--num-processes", type=int, metavar="N", help="processes of the run")
        g.add_argument("--process-id", type=int, metavar="I", help="this process, 0 … N-1 (0 writes the results)")


def setup(args) -> None:
    """Apply the flags (raises UsageError naming a bad one).  With none given
    in a process whose JAX already runs (the command called from Python),
    nothing changes."""
    from cranejax.cli import UsageError
    from cranejax.common import devices

    n = getattr(args, "devices", None)
    if n is not None and n < 1:
        raise UsageError(f"--devices must be >= 1, got {n}")
    coord, nproc, pid = (getattr(args, k, None) for k in ("coordinator", "num_processes", "process_id"))
    given = [v is not None for v in (coord, nproc, pid)]
    if any(given) and not all(given):
        raise UsageError("--coordinator, --num-processes and --process-id go together (or none of them, under "
                         "srun/mpirun)")
    if all(given):
        host, _, port = coord.rpartition(":")
        if not host or not port.isdigit() or not 0 < int(port) < 65536:
            raise UsageError(f"--coordinator must be HOST:PORT with a port in 1..65535, got {coord!r}")
        if nproc < 1:
            raise UsageError(f"--num-processes must be >= 1, got {nproc}")
        if not 0 <= pid < nproc:
            raise UsageError(f"--process-id must lie in 0..{nproc - 1} (--num-processes {nproc}), got {pid}")
    if devices.backend_started() and n is None and not all(given):
        return
    try:
        devices.start_processes(coord, nproc, pid, devices=n)
    except RuntimeError as exc:  # JAX already running; or the other processes never joined
        raise UsageError(f"--coordinator {coord}: {exc}" if coord else str(exc)) from None
