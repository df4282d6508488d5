"""Lazy package facades: a package's public names imported on first use.

A package ``__init__`` lists its public names as ordinary imports inside
``if TYPE_CHECKING:`` (so that type checkers, IDEs and readers see them, and
the list is written once), then ends with::

    __getattr__, __dir__ = lazy.facade(__name__, __file__)

``facade`` reads those ``from ... import ...`` statements from the file's
source (no module is imported) and returns the module ``__getattr__`` and
``__dir__`` of PEP 562: ``package.name`` imports the defining module the
first time and caches the value in the package, so ``import cranejax``
costs only what is used (``cranejax --help`` never starts JAX).
"""

from __future__ import annotations

import ast
import importlib
import sys


def _lazy_imports(package: str, path: str) -> dict[str, tuple[str, str]]:
    """{public name: (absolute module, attribute)} from the ``from … import``
    statements under ``if TYPE_CHECKING:`` in the source file ``path``."""
    with open(path, encoding="utf-8") as fh:
        tree = ast.parse(fh.read(), path)
    table = {}
    for node in tree.body:
        if not (isinstance(node, ast.If) and isinstance(node.test, ast.Name) and node.test.id == "TYPE_CHECKING"):
            continue
        for imp in node.body:
            if not isinstance(imp, ast.ImportFrom):
                raise TypeError(f"{path}: only 'from ... import ...' statements go under TYPE_CHECKING")
            base = package.split(".")
            if imp.level:
                base = base[: len(base) - imp.level + 1]
            module = ".".join(base + ([imp.module] if imp.module else [])) if imp.level else imp.module
            for alias in imp.names:
                table[alias.asname or alias.name] = (module, alias.name)
    return table


def facade(package: str, path: str):
    """(``__getattr__``, ``__dir__``) for the package ``package`` whose
    ``__init__`` source is ``path`` (see the module docstring)."""
    table = _lazy_imports(package, path)

    def __getattr__(name: str):
        try:
            module, attr = table[name]
        except KeyError:
            raise AttributeError(f"module {package!r} has no attribute {name!r}") from None
        if module == package:  # from . import experiments: a submodule
            value = importlib.import_module(f"{module}.{attr}")
        else:
            mod = importlib.import_module(module)
            try:
                value = getattr(mod, attr)
            except AttributeError:  # from .analysis import metrics: a submodule
                value = importlib.import_module(f"{module}.{attr}")
        setattr(sys.modules[package], name, value)  # the next access skips __getattr__
        return value

    def __dir__():
        return sorted(set(vars(sys.modules[package])) | set(table))

    return __getattr__, __dir__
