"""The ``cranejax`` command line: ``simulate``, ``robustness`` and plug-ins.

Subcommands are registered by modules exposing ``add_parser(subparsers)``,
which adds a parser whose ``func(args) -> int`` runs the command.  Built-in:
``simulate`` (``cranejax.cli.simulate``) and ``robustness``
(``cranejax.robustness``).  Other packages add commands through the
``cranejax.commands`` entry-point group (the ``tuning`` package adds
``tune`` this way), so the simulator never imports them.

Bad arguments (a ``UsageError``, or a ``ConfigError`` from the validators)
give a one-line error naming the argument and exit code 2.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from importlib.metadata import entry_points

from ..common.config import ConfigError

BUILTIN = ("cranejax.cli.simulate", "cranejax.robustness.cli")


class UsageError(Exception):
    """A bad argument value found after parsing; reported with exit code 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit code 2
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="cranejax",
        description="Simulate, tune and stress-test the adaptive output-feedback tower-crane controller "
        "of Wu, Sun, Chen and Fang (and its LQR baseline).",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    for name in BUILTIN:
        try:
            importlib.import_module(name).add_parser(sub)
        except ModuleNotFoundError as exc:
            if not name.startswith(str(exc.name)):
                raise
    for ep in entry_points(group="cranejax.commands"):
        try:
            ep.load()(sub)
        except ModuleNotFoundError as exc:  # plug-in declared but not installed
            if not ep.value.split(":")[0].startswith(str(exc.name)):
                raise
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (UsageError, ConfigError) as exc:
        print(f"cranejax {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # run the package's copy so UsageError is one class
    from cranejax.cli import main as _main

    sys.exit(_main())
