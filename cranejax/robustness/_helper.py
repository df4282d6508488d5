"""A local helper process of a robustness study (``run_study(...,
processes=N)``, what ``cranejax robustness`` does by default on a machine
with several cores): it reads (config, folder, index, count) pickled on
stdin, takes one CPU device, claims and runs unfinished batches of the
study in that folder like a ``jax.distributed`` process would
(``_runner._my_jobs``), and exits; the parent assembles.

    python -m cranejax.robustness._helper < pickled arguments
"""

from __future__ import annotations

import pickle
import sys


def main() -> int:
    cfg, out, index, count = pickle.load(sys.stdin.buffer)
    import cranejax

    cranejax.use_all_cores(1)
    if cfg.dtype == "float64":
        import jax

        jax.config.update("jax_enable_x64", True)
    from ._runner import run_share

    try:
        run_share(cfg, out, index, count)
    except KeyboardInterrupt:  # Ctrl-C reaches the whole process group; the parent reports it
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
