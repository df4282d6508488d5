"""Layout rules that a grep can check: nothing outside ``cranejax/`` reaches
into a private name of the core.

Benchmarks, tests, tuning, notebooks and docs' code use the public API or
``cranejax.internal``.  A private name is one with a leading underscore (not a
dunder): a module such as ``cranejax._x`` or ``cranejax.robustness._config``,
or an attribute such as ``rollout._rollout_jit`` reached through any name
bound to a cranejax module.
"""

import ast
import json
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OUTSIDE = ("benchmarks", "tests", "tuning", "notebooks", "docs", "configs")


def _private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def private_uses(source: str) -> list[str]:
    """``line: what`` for every private cranejax name imported or reached in
    ``source`` (Python text)."""
    tree = ast.parse(source)
    found, bound = [], set()  # names bound to cranejax modules (or to objects taken from them)
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                if a.name.split(".")[0] == "cranejax":
                    if any(_private(p) for p in a.name.split(".")):
                        found.append(f"{node.lineno}: import {a.name}")
                    bound.add(a.asname or "cranejax")
        elif isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] == "cranejax":
            if any(_private(p) for p in node.module.split(".")):
                found.append(f"{node.lineno}: from {node.module} import ...")
            for a in node.names:
                if _private(a.name):
                    found.append(f"{node.lineno}: from {node.module} import {a.name}")
                bound.add(a.asname or a.name)
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and _private(node.attr):
            root = node.value
            while isinstance(root, ast.Attribute):
                root = root.value
            if isinstance(root, ast.Name) and root.id in bound:
                found.append(f"{node.lineno}: {ast.unparse(node)}")
    return found


def _sources():
    for top in OUTSIDE:
        for path in sorted((ROOT / top).rglob("*.py")):
            yield path, path.read_text()
        for path in sorted((ROOT / top).rglob("*.ipynb")):
            cells = json.loads(path.read_text())["cells"]
            code = "\n".join("".join(c["source"]) for c in cells if c["cell_type"] == "code")
            yield path, "\n".join(l for l in code.splitlines() if not l.lstrip().startswith(("%", "!")))


def test_checker_flags_private_uses():
    bad = """
import cranejax._simulate
from cranejax.sim.rollout import _measure, simulate
from cranejax.robustness._config import load
from cranejax.sim import integrate as I
import cranejax as cj
x = I._smooth_step
y = cj.sim.rollout._rollout_jit
"""
    assert [f.split(": ")[1] for f in private_uses(bad)] == [
        "import cranejax._simulate", "from cranejax.sim.rollout import _measure",
        "from cranejax.robustness._config import ...", "I._smooth_step", "cj.sim.rollout._rollout_jit"]
    good = """
import cranejax as cj
from cranejax import internal
from cranejax.internal import measurement as _measure
from benchmarks.core_speed import _batch
x = internal.smooth_step; y = cj.simulate; z = _batch; w = cj.__version__
"""
    assert private_uses(good) == []


def test_nothing_outside_the_core_imports_a_private_name():
    offenders = [f"{path.relative_to(ROOT)}:{use}" for path, src in _sources() for use in private_uses(src)]
    assert not offenders, "private cranejax names used outside cranejax/ (use cranejax.internal):\n" + "\n".join(offenders)
