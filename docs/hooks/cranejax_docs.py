"""mkdocs hook: the generated parts of the cranejax documentation.

Run by ``mkdocs build`` (``hooks:`` in mkdocs.yml); nothing here is a page.

- ``<!-- cli-reference -->`` in a page is replaced by the reference of every
  ``cranejax`` subcommand, written from the argparse parsers themselves
  (``cranejax.cli.build_parser``, plug-ins included), so the page cannot
  drift from the code.
- ``<!-- api-complete: MODULE -->`` in an API page is replaced by a
  ``::: MODULE.NAME`` entry for every name of ``MODULE.__all__`` that the
  page does not already document, under "Other public names", so a name
  added to the public surface is in the reference at once (and the grouped
  pages say where it belongs).  ``__all__`` is read from the source with
  ``ast``, without importing the package.

``api_names``, ``api_page_markdown`` and ``cli_reference`` are plain
functions that tests call without mkdocs.
"""

from __future__ import annotations

import argparse
import ast
import pathlib
import re
import sys

ROOT = pathlib.Path(__file__).resolve().parents[2]

#: The public surfaces of the reference: module -> source file holding its ``__all__``.
SURFACES = {
    "cranejax": ROOT / "cranejax" / "__init__.py",
    "cranejax.internal": ROOT / "cranejax" / "internal.py",
    "tuning": ROOT / "tuning" / "__init__.py",
}

_API_MARK = re.compile(r"<!-- api-complete: ([\w.]+) -->")
_CLI_MARK = "<!-- cli-reference -->"


def api_names(module: str) -> list[str]:
    """``module.__all__`` (a list of str literals), read from its source."""
    tree = ast.parse(SURFACES[module].read_text())
    for node in tree.body:
        targets = node.targets if isinstance(node, ast.Assign) else [node.target] if isinstance(node, ast.AnnAssign) else []
        if any(isinstance(t, ast.Name) and t.id == "__all__" for t in targets):
            return [ast.literal_eval(e) for e in node.value.elts]
    raise ValueError(f"{SURFACES[module]}: no __all__ list")


def documented(markdown: str) -> set[str]:
    """Dotted names of the ``::: NAME`` entries of a page."""
    return set(re.findall(r"^::: ([\w.]+)\s*$", markdown, re.MULTILINE))


def api_page_markdown(markdown: str) -> str:
    """The page with each ``<!-- api-complete: MODULE -->`` mark replaced by
    entries for the public names it does not yet document."""
    def fill(m):
        module = m.group(1)
        have = documented(markdown)
        missing = [n for n in api_names(module) if f"{module}.{n}" not in have]
        if not missing:
            return ""
        return "## Other public names\n\nNot yet placed in a group above.\n\n" + "\n\n".join(
            f"::: {module}.{n}" for n in missing) + "\n"
    return _API_MARK.sub(fill, markdown)


def _subparsers(parser):
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return action.choices
    return {}


def _flags(action) -> str:
    if not action.option_strings:
        return f"`{action.metavar or action.dest}`"
    if action.nargs == 0:
        return ", ".join(f"`{s}`" for s in action.option_strings)
    mv = action.metavar
    if isinstance(mv, tuple):
        mv = " ".join(mv)
    elif mv is None:
        mv = action.dest.upper()
        if isinstance(action.nargs, int) and action.nargs > 1:
            mv = " ".join([mv] * action.nargs)
    if action.choices is not None and action.metavar is None:
        mv = "{" + ",".join(str(c) for c in action.choices) + "}"
    return ", ".join(f"`{s} {mv}`" for s in action.option_strings)


def _cell(text: str) -> str:
    return " ".join(str(text).split()).replace("|", "\\|")


def _help(action) -> str:
    text = action.help or ""
    if "%(" in text:
        text = text % {**vars(action), "prog": "", "default": action.default}
    return _cell(text)


def cli_reference(prog: str = "cranejax") -> str:
    """Markdown reference of every subcommand: its usage, description and a
    table of its arguments, from the parsers as built by the command line."""
    if str(ROOT) not in sys.path:
        sys.path.insert(0, str(ROOT))
    from cranejax.cli import build_parser

    parser = build_parser()
    subs = _subparsers(parser)
    if "tune" not in subs:  # the tuning plug-in, when the project is not pip-installed
        from tuning.cli import add_parser

        action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
        add_parser(action)
    out = []
    for name, sub in _subparsers(parser).items():
        usage = " ".join(sub.format_usage().replace("usage: ", "", 1).split())
        out += [f"### `{prog} {name}`", "", "```", usage, "```", ""]
        if sub.description:
            out += [_cell(sub.description), ""]
        rows = [a for a in sub._actions if not isinstance(a, argparse._HelpAction)]
        if rows:
            out += ["| argument | default | meaning |", "|---|---|---|"]
            for a in rows:
                default = "" if a.default in (None, False, argparse.SUPPRESS) or a.nargs == 0 else f"`{a.default}`"
                out.append(f"| {_flags(a)} | {default} | {_help(a)} |")
            out.append("")
    return "\n".join(out)


def on_page_markdown(markdown, page, config, files):  # mkdocs hook
    if _CLI_MARK in markdown:
        markdown = markdown.replace(_CLI_MARK, cli_reference())
    if _API_MARK.search(markdown):
        markdown = api_page_markdown(markdown)
    return markdown
