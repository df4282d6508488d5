"""Shared test helpers: comparing pytrees (controllers, scenarios, trajectories)."""

from __future__ import annotations

import os

import jax
import numpy as np


def assert_same_tree(a, b, *, dtypes=True):
    """``a`` and ``b`` have the same tree structure (static fields included)
    and every leaf the same values (``==``, NaN equal to NaN); with
    ``dtypes`` also the same dtype and shape leaf by leaf."""
    la, ta = jax.tree.flatten(a)
    lb, tb = jax.tree.flatten(b)
    assert ta == tb, (ta, tb)
    for x, y in zip(la, lb, strict=True):
        x, y = np.asarray(x), np.asarray(y)
        if dtypes:
            assert x.dtype == y.dtype and x.shape == y.shape, (x.dtype, x.shape, y.dtype, y.shape)
        np.testing.assert_array_equal(x, y)


def same_leaves(a, b) -> bool:
    """Whether ``a`` and ``b`` have as many leaves, each equal (``==``) to its counterpart."""
    la, lb = jax.tree.leaves(a), jax.tree.leaves(b)
    return len(la) == len(lb) and all(np.array_equal(np.asarray(x), np.asarray(y)) for x, y in zip(la, lb))


def run_main(argv, stop=()):
    """(exit code, stderr) of ``cranejax ARGV`` run in this process through
    ``cranejax.cli.main`` (argparse's SystemExit caught; any other exception
    propagates: a traceback is a test failure).  ``stop``: exception
    class(es) a test raises to end a run once its checks have passed; the
    exit code is then "started"."""
    import contextlib
    import io

    from cranejax.cli import main

    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            rc = main(argv)
        except SystemExit as exc:
            rc = 0 if exc.code is None else exc.code
        except stop:
            rc = "started"
    return rc, err.getvalue()


#: The ``XLA_FLAGS`` the test session compiles with (``tests/conftest.py`` adds them to the user's own for every
#: process of the session): XLA:CPU's elemental emitters instead of its fusion emitters, at LLVM optimisation
#: level 0.  Whole suite, pytest's time, one after the other on this machine (2026-12-25): 707 s with both,
#: 976 s with the elemental emitters alone, 978 s with level 0 alone; about 1100 s with XLA's defaults (the CI
#: runs of 2026-12-24).  The tuning gradient compiles in ~10 s of CPU instead of ~24 s.  The code runs slower
#: (the fit of test_fit, which is run-time bound, takes ~1.5× longer) and its numbers differ from the default
#: flags' in the last bits: programs built differently that are bit-equal with the defaults may not be with
#: these, so tests of such bit equality are marked ``default_xla`` (run with the user's flags).  Every
#: process of a multi-process run but process 0 compiles everything anew (JAX reads and writes the persistent
#: cache on process 0 only), which these flags make cheaper.  test_two_host_devices_equal_one sets its own
#: ``XLA_FLAGS`` (the device count only): with these flags its 67- and 34-wide float32 rollouts differed by
#: 6e-6 (> its 1e-6) in 2 of 5 runs.
#:
#: And without XLA's four while-loop optimisation passes (``LOOP_PASSES``): they move, sink and hoist code around
#: loops, not the arithmetic (two programs built differently can still round apart: one value of
#: test_barriers_do_not_change_results moved by 2e-13), and on the rollouts' scans and the friction solves they were
#: a large part of the HLO pipeline (the two-move gradient through continuous friction: the passes before layout
#: assignment 13 s of 33 s with them, 4 s without, per a ``jax.profiler`` trace).  The eight longest in-process test
#: files, ``-n 2``, alternated twice (2026-12-25, ``docs/performance/suite_2026-12-25.json``, ``loop_passes``):
#: XLA's compile time 250.8 → 213.0 s and 293.8 → 270.2 s (0.87× of the tracing time, which they do not touch, both
#: times), pytest's time 225 → 190 s and 263 → 259 s.
LOOP_PASSES = "while-loop-simplifier,while-loop-invariant-code-motion,while-loop-constant-sinking,small-while-loop-hoisting"
FAST_COMPILE_XLA_FLAGS = ("--xla_cpu_use_fusion_emitters=false --xla_backend_optimization_level=0 "
                          f"--xla_disable_hlo_passes={LOOP_PASSES}")


def run_bound_env() -> dict:
    """The environment of a subprocess whose time goes to running compiled code, not compiling it: the
    session's ``XLA_FLAGS`` with LLVM level 1 in place of level 0 (nothing changes without the fast flags,
    ``CRANEJAX_TEST_XLA=default``).  test_fit's fit (34 Levenberg–Marquardt steps, each a forward-mode
    Jacobian through 16 friction windows) took 141 s at level 0 and 91 s at level 1, while the other tests of
    the six longest files took 12 % longer at level 1 (tests at O0 against O1, one after the other, 2026-12-25:
    ``docs/performance/suite_2026-12-25.json``), and with XLA's while-loop passes back (``LOOP_PASSES``: they
    make code that runs in loops faster)."""
    flags = os.environ.get("XLA_FLAGS", "").replace("--xla_backend_optimization_level=0",
                                                    "--xla_backend_optimization_level=1")
    return dict(os.environ, XLA_FLAGS=flags.replace(f"--xla_disable_hlo_passes={LOOP_PASSES}", "").strip())


def shared_cache_env(cache, **extra) -> dict:
    """The environment of a test's ``cranejax`` subprocesses that share the JAX cache folder ``cache`` (every
    program written, however small or quick to compile), on the CPU; ``extra`` variables on top."""
    return dict(os.environ, JAX_PLATFORMS="cpu", JAX_COMPILATION_CACHE_DIR=str(cache),
                JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0", JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES="0",
                **extra)
