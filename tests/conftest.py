"""Test-session set-up: float64 is available everywhere (tests that want the
fast float32 path pass dtype=jnp.float32 to simulate explicitly); the tests
run on two worker processes (pytest-xdist, one test file per worker) and
share one persistent compilation cache, a temporary folder of the session.

Parallel runs: ``pytest`` alone runs ``-n 2 --dist loadfile`` when
pytest-xdist is installed (``pytest_cmdline_main`` below, not ``addopts``, so
that ``-p no:xdist`` still works); ``-n 0`` or ``-p no:xdist`` runs in one
process, ``-n N`` on N workers; ``CRANEJAX_TEST_WORKERS=N`` changes the default.

The compilation cache: the session (the xdist controller, or the single
process) makes one temporary folder, removed at the end, and points
``CRANEJAX_CACHE_DIR`` and JAX's own ``JAX_COMPILATION_CACHE_DIR`` at it; the
xdist workers, the CLIs called in-process and every subprocess (CLI runs,
notebook kernels, scripts) inherit it, so a program compiled once in the
session is loaded, not compiled, by every later process that builds it. Your
own cache (``~/.cache/cranejax``) is never read or written.
``tests/test_startup.py`` measures cold and warm caches in folders of its own,
with these variables removed. ``CRANEJAX_TEST_CACHE=0`` turns the session cache
off (every process compiles everything, as before)."""

import os
import shutil
import tempfile

os.environ.setdefault("MPLBACKEND", "Agg")

_OFF = ("0", "off", "false", "no")
#: variables through which the session cache reaches subprocesses (tests/test_startup.py removes them)
CACHE_VARIABLES = ("CRANEJAX_CACHE", "CRANEJAX_CACHE_DIR", "JAX_COMPILATION_CACHE_DIR",
                   "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "CRANEJAX_TEST_CACHE_DIR")
_OWN_CACHE = None  # the folder this process made (and removes at the end), None in xdist workers
if os.environ.get("CRANEJAX_TEST_CACHE", "").strip().lower() in _OFF:
    # the CLIs called in-process and in subprocesses compile everything (no user cache read or written)
    for _name in CACHE_VARIABLES:
        os.environ.pop(_name, None)
    os.environ["CRANEJAX_CACHE"] = "0"
else:
    if not os.environ.get("CRANEJAX_TEST_CACHE_DIR"):  # the session's first process: xdist workers inherit the folder
        _OWN_CACHE = tempfile.mkdtemp(prefix="cranejax-test-cache-")
        os.environ["CRANEJAX_TEST_CACHE_DIR"] = _OWN_CACHE
    os.environ.pop("CRANEJAX_CACHE", None)
    os.environ["CRANEJAX_CACHE_DIR"] = os.environ["CRANEJAX_TEST_CACHE_DIR"]
    from cranejax.common.cache import enable_cache  # noqa: E402  (imports no JAX)

    # before JAX starts: sets JAX_COMPILATION_CACHE_DIR and JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS=0
    # for this process and every subprocess
    enable_cache(os.environ["CRANEJAX_CACHE_DIR"])

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

import pytest  # noqa: E402


@pytest.hookimpl(tryfirst=True)
def pytest_cmdline_main(config):
    """``-n 2 --dist loadfile`` unless the command line names ``-n`` (or
    pytest-xdist is absent or disabled with ``-p no:xdist``); files handed out in
    collection order (``--no-loadscope-reorder``) unless it names ``--loadscope-reorder``."""
    if not config.pluginmanager.hasplugin("xdist") or os.environ.get("PYTEST_XDIST_WORKER"):
        return
    if "--loadscope-reorder" not in config.invocation_params.args:
        # files in collection order (pytest_collection_modifyitems: the longest first), not xdist's default
        # of the files with the most tests first, which left a one-test 3-minute notebook file for the end
        config.option.loadscopereorder = False
    if getattr(config.option, "numprocesses", None) is None and not config.option.usepdb:
        config.option.numprocesses = int(os.environ.get("CRANEJAX_TEST_WORKERS", "2"))
        if config.option.dist == "no":
            config.option.dist = "loadfile"


#: test files by their measured share of the suite, longest first (seconds of one worker under ``-n 2``,
#: load 3-8, 2026-12-24: docs/performance/suite_2026-12-24.json).  ``--dist loadfile`` hands out files in
#: collection order, so collecting these first and the many short files after keeps both workers busy to the
#: end (longest-first scheduling) instead of leaving one alone on a long file that happened to sort late.
LONG_FILES = ("test_friction.py", "test_friction_grad.py", "test_delay_lag.py", "test_fit.py", "test_scale_out.py",
              "test_docs_examples.py", "test_controller.py", "test_performance_smoke.py", "test_tuning_cli.py",
              "test_notebook_fit.py", "test_simulate.py", "test_tuning_cma.py", "test_notebooks.py",
              "test_robustness.py", "test_export.py", "test_benchmarks_smoke.py", "test_fit_frictionless.py",
              "test_startup.py", "test_analysis.py", "test_figures.py", "test_delay_factors.py",
              "test_controller_gradients.py")


def pytest_collection_modifyitems(config, items):
    """The files of ``LONG_FILES`` first, longest first; every other file after them in its usual order; the
    tests of a file stay together and in their order (a stable sort by file)."""
    rank = {name: i for i, name in enumerate(LONG_FILES)}
    items.sort(key=lambda item: rank.get(item.path.name, len(LONG_FILES)))


def pytest_unconfigure(config):
    if _OWN_CACHE is not None:
        shutil.rmtree(_OWN_CACHE, ignore_errors=True)


@pytest.fixture
def strict_promotion():
    """Run a test under JAX's strict dtype promotion (no silent up-casts)."""
    with jax.numpy_dtype_promotion("strict"):
        yield


def _no_constant(name):
    raise AssertionError(f"invalid JSON constant {name} written")


def read_strict_json(path):
    """Parse a written ``.json`` file (or each line of a ``.jsonl`` file) with
    the standard library, failing on NaN, Infinity and -Infinity; returns the
    object (a list of objects for ``.jsonl``)."""
    import json

    text = open(path).read()
    if str(path).endswith(".jsonl"):
        return [json.loads(line, parse_constant=_no_constant) for line in text.splitlines() if line.strip()]
    return json.loads(text, parse_constant=_no_constant)


@pytest.fixture(scope="session")
def strict_json():
    """``read_strict_json``: parse a written JSON file, failing on NaN/Infinity."""
    return read_strict_json
