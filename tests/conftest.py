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
off (every process compiles everything, as before).

Compilation: every process of the session (the workers, and the CLIs,
notebook kernels and scripts they start, which inherit ``XLA_FLAGS``)
compiles with ``helpers.FAST_COMPILE_XLA_FLAGS`` added to your own
``XLA_FLAGS``: XLA:CPU's elemental emitters at LLVM level 0, which compile
the tuning gradient 2.4× faster and run it slower; the structural
tests (HLO op counts, program counts) pass under both.  The
numbers differ from the default flags' in the last bits only, and every
tolerance holds under both.  A test that holds two differently built
programs to bit equality is a claim about XLA's default code: it carries
``@pytest.mark.default_xla`` and runs in a child pytest with your own
``XLA_FLAGS`` (``pytest_pyfunc_call`` below).  ``CRANEJAX_TEST_XLA=default``
runs the whole session with your own flags, as users compile."""

import os
import shutil
import subprocess
import sys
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

from helpers import FAST_COMPILE_XLA_FLAGS  # noqa: E402  (imports JAX, which reads XLA_FLAGS only when it starts)

#: the session's processes compile with FAST_COMPILE_XLA_FLAGS (CRANEJAX_TEST_XLA=default: with the user's flags)
FAST_XLA = os.environ.get("CRANEJAX_TEST_XLA", "").strip().lower() != "default"
# the user's own XLA_FLAGS, kept for the default_xla tests' child pytest (set once, in the session's first process)
os.environ.setdefault("CRANEJAX_TEST_USER_XLA_FLAGS", os.environ.get("XLA_FLAGS", ""))
if FAST_XLA:
    os.environ["XLA_FLAGS"] = f"{os.environ['CRANEJAX_TEST_USER_XLA_FLAGS']} {FAST_COMPILE_XLA_FLAGS}".strip()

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


#: test files by their measured share of the suite, longest first (seconds of one worker under ``-n 2`` with the
#: fast compile flags, 2026-12-25: docs/performance/suite_2026-12-25.json).  ``--dist loadfile`` hands out files
#: in collection order, so collecting these first and the many short files after keeps both workers busy to the
#: end (longest-first scheduling) instead of leaving one alone on a long file that happened to sort late.
LONG_FILES = ("test_fit.py", "test_friction.py", "test_scale_out.py", "test_notebook_fit.py", "test_performance_smoke.py",
              "test_notebooks.py", "test_tuning_cli.py", "test_controller.py", "test_friction_grad.py",
              "test_docs_examples.py", "test_simulate.py", "test_export.py", "test_delay_lag.py", "test_startup.py",
              "test_fit_frictionless.py", "test_robustness.py", "test_tuning_cma.py", "test_benchmarks_smoke.py",
              "test_controller_gradients.py", "test_cli_bad_input.py", "test_tuning_constraints.py", "test_figures.py",
              "test_friction_law.py", "test_delay_factors.py", "test_tuning_gradients.py", "test_plant_file.py")


def pytest_collection_modifyitems(config, items):
    """The files of ``LONG_FILES`` first, longest first; every other file after them in its usual order; the
    tests of a file stay together and in their order (a stable sort by file)."""
    rank = {name: i for i, name in enumerate(LONG_FILES)}
    items.sort(key=lambda item: rank.get(item.path.name, len(LONG_FILES)))


#: variables of xdist and pytest that a child pytest must not inherit from a worker
_WORKER_VARIABLES = ("PYTEST_XDIST_WORKER", "PYTEST_XDIST_WORKER_COUNT", "PYTEST_XDIST_TESTRUNUID",
                     "PYTEST_CURRENT_TEST", "PYTEST_ADDOPTS")


@pytest.hookimpl(tryfirst=True)
def pytest_pyfunc_call(pyfuncitem):
    """A ``default_xla`` test, in a session that compiles with the fast flags: run it alone in a child pytest
    that compiles with the user's own ``XLA_FLAGS`` (and shares the session's cache), and pass or fail as it
    does.  The test's fixtures of this process are set up but unused."""
    if not (FAST_XLA and pyfuncitem.get_closest_marker("default_xla")):
        return None
    env = {k: v for k, v in os.environ.items() if k not in _WORKER_VARIABLES}
    env.update(CRANEJAX_TEST_XLA="default", XLA_FLAGS=os.environ["CRANEJAX_TEST_USER_XLA_FLAGS"])
    res = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:xdist", "-p", "no:cacheprovider",
                          pyfuncitem.nodeid], cwd=pyfuncitem.config.rootpath, env=env, capture_output=True, text=True)
    if res.returncode != 0:
        pytest.fail(f"with XLA's default flags (a child pytest, exit code {res.returncode}):\n"
                    f"{res.stdout[-6000:]}{res.stderr[-3000:]}", pytrace=False)
    return True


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
