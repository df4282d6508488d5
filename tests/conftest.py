"""Test-session set-up: float64 is available everywhere (tests that want the
fast float32 path pass dtype=jnp.float32 to simulate explicitly)."""

import os

os.environ.setdefault("MPLBACKEND", "Agg")
# the CLIs called in-process and in subprocesses compile everything (no user cache read or written),
# except where a test sets its own cache folder (tests/test_startup.py)
os.environ.setdefault("CRANEJAX_CACHE", "0")

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

import pytest  # noqa: E402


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
