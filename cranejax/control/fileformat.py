"""The controller-file format's outer shape: its ``format`` tag, its top-level
keys, how a file is read and told apart from an old flat gains file.

Kept apart from ``cranejax.control.files`` (which turns a file into a
controller and back, through the law registry of ``cranejax.control.build``)
so that ``build`` can recognise a controller file without importing
``files``: the two then import in one direction only."""

from __future__ import annotations

from ..common.config import read_json

#: The ``format`` value of the files ``cranejax.control.files`` writes and reads.
FORMAT = "cranejax.controller/1"
#: The top-level keys of a controller file.
TOP_KEYS = ("format", "law", "options", "params", "tuned_for")


def is_self_describing(data) -> bool:
    """True for a controller file's object (it has ``format``, ``law``,
    ``options`` or ``params``); False for an old flat gains object."""
    return isinstance(data, dict) and any(k in data for k in TOP_KEYS)


def read(path) -> dict:
    """The parsed JSON object of a controller (or old gains) file
    (``cranejax.common.config.read_json``: an empty path, a device or invalid
    JSON raise ``ConfigError`` naming the file; a file that cannot be opened
    raises ``OSError``)."""
    return read_json(path, "controller file")
