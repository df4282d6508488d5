"""Benchmarks of cranejax against peer implementations (issue 4); run ``python -m benchmarks``."""


def write_json(path: str, obj, default=None) -> None:
    """Write ``obj`` as indented strict JSON to ``path``, creating its folder
    (NaN as null, ±inf as "inf"/"-inf": ``cranejax.common.jsonio``);
    ``default`` converts other objects, as for ``json.dumps``."""
    from cranejax.common import jsonio  # here, not at import: callers set XLA/JAX environment first

    jsonio.write(path, obj, default=default)
