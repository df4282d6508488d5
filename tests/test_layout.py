"""Layout rules that a grep can check: nothing outside ``cranejax/`` reaches
into a private name of the core.

Benchmarks, tests, tuning, notebooks and docs' code use the public API or
``cranejax.internal``.  A private name is one with a leading underscore (not a
dunder): a module such as ``cranejax._x`` or ``cranejax.robustness._config``,
or an attribute such as ``rollout._rollout_jit`` reached through any name
bound to a cranejax module.

Tuning takes the scenario vocabulary (``FACTORS``, ``parse_factors``,
``generate_columns``, ...) from the core, ``cranejax.sim.factors`` and
``cranejax.sim.distributions``, not from ``cranejax.robustness``, which only
re-exports it for its users.
"""

import ast
import json
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OUTSIDE = ("benchmarks", "tests", "tuning", "studies", "notebooks", "docs", "configs")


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


#: Application packages that take the scenario vocabulary from the core.
VOCABULARY_USERS = ("tuning",)


def forwarded_names() -> set[str]:
    """The names ``cranejax.robustness`` only forwards from the core: its
    facade's imports from ``cranejax.sim`` and ``cranejax.common`` (the
    scenario vocabulary, ``ConfigError``), read from the source."""
    tree = ast.parse((ROOT / "cranejax" / "robustness" / "__init__.py").read_text())
    return {a.asname or a.name for node in ast.walk(tree) if isinstance(node, ast.ImportFrom) and node.level == 2
            and (node.module or "").split(".")[0] in ("sim", "common") for a in node.names}


def robustness_uses(source: str, names) -> list[str]:
    """``line: what`` for every name of ``names`` that ``source`` takes from
    ``cranejax.robustness`` (imported from it, or reached as an attribute of
    a name bound to it)."""
    tree = ast.parse(source)
    found, bound = [], set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                if a.name == "cranejax.robustness" or a.name.startswith("cranejax.robustness."):
                    bound.add(a.asname or "cranejax")
                elif a.name == "cranejax":
                    bound.add(a.asname or "cranejax")
        elif isinstance(node, ast.ImportFrom) and node.module:
            if node.module == "cranejax.robustness" or node.module.startswith("cranejax.robustness."):
                found += [f"{node.lineno}: from {node.module} import {a.name}" for a in node.names if a.name in names]
            elif node.module == "cranejax":
                bound.update(a.asname or a.name for a in node.names if a.name == "robustness")
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and node.attr in names:
            text = ast.unparse(node.value)
            if text.split(".")[0] in bound and (text.endswith("robustness") or text in bound - {"cranejax"}):
                found.append(f"{node.lineno}: {ast.unparse(node)}")
    return found


def test_vocabulary_checker_flags_robustness_uses():
    names = {"FACTORS", "parse_factors", "MAX_SCENARIOS"}
    bad = """
from cranejax.robustness import FACTORS, ScenarioSet
from cranejax.robustness._config import parse_factors
import cranejax.robustness as rb
import cranejax
from cranejax import robustness
x = rb.MAX_SCENARIOS; y = cranejax.robustness.FACTORS; z = robustness.parse_factors
"""
    assert [f.split(": ")[1] for f in robustness_uses(bad, names)] == [
        "from cranejax.robustness import FACTORS", "from cranejax.robustness._config import parse_factors",
        "rb.MAX_SCENARIOS", "cranejax.robustness.FACTORS", "robustness.parse_factors"]
    good = """
from cranejax.robustness import ScenarioSet
from cranejax.sim.factors import FACTORS
import cranejax.robustness as rb
import cranejax.sim.distributions as dist
x = rb.ScenarioSet; y = dist.MAX_SCENARIOS; z = cranejax.sim.factors.FACTORS
"""
    assert robustness_uses(good, names) == []
    assert {"FACTORS", "parse_factors", "generate_columns", "OLD_NAMES", "plant_defaults"} <= forwarded_names()


def test_tuning_takes_the_scenario_vocabulary_from_the_core():
    names = forwarded_names()
    offenders = [f"{path.relative_to(ROOT)}:{use}" for top in VOCABULARY_USERS for path in sorted((ROOT / top).rglob("*.py"))
                 for use in robustness_uses(path.read_text(), names)]
    assert not offenders, ("scenario vocabulary taken from cranejax.robustness (import it from cranejax.sim.factors or "
                           "cranejax.sim.distributions):\n" + "\n".join(offenders))
