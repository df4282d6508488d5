"""A tiny decorator that turns a frozen dataclass into a JAX pytree.

Fields declared with ``static_field()`` are pytree metadata (hashable, part of
the jit cache key); every other field is a pytree leaf (an array or a nested
pytree).  ``replace`` returns a copy with some fields changed (and re-runs
validation).

Unflattening bypasses ``__init__``: JAX rebuilds nodes with tracers, ``None``
placeholders or ``in_axes`` integers as leaves, none of which should meet the
constructor's validation.  Validation therefore runs exactly when a user
constructs (or ``replace``-s) an object.
"""

from __future__ import annotations

import dataclasses

import jax


def static_field(**kwargs):
    """A dataclass field stored as pytree metadata rather than as a leaf."""
    return dataclasses.field(metadata={"static": True}, **kwargs)


def pytree_dataclass(cls):
    """Make ``cls`` a frozen dataclass registered as a JAX pytree node."""
    cls = dataclasses.dataclass(frozen=True)(cls)
    fields = dataclasses.fields(cls)
    meta = tuple(f.name for f in fields if f.metadata.get("static", False))
    data = tuple(f.name for f in fields if not f.metadata.get("static", False))

    def flatten_with_keys(obj):
        children = [(jax.tree_util.GetAttrKey(n), getattr(obj, n)) for n in data]
        return children, tuple(getattr(obj, n) for n in meta)

    def unflatten(aux, children):
        obj = object.__new__(cls)
        for n, v in zip(data, children):
            object.__setattr__(obj, n, v)
        for n, v in zip(meta, aux):
            object.__setattr__(obj, n, v)
        return obj

    jax.tree_util.register_pytree_with_keys(
        cls,
        flatten_with_keys,
        unflatten,
        flatten_func=lambda o: ([getattr(o, n) for n in data], tuple(getattr(o, n) for n in meta)),
    )
    cls.replace = lambda self, **changes: dataclasses.replace(self, **changes)
    return cls
