"""The house drawn from its imports: no module of ``cranejax`` or ``tuning``
imports, directly or through others, a module that imports it back.

Imports are read from the source (``ast``), at module level and inside
functions alike (a lazy import is still a dependency), so the test needs no
JAX; only an ``if __name__ == "__main__":`` block is left out (a ``python -m``
shim that hands over to a command-line module is never run on import).
``from . import x`` counts as an import of the submodule ``x`` when it is
one, and of the package otherwise; a package's ``__init__`` is left out
as the importer of its own submodules (a facade re-exports them), but it
counts where a submodule imports it."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("cranejax", "tuning", "studies")


def _modules():
    mods = {}
    for pkg in PACKAGES:
        for path in (ROOT / pkg).rglob("*.py"):
            parts = path.relative_to(ROOT).with_suffix("").parts
            name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
            mods[name] = path
    return mods


def _resolve(importer: str, is_pkg: bool, node: ast.ImportFrom) -> str:
    if not node.level:
        return node.module or ""
    base = importer.split(".")
    base = base if is_pkg else base[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def _is_main_block(node) -> bool:
    """``if __name__ == "__main__":``: runs only when the file is the script (named ``__main__``),
    never when the module is imported, so its imports are not the module's."""
    t = getattr(node, "test", None)
    return (isinstance(node, ast.If) and isinstance(t, ast.Compare) and isinstance(t.left, ast.Name)
            and t.left.id == "__name__" and len(t.comparators) == 1
            and isinstance(t.comparators[0], ast.Constant) and t.comparators[0].value == "__main__")


def _import_nodes(tree):
    """The import statements of a module, leaving out its ``__main__`` block."""
    todo = [tree]
    while todo:
        node = todo.pop()
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            yield node
        todo.extend(c for c in ast.iter_child_nodes(node) if not _is_main_block(c))


def import_graph():
    """{module: set of project modules it imports}."""
    mods = _modules()
    graph = {}
    for name, path in mods.items():
        is_pkg = path.name == "__init__.py"
        deps = set()
        for node in _import_nodes(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = _resolve(name, is_pkg, node)
                targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in mods else base for a in node.names]
            else:
                continue
            for t in targets:
                while t and t not in mods:
                    t = t.rpartition(".")[0]
                if t and t != name and not (is_pkg and t.startswith(name + ".")):
                    deps.add(t)
        graph[name] = deps
    return graph


def cycles(graph):
    """The strongly connected components with more than one module (Tarjan)."""
    index, low, stack, on, out, counter = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_the_graph_sees_known_edges():
    g = import_graph()
    assert "cranejax.plant.dynamics" in g["cranejax.sim.friction"]
    assert "cranejax.control.gains" in g["cranejax.control.files"]


def test_a_main_block_is_not_an_import():
    tree = ast.parse("import a\nif __name__ == '__main__':\n    import b\nif x:\n    import c\n")
    assert sorted(n.names[0].name for n in _import_nodes(tree)) == ["a", "c"]


def test_cycle_finder_finds_a_planted_cycle():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_no_import_cycles():
    found = cycles(import_graph())
    assert not found, "import cycles: " + "; ".join(" <-> ".join(c) for c in found)


#: The floors of the house, ground up; a module may import only from its own
#: floor or below (the facade ``cranejax`` and the applications above are
#: never imported by them).
FLOORS = ("cranejax.common", "cranejax.plant", "cranejax.control", "cranejax.sim", "cranejax.analysis")


def upward_imports(graph):
    """(importer, imported) pairs where a floor module imports a higher floor,
    the facade or an application module."""
    def floor(m):
        return next((i for i, f in enumerate(FLOORS) if m == f or m.startswith(f + ".")), None)

    return sorted((m, d) for m, deps in graph.items() if floor(m) is not None
                  for d in deps if floor(d) is None or floor(d) > floor(m))


def test_upward_finder_finds_a_planted_edge():
    assert upward_imports({"cranejax.control.base": {"cranejax.sim.integrate", "cranejax.plant.params"}}) == [
        ("cranejax.control.base", "cranejax.sim.integrate")]


def test_no_upward_imports():
    assert upward_imports(import_graph()) == []
