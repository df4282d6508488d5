"""The one config kit: the error type for bad user input and the checks of config files.

``cranejax tune`` (``tuning.config``) and ``cranejax robustness``
(``cranejax.robustness``) describe their keys with the declarative field
specs below; they, the gains file loader (``cranejax.Gains.load``) and the
time settings (``cranejax.TimeSettings``) raise the one ``ConfigError``,
whose message is one line that starts with the dotted key, flag or file at
fault and states what is allowed, e.g. ``optimizer.learning_rate: must be >
0, got -1``.

A schema is a dict ``{key: (spec, default)}``; a spec is any callable
``spec(key, value) -> checked value`` that raises ``ConfigError``.  The specs
here: ``number`` (bounds, open ends, integer, finite / inf allowed),
``boolean``, ``choice``, ``string``, ``vector`` (n items or any non-empty
list), ``pair`` ([lo, hi] with lo <= hi), ``table`` (a nested schema) and
``either`` (the first spec that accepts).  ``section`` checks a table against
a schema (unknown keys are errors with a did-you-mean suggestion) and fills
the defaults; ``load_toml`` reads a file and turns a missing file, a
directory, non-UTF-8 bytes or invalid TOML into a one-line ``ConfigError``.

Why not pydantic (or attrs/cattrs, voluptuous): their messages are
multi-line reports keyed by tuple locations, their schemas are classes, and
they would be a new dependency for about 150 lines of checks; here each error
is the single line the command line prints (exit code 2), and a schema is
plain data next to the defaults it documents.
"""

from __future__ import annotations

import copy
import difflib
import json
import math
import os
import tomllib


class ConfigError(ValueError):
    """A bad user-supplied value (config key, CLI flag, file); the one-line
    message starts with the key, flag or file at fault."""


# ------------------------------------------------------------------ specs
def number(lo=None, hi=None, *, lo_open=False, hi_open=False, integer=False, allow_inf=False):
    """A number (bools refused) in [lo, hi] (ends open with ``lo_open`` /
    ``hi_open``; None = unbounded); ``integer``: whole numbers only, returned
    as int; ``allow_inf``: ±inf allowed (still bounded); NaN never."""

    def check(key, v):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or (integer and not isinstance(v, int)):
            raise ConfigError(f"{key}: must be {'an integer' if integer else 'a number'}, got {v!r}")
        if math.isnan(v) or (math.isinf(v) and not allow_inf):
            raise ConfigError(f"{key}: must be finite, got {v!r}")
        if lo is not None and (v < lo or (lo_open and v == lo)):
            raise ConfigError(f"{key}: must be {'>' if lo_open else '>='} {lo}, got {v!r}")
        if hi is not None and (v > hi or (hi_open and v == hi)):
            raise ConfigError(f"{key}: must be {'<' if hi_open else '<='} {hi}, got {v!r}")
        return int(v) if integer else float(v)

    return check


def boolean(key, v):
    """true or false."""
    if not isinstance(v, bool):
        raise ConfigError(f"{key}: must be true or false, got {v!r}")
    return v


def string(key, v):
    """Any string."""
    if not isinstance(v, str):
        raise ConfigError(f"{key}: must be a string, got {v!r}")
    return v


def choice(*options):
    """One of ``options`` (compared with ==; bools never match numbers)."""

    def check(key, v):
        if not any(v == o and isinstance(v, bool) == isinstance(o, bool) for o in options):
            raise ConfigError(f"{key}: must be one of {list(options)}, got {v!r}")
        return v

    return check


def vector(n=None, item=None):
    """A list of ``n`` items (any non-empty length when n is None), each
    checked by ``item`` (default: a finite number) under ``key[i]``."""
    item = item or number()

    def check(key, v):
        if not isinstance(v, list) or (n is None and not v) or (n is not None and len(v) != n):
            what = f"a list of {n} numbers" if n is not None else "a non-empty list"
            raise ConfigError(f"{key}: must be {what}, got {v!r}")
        return [item(f"{key}[{i}]", x) for i, x in enumerate(v)]

    return check


def pair(item=None):
    """[lo, hi] with lo <= hi, each checked by ``item`` (default: a finite number)."""
    two = vector(2, item)

    def check(key, v):
        lo, hi = two(key, v)
        if lo > hi:
            raise ConfigError(f"{key}: lower end {lo!r} exceeds upper end {hi!r}")
        return [lo, hi]

    return check


def either(*specs, what):
    """The value of the first spec that accepts; else ``key: must be WHAT``."""

    def check(key, v):
        for spec in specs:
            try:
                return spec(key, v)
            except ConfigError:
                pass
        raise ConfigError(f"{key}: must be {what}, got {v!r}")

    return check


def table(schema):
    """A nested table checked by ``section`` (defaults filled)."""
    return lambda key, v: section(key, v, schema)


def sections(raw, schemas: dict, extra=(), renamed: dict | None = None) -> dict:
    """Check a whole file: its top level holds the sections of ``schemas``
    ({section: schema}, each checked by ``section``, a missing one all
    defaults) and the ``extra`` sections that the caller parses itself;
    ``renamed``: {section: {old key: hint}}."""
    if not isinstance(raw, dict):
        raise ConfigError(f"config: must be a TOML table, got {raw!r}")
    check_keys("", raw, (*schemas, *extra), "section")
    return {name: section(name, raw.get(name, {}), schema, (renamed or {}).get(name))
            for name, schema in schemas.items()}


# ------------------------------------------------------------------ tables
def check_keys(prefix: str, got, allowed, what: str = "key", renamed: dict | None = None) -> None:
    """Raise for the first key of ``got`` not in ``allowed``: ``PREFIX.k:
    unknown key (did you mean 'x'?); allowed: ...``.  ``renamed`` maps old
    key names to a hint naming their replacement."""
    for k in got:
        if k in allowed:
            continue
        if renamed and k in renamed:
            raise ConfigError(f"{prefix}{k}: renamed; use {renamed[k]}")
        hint = difflib.get_close_matches(k, [str(a) for a in allowed], n=1)
        sug = f" (did you mean '{hint[0]}'?)" if hint else ""
        raise ConfigError(f"{prefix}{k}: unknown {what}{sug}; allowed: {', '.join(map(str, allowed))}")


#: The default of a key that must be given.
REQUIRED = object()


def section(key: str, raw, schema: dict, renamed: dict | None = None) -> dict:
    """Check the table ``raw`` (at dotted ``key``, "" for the top level)
    against ``schema`` = {name: (spec, default)}: unknown keys are errors,
    present keys are checked, missing ones take a copy of their default
    (a missing ``REQUIRED`` key is an error)."""
    if not isinstance(raw, dict):
        raise ConfigError(f"{key or 'config'}: must be a table{f' [{key}]' if key else ''}, got {raw!r}")
    prefix = f"{key}." if key else ""
    check_keys(prefix, raw, tuple(schema), "key" if key else "section", renamed)
    for name, (_, default) in schema.items():
        if default is REQUIRED and name not in raw:
            raise ConfigError(f"{prefix}{name}: missing (required)")
    return {name: spec(prefix + name, raw[name]) if name in raw else copy.deepcopy(default)
            for name, (spec, default) in schema.items()}


def named(prefix: str, fn, *args, **kwargs):
    """``fn(*args, **kwargs)`` with a ValueError re-raised as a ConfigError
    whose message starts with ``prefix`` (the key at fault)."""
    try:
        return fn(*args, **kwargs)
    except ConfigError:
        raise
    except ValueError as exc:
        raise ConfigError(f"{prefix}{exc}") from None


# ------------------------------------------------------------------ files
#: The largest config, plant or controller file read (bytes).  A config is a
#: few kB; the cap keeps a device such as /dev/zero, or a wrong path to a data
#: file, from being read into memory without end.
MAX_FILE_BYTES = 16 * 2**20


def _read_capped(path, where: str, not_regular: str, kind: str) -> bytes:
    """The bytes of ``path``, refusing anything but a regular file and a file
    over ``MAX_FILE_BYTES`` with a ``ConfigError`` starting ``WHERE:``
    (``not_regular`` and ``kind`` word the two messages); ``OSError`` when it
    cannot be opened."""
    if os.path.exists(path) and not os.path.isfile(path):
        raise ConfigError(f"{where}: not a regular file ({not_regular})")
    with open(path, "rb") as fh:
        data = fh.read(MAX_FILE_BYTES + 1)
    if len(data) > MAX_FILE_BYTES:
        raise ConfigError(f"{where}: larger than {MAX_FILE_BYTES // 2**20} MiB, not {kind}")
    return data


def read_text(path, flag: str = "--config") -> str:
    """The UTF-8 text of ``path``; a missing file, a directory, a device or
    pipe (anything but a regular file), a file over ``MAX_FILE_BYTES``,
    unreadable or non-UTF-8 bytes raise ``ConfigError`` starting with
    ``FLAG PATH:``."""
    where = f"{flag} {os.fspath(path)}"
    if os.path.isdir(path):
        raise ConfigError(f"{where}: is a directory, not a file")
    try:
        data = _read_capped(path, where, "a device, pipe or socket", "a config file")
    except OSError as exc:
        raise ConfigError(f"{where}: {exc.strerror}") from None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{where}: not UTF-8 text (byte {exc.start} is {data[exc.start]:#04x})") from None


def read_json(path, what: str = "controller file"):
    """The parsed JSON of the file at ``path`` (NaN and Infinity allowed, so
    that the caller's validation names the key).  An empty path, anything
    but a regular file, a file over ``MAX_FILE_BYTES`` or invalid JSON raise
    ``ConfigError`` naming the file (``what`` names it when the path is
    empty); a file that cannot be opened raises ``OSError``."""
    name = os.fspath(path)
    if not name:
        raise ConfigError(f"{what}: expected the path of a JSON file, got an empty string")
    data = _read_capped(name, name, "a device, pipe, socket or directory", "a JSON settings file")
    try:
        return json.loads(data)
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{name}: not valid JSON ({exc})") from None


def load_toml(path, flag: str = "--config") -> tuple[dict, str]:
    """(parsed table, text) of the TOML file ``path``; every failure is a
    one-line ``ConfigError`` starting with ``FLAG PATH:``."""
    text = read_text(path, flag)
    try:
        return tomllib.loads(text), text
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{flag} {os.fspath(path)}: not valid TOML ({exc})") from None
