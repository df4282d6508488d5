"""Stored programs (``cranejax.common.stored``): a program is stored once per
signature, loaded by the same signature and by nothing else, and a file that
does not load is compiled again; calls the key cannot describe go the usual
way.  The fresh-process reload of ``cranejax simulate`` is in
``tests/test_startup.py``."""

from __future__ import annotations

import collections
import dataclasses
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from cranejax.common import stored

EVENTS = collections.Counter()
jax.monitoring.register_event_listener(lambda event, **kw: EVENTS.update([event]))


@jax.jit
def _affine(x, a):
    return {"y": x * a + 1.0, "n": jnp.sum(x)}


_scaled = jax.jit(lambda x, k: x * k, static_argnums=1)


def _fresh_process(monkeypatch):
    """As in a new process: an empty memo, and JAX's in-memory caches cleared
    (a program compiled in this process again comes from there, and is not
    stored: ``stored._compile_fresh``)."""
    monkeypatch.setattr(stored, "_MEMO", {})
    jax.clear_caches()


@pytest.fixture
def folder(tmp_path, monkeypatch):
    """A folder of its own, in a fresh process."""
    monkeypatch.setattr(stored, "_folder", lambda: str(tmp_path))
    _fresh_process(monkeypatch)
    return tmp_path


def _files(folder):
    return sorted(n for n in os.listdir(folder) if n.endswith("-program"))


def _counts():
    return EVENTS[stored.STORED], EVENTS[stored.LOADED]


def test_stored_then_loaded_bit_identical(folder, monkeypatch):
    x = np.linspace(0.0, 1.0, 7, dtype=np.float32)
    s0, l0 = _counts()
    out = stored.call(_affine, "test_affine", (x, 0.3))
    assert _counts() == (s0 + 1, l0) and len(_files(folder)) == 1
    _fresh_process(monkeypatch)  # a later process
    again = stored.call(_affine, "test_affine", (x, 0.3))
    assert _counts() == (s0 + 1, l0 + 1)
    ref = _affine(x, 0.3)
    for got in (out, again):
        assert set(got) == {"y", "n"}
        for k in ref:
            assert np.asarray(got[k]).tobytes() == np.asarray(ref[k]).tobytes()


def test_other_signature_code_or_static_misses(folder, monkeypatch):
    x = np.ones(3, np.float32)
    stored.call(_scaled, "test_scaled", (x,), (2,))
    stored.call(_scaled, "test_scaled", (x,), (3,))  # another static argument
    stored.call(_scaled, "test_scaled", (np.ones(4, np.float32),), (2,))  # another shape
    stored.call(_scaled, "test_scaled", (np.ones(3, np.int32),), (2,))  # another dtype
    assert len(_files(folder)) == 4
    k = stored.key("test_scaled", (x,), (2,))
    monkeypatch.setattr(stored, "_DIGEST", ["an edited cranejax"])  # any change of the package's files
    assert stored.key("test_scaled", (x,), (2,)) != k
    _fresh_process(monkeypatch)
    s0, l0 = _counts()
    assert np.asarray(stored.call(_scaled, "test_scaled", (x,), (2,))).tolist() == [2.0, 2.0, 2.0]
    assert _counts() == (s0 + 1, l0) and len(_files(folder)) == 5  # compiled and stored, the old one not used


def test_weak_type_is_part_of_the_key():
    assert stored.key("t", (1.0,), ()) != stored.key("t", (np.float32(1.0),), ())


def test_a_damaged_file_is_compiled_again(folder, monkeypatch):
    x = np.arange(3.0, dtype=np.float32)
    stored.call(_affine, "test_affine", (x, 2.0))
    (path,) = _files(folder)
    (folder / path).write_bytes(b"not a program")
    _fresh_process(monkeypatch)
    s0, l0 = _counts()
    out = stored.call(_affine, "test_affine", (x, 2.0))
    assert _counts() == (s0 + 1, l0)  # not loaded; stored again
    assert np.asarray(out["y"]).tolist() == [1.0, 3.0, 5.0]
    _fresh_process(monkeypatch)
    stored.call(_affine, "test_affine", (x, 2.0))
    assert _counts() == (s0 + 1, l0 + 1)


@dataclasses.dataclass(frozen=True)
class _NotOurs:  # a static value of a type outside cranejax: its code is not in the key
    n: int = 2


def test_what_the_key_cannot_describe_runs_as_usual(folder):
    x = np.ones(3, np.float32)
    with pytest.raises(stored.Unstorable):
        stored.describe(_NotOurs())
    with pytest.raises(stored.Unstorable):
        stored.describe(object())
    s0, l0 = _counts()
    f = jax.jit(lambda x, s: x * s.n, static_argnums=1)
    assert np.asarray(stored.call(f, "test_other", (x,), (_NotOurs(),))).tolist() == [2.0, 2.0, 2.0]
    traced = jax.jit(lambda x: stored.call(_affine, "test_affine", (x, 1.0))["y"])(x)  # a traced argument
    assert np.asarray(traced).tolist() == [2.0, 2.0, 2.0]
    assert jax.grad(lambda a: stored.call(_affine, "test_affine", (x, a))["n"])(1.0) == 0.0
    assert _counts() == (s0, l0) and _files(folder) == []


def test_cranejax_types_are_described_with_their_fields():
    from cranejax.sim.rollout import Features, SimConfig

    d = stored.describe((SimConfig(1e-3, 5, 5e-3, 2, 10, False), Features(tile=8)))
    assert "cranejax.sim.rollout.SimConfig" in d and "int:8" in d and "float:0.001" in d
    assert d != stored.describe((SimConfig(1e-3, 5, 5e-3, 2, 11, False), Features(tile=8)))


_SCRIPT = """
import json, sys
import jax, jax.numpy as jnp, numpy as np
from cranejax.common import stored
events = {"loaded": 0, "stored": 0}
jax.monitoring.register_event_listener(
    lambda e, **k: events.update({n: events[n] + 1 for n, v in (("loaded", stored.LOADED), ("stored", stored.STORED)) if e == v}))
f = jax.jit(lambda x, a: jnp.cumsum(jnp.sin(x) * a + 1.0) / (1.0 + jnp.abs(x)))
x = np.linspace(-2.0, 2.0, 33, dtype=np.float32)
y = f(x, 0.7) if sys.argv[1] == "plain" else stored.call(f, "test_fresh", (x, 0.7))
print(json.dumps(dict(events, y=np.asarray(y).tolist())))
"""


def test_a_program_in_jaxs_cache_is_compiled_again_to_be_stored(tmp_path):
    """Process 1 fills JAX's cache with a program (a plain jit call); process
    2 stores it: compiled again, not the executable JAX's cache holds (XLA:CPU
    cannot serialize a loaded executable again: process 3 would fail to run
    the copy, ``NOT_FOUND: Function ... not found``); process 3 loads it."""
    import json
    import subprocess
    import sys

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    env = dict(os.environ, PYTHONPATH=root, JAX_COMPILATION_CACHE_DIR=str(tmp_path),
               JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0")
    out = []
    for mode in ("plain", "stored", "stored"):
        r = subprocess.run([sys.executable, "-c", _SCRIPT, mode], env=env, capture_output=True, text=True, cwd=root)
        assert r.returncode == 0, r.stderr
        out.append(json.loads(r.stdout.strip().splitlines()[-1]))
    assert [(o["stored"], o["loaded"]) for o in out] == [(0, 0), (1, 0), (0, 1)], out
    assert out[0]["y"] == out[1]["y"] == out[2]["y"]


def test_a_program_that_cannot_be_serialized_is_marked_and_then_run_as_usual(folder, monkeypatch):
    from jax.experimental import serialize_executable

    x = np.ones(3, np.float32)

    def refuse(compiled):
        raise NotImplementedError("serialize_executables with const_args")

    monkeypatch.setattr(serialize_executable, "serialize", refuse)
    s0, l0 = _counts()
    assert np.asarray(stored.call(_affine, "test_marked", (x, 2.0))["y"]).tolist() == [3.0, 3.0, 3.0]
    (path,) = _files(folder)
    assert (folder / path).read_bytes() == stored.NOT_STORABLE and _counts() == (s0, l0)
    _fresh_process(monkeypatch)

    def no_compile(*args):
        raise AssertionError("compiled again for storing")

    monkeypatch.setattr(stored, "_compile_fresh", no_compile)
    assert np.asarray(stored.call(_affine, "test_marked", (x, 2.0))["y"]).tolist() == [3.0, 3.0, 3.0]
    assert _counts() == (s0, l0)
