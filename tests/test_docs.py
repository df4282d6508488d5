"""The repository's documents agree with it: citations of the model notes
point at sections that exist and never outside the repository, the docs'
claims about configs, snippets and the notebooks' output folder hold, the
README fits on a few screens, links into docs/ that exist, and repeats no
paragraph of the docs."""

from __future__ import annotations

import ast
import builtins
import os
import pathlib
import re
import subprocess
import unicodedata

import nbformat
import pytest

ROOT = pathlib.Path(__file__).resolve().parent.parent
README = (ROOT / "README.md").read_text()
MODEL = (ROOT / "docs" / "model.md").read_text()
PAGES = {p: p.read_text() for p in sorted((ROOT / "docs").rglob("*.md"))}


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


def test_docs_count_the_ready_made_studies():
    m = re.search(r"(\w+) ready-made studies: (.*?)\. The notebook", (ROOT / "docs" / "robustness.md").read_text(), re.DOTALL)
    assert m, "the robustness page's list of ready-made studies"
    listed = set(re.findall(r"configs/(robustness_\w+\.toml)", m.group(2)))
    on_disk = {p.name for p in (ROOT / "configs").glob("robustness_*.toml")}
    assert listed == on_disk
    words = {"two": 2, "three": 3, "four": 4, "five": 5, "six": 6}
    assert words[m.group(1).lower()] == len(on_disk)


def _python_blocks(text):
    return re.findall(r"```python\n(.*?)```", text, re.DOTALL)


def test_snippets_import_what_they_use():
    """Each Python snippet of the README, and each runnable one of the docs (a
    page's runnable blocks together), imports every top-level module name it uses."""
    snippets = _python_blocks(README)
    for text in PAGES.values():
        runnable = re.findall(r"<!-- runnable(?:: slow)? -->\n```python\n(.*?)```", text, re.DOTALL)
        if runnable:
            snippets.append("\n".join(runnable))
    for block in snippets:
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
    assert any("from cranejax.animation import animate" in b and "import cranejax\n" in b for b in snippets)


@pytest.mark.parametrize("path", sorted((ROOT / "notebooks").glob("*.ipynb")), ids=lambda p: p.stem)
def test_notebook_figures_go_where_the_docs_say(path, monkeypatch):
    """Started from notebooks/ (as the notebooks page suggests) without CRANEJAX_NB_OUT,
    a notebook writes under out/notebooks/NAME of the repository."""
    assert "under `out/notebooks/NOTEBOOK/` of the repository" in (ROOT / "docs" / "notebooks.md").read_text()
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


def test_readme_fits_and_has_the_two_commands():
    assert len(README.splitlines()) <= 200
    commands = re.findall(r"```bash\n(python3 -m venv .venv && .*?)\n```", README)
    assert len(commands) == 2, commands
    assert "studies.main_job" in commands[0] and "pytest" in commands[1]
    ci = (ROOT / ".ci" / "run").read_text()
    assert commands[1] in ci.splitlines(), "`.ci/run` runs exactly the README's test command"
    assert "mkdocs build --strict" in ci


def _slug(heading: str) -> str:
    """The anchor mkdocs (Python-Markdown's toc) gives a heading."""
    text = re.sub(r"`|\*\*|\[|\]\([^)]*\)", "", heading)
    text = unicodedata.normalize("NFKD", text).encode("ascii", "ignore").decode()
    text = re.sub(r"[^\w\s-]", "", text).strip().lower()
    return re.sub(r"[-\s]+", "-", text)


def _anchors(text: str) -> set:
    heads = re.findall(r"^#{1,6} (.+?)\s*$", re.sub(r"```.*?```", "", text, flags=re.DOTALL), re.MULTILINE)
    return {_slug(h) for h in heads} | set(re.findall(r'<a id="([\w-]+)"></a>', text))


def test_slug_matches_mkdocs():
    assert _slug("The config: scenarios, laws and the Python pieces") == "the-config-scenarios-laws-and-the-python-pieces"
    assert (
        _slug("Swing-aware laws: linear evidence and held-out results") == "swing-aware-laws-linear-evidence-and-held-out-results"
    )
    assert _slug("6. Friction") == "6-friction"


def test_readme_links_into_docs_resolve():
    links = re.findall(r"\]\((docs/[^)#\s]*)(?:#([\w-]+))?\)", README)
    assert len(links) >= 15
    for path, anchor in links:
        target = ROOT / path
        assert target.exists(), path
        if anchor:
            assert anchor in _anchors(target.read_text()), f"{path}#{anchor}"


def _paragraphs(text: str):
    text = re.sub(r"```.*?```", "", text, flags=re.DOTALL)
    for para in re.split(r"\n\s*\n", text):
        flat = " ".join(para.split())
        if len(flat) >= 100 and not flat.startswith("|"):
            yield flat


def test_no_paragraph_in_both_the_readme_and_the_docs():
    readme = set(_paragraphs(README))
    for page, text in PAGES.items():
        both = readme & set(_paragraphs(text))
        assert not both, (page.name, sorted(both)[:1])


def test_robustness_text_exists_once():
    """The study vocabulary lives on the robustness page alone."""
    marker = "Distributions: a plain value (fixed)"
    holders = [p.name for p, t in PAGES.items() if marker in t] + (["README.md"] if marker in README else [])
    assert holders == ["robustness.md"], holders
