"""The examples in the documentation run, so they cannot go stale.

A fenced block in a page under docs/ preceded by the line ``<!-- runnable -->``
is executed (Python: the page's runnable blocks in order, in one namespace, in
a temporary folder); ``<!-- runnable: slow -->`` marks a block that only the
slow test runs; ``<!-- runnable: config NAME.toml -->`` before a ```toml block
makes it a ``cranejax tune`` config that must load.  The README's Python
blocks are run by the slow test."""

from __future__ import annotations

import pathlib
import re

import pytest

ROOT = pathlib.Path(__file__).resolve().parent.parent
PAGES = sorted((ROOT / "docs").rglob("*.md"))
BLOCK = re.compile(r"<!-- runnable(?:: ([^>]*?))? -->\n```(\w+)\n(.*?)```", re.DOTALL)


def runnable(text: str):
    """(mark, language, source) of every block marked runnable in ``text``."""
    return [(m.group(1) or "", m.group(2), m.group(3)) for m in BLOCK.finditer(text)]


def _run(blocks, where, monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)
    ns: dict = {"__name__": "__docs__"}
    for i, src in enumerate(blocks):
        exec(compile(src, f"{where} block {i + 1}", "exec"), ns)  # noqa: S102 -- the repository's own examples
    return ns


def test_the_marker_finds_blocks():
    text = "x\n<!-- runnable -->\n```python\na = 1\n```\n<!-- runnable: slow -->\n```python\nb = 2\n```\n```python\nc\n```\n"
    assert runnable(text) == [("", "python", "a = 1\n"), ("slow", "python", "b = 2\n")]
    assert sum(len(runnable(p.read_text())) for p in PAGES) >= 4, "the docs mark their examples runnable"


QUICK = [(p, [s for m, lang, s in runnable(p.read_text()) if lang == "python" and m == ""]) for p in PAGES]


@pytest.mark.parametrize("page,blocks", [q for q in QUICK if q[1]], ids=lambda x: x.stem if isinstance(x, pathlib.Path) else "")
def test_page_examples_run(page, blocks, monkeypatch, tmp_path):
    _run(blocks, page.name, monkeypatch, tmp_path)


@pytest.mark.slow
@pytest.mark.parametrize("page", [p for p in PAGES if any(m == "slow" for m, _, _ in runnable(p.read_text()))],
                         ids=lambda p: p.stem)
def test_slow_page_examples_run(page, monkeypatch, tmp_path):
    blocks = [s for m, lang, s in runnable(page.read_text()) if lang == "python"]
    _run(blocks, page.name, monkeypatch, tmp_path)


@pytest.mark.slow
def test_readme_examples_run(monkeypatch, tmp_path):
    blocks = re.findall(r"```python\n(.*?)```", (ROOT / "README.md").read_text(), re.DOTALL)
    assert len(blocks) >= 2
    for i, block in enumerate(blocks):  # each README block stands alone
        ns = _run([block], f"README.md block {i + 1}", monkeypatch, tmp_path)
    assert "g" in ns


def test_config_examples_load(tmp_path):
    from tuning import config as cfgmod

    found = 0
    for page in PAGES:
        for mark, lang, src in runnable(page.read_text()):
            if mark.startswith("config "):
                assert lang == "toml", (page.name, mark)
                path = tmp_path / mark.split()[1]
                path.write_text(src)
                cfg, _ = cfgmod.load(str(path))  # raises ConfigError naming the key
                assert cfg["controller"]["law"]
                found += 1
    assert found >= 1
