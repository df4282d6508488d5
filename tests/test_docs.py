"""The repository's documents agree with it: citations of the model notes
point at sections that exist and never outside the repository, the README's
claims about configs, snippets and the notebooks' output folder hold."""

from __future__ import annotations

import ast
import builtins
import os
import pathlib
import re
import subprocess

import nbformat
import pytest

ROOT = pathlib.Path(__file__).resolve().parent.parent
README = (ROOT / "README.md").read_text()
MODEL = (ROOT / "docs" / "model.md").read_text()


def tracked_text_files():
    names = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True).stdout.split()
    for name in names:
        path = ROOT / name
        if path.suffix in (".py", ".md", ".toml", ".ipynb", ".cfg", ".txt", ".json") and path.is_file():
            yield name, path.read_text(errors="replace")


def test_model_notes_are_cited_in_the_repository_only():
    outside = ("DES" + "IGN.md", "../" + "shared")  # split so that this file does not match itself
    hits = [(n, s) for n, text in tracked_text_files() for s in outside if s in text]
    assert not hits, hits
    anchors = set(re.findall(r'<a id="([a-z0-9-]+)"></a>', MODEL))
    assert {"coordinates", "paper-errors", "friction", "controller", "rest-point", "lqr", "structure-limit"} <= anchors
    cited = {(n, a) for n, text in tracked_text_files() for a in re.findall(r"model\.md#([a-z0-9-]+)", text)}
    assert cited and all(a in anchors for _, a in cited), sorted(x for x in cited if x[1] not in anchors)


def test_every_config_named_in_code_and_docs_exists():
    named = {(n, c) for n, text in tracked_text_files() for c in re.findall(r"configs/[A-Za-z0-9_]+\.toml", text)}
    missing = sorted((n, c) for n, c in named if not (ROOT / c).exists())
    assert named and not missing, missing


def test_readme_counts_the_ready_made_studies():
    m = re.search(r"(\w+) ready-made studies: (.*?)\. The notebook", README, re.S)
    assert m, "the README's list of ready-made studies"
    listed = set(re.findall(r"configs/(robustness_\w+\.toml)", m.group(2)))
    on_disk = {p.name for p in (ROOT / "configs").glob("robustness_*.toml")}
    assert listed == on_disk
    words = {"two": 2, "three": 3, "four": 4, "five": 5, "six": 6}
    assert words[m.group(1).lower()] == len(on_disk)


def _python_blocks(text):
    return re.findall(r"```python\n(.*?)```", text, re.S)


def test_readme_snippets_import_what_they_use():
    """Each Python snippet of the README imports every top-level module name it uses."""
    for block in _python_blocks(README):
        tree = ast.parse(block)
        bound = {a.asname or a.name.split(".")[0] for node in ast.walk(tree) if isinstance(node, (ast.Import, ast.ImportFrom))
                 for a in node.names}
        bound |= {t.id for node in ast.walk(tree) if isinstance(node, (ast.Assign, ast.For, ast.comprehension))
                  for t in ast.walk(node.target if not isinstance(node, ast.Assign) else node)
                  if isinstance(t, ast.Name) and isinstance(t.ctx, ast.Store)}
        bound |= {n.name for n in ast.walk(tree) if isinstance(n, (ast.FunctionDef, ast.Lambda)) and hasattr(n, "name")}
        bound |= {a.arg for n in ast.walk(tree) if isinstance(n, (ast.FunctionDef, ast.Lambda)) for a in n.args.args}
        used = {n.id for n in ast.walk(tree) if isinstance(n, ast.Name) and isinstance(n.ctx, ast.Load)}
        unbound = used - bound - set(dir(builtins))
        assert not unbound, (unbound, block[:80])
    assert any("from cranejax.animation import animate" in b and "import cranejax\n" in b for b in _python_blocks(README))


@pytest.mark.parametrize("path", sorted((ROOT / "notebooks").glob("*.ipynb")), ids=lambda p: p.stem)
def test_notebook_figures_go_where_the_readme_says(path, monkeypatch):
    """Started from notebooks/ (as the README suggests) without CRANEJAX_NB_OUT,
    a notebook writes under out/notebooks/NAME of the repository."""
    assert "under `out/notebooks/NOTEBOOK/` of the repository" in README
    setup = next(c.source for c in nbformat.read(path, as_version=4).cells if c.cell_type == "code")
    lines = [ln for ln in setup.splitlines() if ln.startswith(("ROOT = ", "OUT = "))]
    assert [ln.split(" = ")[0] for ln in lines] == ["ROOT", "OUT"], "the setup cell defines ROOT, then OUT"
    monkeypatch.delenv("CRANEJAX_NB_OUT", raising=False)
    monkeypatch.chdir(path.parent)
    ns = {"os": os, "pathlib": pathlib}
    exec("\n".join(lines), ns)
    assert ns["OUT"].resolve() == ROOT / "out" / "notebooks" / path.stem
    monkeypatch.setenv("CRANEJAX_NB_OUT", "/tmp/elsewhere")
    exec("\n".join(lines), ns)
    assert ns["OUT"] == pathlib.Path("/tmp/elsewhere") / path.stem
