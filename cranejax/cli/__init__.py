"""The ``cranejax`` command line: ``simulate``, ``robustness`` and plug-ins.

Subcommands are registered by modules exposing ``add_parser(subparsers)``,
which adds a parser whose ``func(args) -> int`` runs the command.  Built-in:
``simulate`` (``cranejax.cli.simulate``), ``export`` (``cranejax.export.cli``), ``robustness``
(``cranejax.robustness``) and ``plot`` (``cranejax.cli.plot``).  Other packages add commands through the
``cranejax.commands`` entry-point group (the ``tuning`` package adds
``tune`` this way), so the simulator never imports them.

Errors (the one guard, :func:`main`): a bad argument or input gives one
line on stderr, ``cranejax COMMAND: error: ...`` naming the flag or key, and
exit code 2.  What counts as the user's error and not a bug:

- ``UsageError`` (raised by the commands after parsing);
- a ``ValueError`` subclass defined by ``cranejax`` or by the package of the
  running command (``ConfigError``, ``StudyError``, ``PathError``; tune's
  ``RunDirError``): the project's "your input is wrong", with a message that
  names the flag or key;
- ``UnicodeDecodeError``: the commands decode only the user's files, so this
  is a config or data file that is not UTF-8 text;
- ``OSError`` (a file that cannot be read or written, a full disk, a closed
  pipe) and running out of memory (``MemoryError`` or XLA's
  ``RESOURCE_EXHAUSTED``).

Ctrl-C (``KeyboardInterrupt``) prints one line, with the command that
continues the run when the command registered a ``resume_hint(args)`` and
there is something to resume, and exits with 130 (128 + SIGINT, the shell's
convention).  Anything else (a plain ``ValueError``, ``json.JSONDecodeError`` of a file
the project wrote, ``TypeError``, ``KeyError`` ...) is a bug and keeps its
traceback: code reading a user's file must say which file and flag.
"""

from __future__ import annotations

import argparse
import gc
import importlib
import re
import sys
from importlib.metadata import entry_points

BUILTIN = ("cranejax.cli.simulate", "cranejax.robustness.cli", "cranejax.export.cli", "cranejax.cli.plot",
           "cranejax.fit.cli")


CACHE_HELP = ("compiled programs are cached in $XDG_CACHE_HOME/cranejax (else ~/.cache/cranejax), so that a second "
              "run starts fast: CRANEJAX_CACHE_DIR moves it, CRANEJAX_CACHE=0 turns it off, CRANEJAX_CACHE_MAX_MB "
              "caps it (default 2048); see docs/startup.md")


class UsageError(Exception):
    """A bad argument value found after parsing; reported with exit code 2."""


#: A negative number in any notation (``-1``, ``-.5``, ``-1e-2``, ``-6E-6``,
#: ``-inf``): an argument value, never an option.  argparse's own pattern
#: knows only ``-1`` and ``-0.5``, so ``--start -1e-2 0 0.3 0 0`` read
#: ``-1e-2`` as an unknown option.  No cranejax option starts with a digit.
NEGATIVE_NUMBER = re.compile(r"^-(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?$|^-(inf|infinity|nan)$", re.IGNORECASE)


class _Parser(argparse.ArgumentParser):
    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = NEGATIVE_NUMBER  # read by argparse's option parsing

    def error(self, message):  # one line, exit code 2
        self.exit(2, f"{self.prog}: error: {message}\n")


def version() -> str:
    """The installed cranejax version (package metadata: no JAX import)."""
    from importlib.metadata import PackageNotFoundError
    from importlib.metadata import version as _version

    try:
        return _version("cranejax")
    except PackageNotFoundError:  # run from a source tree that is not installed
        return "unknown (not installed)"


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="cranejax",
        description="Simulate, tune and stress-test the adaptive output-feedback tower-crane controller "
        "of Wu, Sun, Chen and Fang (and its LQR baseline).",
        epilog=CACHE_HELP,
    )
    parser.add_argument("--version", action="version", version=f"cranejax {version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    for name in BUILTIN:
        try:
            importlib.import_module(name).add_parser(sub)
        except ModuleNotFoundError as exc:
            if not name.startswith(str(exc.name)):
                raise
    for add_parser in plugins("cranejax.commands"):
        add_parser(sub)
    return parser


def plugins(group: str) -> list:
    """The objects that the installed packages register in the entry-point
    ``group`` (``cranejax.commands``: ``add_parser(subparsers)``;
    ``cranejax.plotters``: ``redraw(folder, out)``), loaded; a plug-in
    declared but not installed is skipped."""
    out = []
    for ep in entry_points(group=group):
        try:
            out.append(ep.load())
        except ModuleNotFoundError as exc:  # declared but not installed
            if not ep.value.split(":")[0].startswith(str(exc.name)):
                raise
    return out


def user_error(exc: BaseException, packages=("cranejax",)) -> str | None:
    """The one-line message for an exception that is the user's error (see
    the module docstring; ``packages``: whose ``ValueError`` subclasses count),
    or None for a bug (re-raised with its traceback)."""
    ours = isinstance(exc, ValueError) and type(exc).__module__.split(".")[0] in packages
    if isinstance(exc, UsageError) or ours:
        msg = str(exc)
    elif isinstance(exc, UnicodeDecodeError):
        msg = f"a file is not UTF-8 text ({exc})"
    elif isinstance(exc, OSError):
        msg = f"{exc.filename}: {exc.strerror}" if exc.filename is not None and exc.strerror else str(exc)
    elif isinstance(exc, MemoryError) or (isinstance(exc, RuntimeError) and "RESOURCE_EXHAUSTED" in str(exc)):
        what = str(exc) if isinstance(exc, MemoryError) and str(exc) else "the device allocator gave up"
        msg = f"out of memory ({what}); make the run smaller (fewer scenarios, a smaller batch, a shorter duration)"
    else:
        return None
    return " ".join(part.strip() for part in msg.splitlines() if part.strip()) or type(exc).__name__  # one line


def main(argv=None) -> int:
    """Run ``cranejax ARGV...``; returns the exit code (0, 2 for the user's
    errors, 130 for Ctrl-C).  argparse errors and ``--help`` raise
    ``SystemExit`` (code 2 and 0)."""
    args = None
    if list(sys.argv[1:] if argv is None else argv) == ["--version"]:  # before the commands are imported
        print(f"cranejax {version()}")
        return 0
    collecting = gc.isenabled() and "jax" not in sys.modules  # a fresh process: JAX is about to be imported
    try:
        if collecting:
            gc.disable()  # while the start-up imports (JAX's) make objects that all live to the end
        args = build_parser().parse_args(argv)
        args.argv = list(sys.argv[1:] if argv is None else argv)  # the command line, for the run's records
        _start_cache()
        if hasattr(args, "devices"):  # the command runs bigger (cranejax.cli.scale): set up before JAX starts
            from . import scale

            scale.setup(args)
        _collect_again(collecting)
        return int(args.func(args) or 0)
    except KeyboardInterrupt:  # also while starting up (args still None)
        hint = getattr(args, "resume_hint", None)
        hint = hint(args) if hint else None
        print(f"\n{_prog(args)}: interrupted" + (f"; continue with: {hint}" if hint else ""), file=sys.stderr)
        return 130
    except Exception as exc:  # noqa: BLE001 - sorted by user_error; bugs are re-raised
        _leave_if_a_process_was_lost(args, exc)
        msg = user_error(exc, ("cranejax",) + ((args.func.__module__.split(".")[0],) if args else ()))
        if msg is None:
            raise
        print(f"{_prog(args)}: error: {msg}", file=sys.stderr)
        return 2
    finally:
        _collect_again(collecting)  # also after --help, an argparse error or a failure before the command


def _leave_if_a_process_was_lost(args, exc) -> None:
    """A multi-process run whose collective failed because another process
    died: one line naming the lost process and the command that resumes
    (what every finished iteration or batch wrote is kept), then exit with
    ``devices.LOST_PROCESS`` at once (``devices.leave_now``)."""
    from ..common import devices

    lost = devices.lost_process(exc)
    if lost is None:
        return
    hint = getattr(args, "resume_hint", None)
    hint = hint(args) if hint else None
    print(f"{_prog(args)}: error: {lost} stopped during the run (its connection closed); what was finished is "
          "saved" + (f"; start every process again with: {hint}" if hint else ""), file=sys.stderr)
    devices.leave_now(devices.LOST_PROCESS)


def _collect_again(collecting: bool) -> None:
    """The cyclic garbage collector back on after the start-up of a fresh
    process (``collecting``: it was on, and ``main`` turned it off): the
    objects made so far (most of them JAX's import) are frozen out of its
    collections (``gc.freeze``).  Collecting while JAX imports (a pass over
    every object made so far, again and again) was 0.1-0.15 s of CPU of a
    warm ``cranejax simulate`` of about 1.2 s."""
    if collecting and not gc.isenabled():
        gc.freeze()
        gc.enable()


def _start_cache() -> None:
    """The persistent compilation cache (``cranejax.common.cache.start``), set up before JAX starts."""
    from ..common import cache

    try:
        cache.start("cranejax")
    except ValueError as exc:
        raise UsageError(str(exc)) from None


def _prog(args) -> str:
    return f"cranejax {args.command}" if args is not None else "cranejax"


if __name__ == "__main__":  # run the package's copy so UsageError is one class
    from cranejax.cli import main as _main

    sys.exit(_main())
