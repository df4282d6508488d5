"""The documentation site covers the code: every public name is in the API
reference with a docstring, the generated CLI reference lists every flag of
every subcommand, and the nav of mkdocs.yml points at pages that exist.

The site itself is built in strict mode by ``.ci/run`` (``mkdocs build
--strict``); these checks run without mkdocs, through the build hook's plain
functions (``docs/hooks/cranejax_docs.py``)."""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import inspect
import pathlib
import re

import pytest

ROOT = pathlib.Path(__file__).resolve().parent.parent
API_PAGES = {"cranejax": "cranejax.md", "cranejax.internal": "internal.md", "tuning": "tuning.md"}


def _hook():
    spec = importlib.util.spec_from_file_location("cranejax_docs", ROOT / "docs" / "hooks" / "cranejax_docs.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


HOOK = _hook()


@pytest.mark.parametrize("module", sorted(API_PAGES))
def test_every_public_name_is_in_the_api_reference(module):
    names = importlib.import_module(module).__all__
    assert HOOK.api_names(module) == list(names), "the hook reads __all__ from the source"
    page = (ROOT / "docs" / "api" / API_PAGES[module]).read_text()
    built = HOOK.api_page_markdown(page)
    entries = HOOK.documented(built)
    assert {f"{module}.{n}" for n in names} <= entries, sorted({f"{module}.{n}" for n in names} - entries)
    assert f"<!-- api-complete: {module} -->" in page, "the page completes itself with names added later"


def test_the_completion_adds_what_a_page_lacks():
    page = "# x\n\n::: tuning.Tuner\n\n<!-- api-complete: tuning -->\n"
    built = HOOK.api_page_markdown(page)
    assert "## Other public names" in built and "::: tuning.ParamSpace" in built
    assert built.count("::: tuning.Tuner") == 1


@pytest.mark.parametrize("module", sorted(API_PAGES))
def test_public_functions_and_classes_have_docstrings(module):
    mod = importlib.import_module(module)
    missing = []
    for name in mod.__all__:
        obj = getattr(mod, name)
        if (inspect.isfunction(obj) or inspect.isclass(obj) or inspect.ismodule(obj)) and not (obj.__doc__ or "").strip():
            missing.append(name)
    if module == "cranejax.internal":  # the inner surface: a private helper re-exported for tests
        missing = [n for n in missing if n != "cast"]
    assert not missing, missing


def test_cli_reference_lists_every_flag():
    from cranejax.cli import build_parser

    ref = HOOK.cli_reference()
    parser = build_parser()
    subs = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction)).choices
    assert {"simulate", "robustness", "tune"} <= set(subs)
    for name, sub in subs.items():
        section = ref.split(f"### `cranejax {name}`", 1)[1].split("\n### ", 1)[0]
        for action in sub._actions:
            for flag in action.option_strings:
                if flag not in ("-h", "--help"):
                    assert re.search(rf"`{re.escape(flag)}[ `]", section), (name, flag)
    for flag in ("--kick", "--u-max", "--sensor-resolution", "--m-t", "--J"):  # once missing from the synopsis
        assert flag in ref


def test_nav_points_at_pages_that_exist():
    nav = re.findall(r"^\s*- [^:\n]+: (\S+\.md)\s*$", (ROOT / "mkdocs.yml").read_text(), re.MULTILINE)
    assert len(nav) >= 15
    missing = [p for p in nav if not (ROOT / "docs" / p).exists()]
    assert not missing, missing
    pages = {"getting-started.md", "tune-your-crane.md", "robustness.md", "running-bigger.md", "model.md",
             "paper-findings.md", "performance.md", "cli.md"}
    assert pages <= set(nav)
    assert "<!-- cli-reference -->" in (ROOT / "docs" / "cli.md").read_text()
