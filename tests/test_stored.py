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


@pytest.fixture
def folder(tmp_path, monkeypatch):
    """A folder of its own, and an empty in-process memo (a fresh process)."""
    monkeypatch.setattr(stored, "_folder", lambda: str(tmp_path))
    monkeypatch.setattr(stored, "_MEMO", {})
    return tmp_path


def _files(folder):
    return sorted(n for n in os.listdir(folder) if n.endswith("-program"))


def _counts():
    return EVENTS[stored.STORED], EVENTS[stored.LOADED]


def test_stored_then_loaded_bit_identical(folder, monkeypatch):
    x = np.linspace(0.0, 1.0, 7, dtype=np.float32)
    ref = _affine(x, 0.3)
    s0, l0 = _counts()
    out = stored.call(_affine, "test_affine", (x, 0.3))
    assert _counts() == (s0 + 1, l0) and len(_files(folder)) == 1
    monkeypatch.setattr(stored, "_MEMO", {})  # a later process
    again = stored.call(_affine, "test_affine", (x, 0.3))
    assert _counts() == (s0 + 1, l0 + 1)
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
    monkeypatch.setattr(stored, "_MEMO", {})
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
    monkeypatch.setattr(stored, "_MEMO", {})
    s0, l0 = _counts()
    out = stored.call(_affine, "test_affine", (x, 2.0))
    assert _counts() == (s0 + 1, l0)  # not loaded; stored again
    assert np.asarray(out["y"]).tolist() == [1.0, 3.0, 5.0]
    monkeypatch.setattr(stored, "_MEMO", {})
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
