"""``devices.backend_started`` answers without importing JAX, reads JAX's
state once JAX is loaded, and answers "started" (the cautious side) when a
JAX release no longer has the private flag it reads."""

from __future__ import annotations

import subprocess
import sys
import types

from cranejax.common import devices


def test_asking_does_not_import_jax():
    code = ("import sys\nfrom cranejax.common.devices import backend_started\n"
            "print(backend_started(), 'jax' in sys.modules)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.stdout.split() == ["False", "False"], r.stderr[-2000:]


def test_follows_jax_and_is_cautious_without_the_flag(monkeypatch):
    import jax

    jax.numpy.zeros(1).block_until_ready()  # the backend is up in this process
    assert devices.backend_started() is True
    monkeypatch.setitem(sys.modules, "jax._src.xla_bridge", types.SimpleNamespace(backends_are_initialized=lambda: False))
    assert devices.backend_started() is False
    monkeypatch.setitem(sys.modules, "jax._src.xla_bridge", types.SimpleNamespace())  # renamed in a later JAX
    assert devices.backend_started() is True
