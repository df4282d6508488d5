"""Export a controller as code that needs nothing from this project.

``export(controller, out, name=..., period=..., u_max=..., tuned_for=...)``
writes into the folder ``out``:

- ``NAME.h``, ``NAME.c``: C99, no allocation, double or float (``cranejax.export.c99``);
- ``NAME.py``: pure Python, the standard library only (``cranejax.export.python``);
- ``NAME.md``: the one-page data sheet (``cranejax.export.sheet``).

All three are written from one ``Spec`` (``cranejax.export.spec``), where each
law is described once.  ``cranejax export --gains FILE --out DIR`` is the
command line (``cranejax.export.cli``).
"""

from __future__ import annotations

import re
from pathlib import Path

from ..common.config import ConfigError
from . import c99, python, sheet
from .spec import SPECS, Spec, spec_of

__all__ = ["export", "spec_of", "Spec", "SPECS", "check_name"]


def check_name(name: str) -> str:
    """``name`` if it is a C identifier (letters, digits, _; not starting with a digit), else ConfigError."""
    if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]{0,62}", name):
        raise ConfigError(f"--name: must be a C identifier (letters, digits and _, not starting with a digit), got {name!r}")
    return name


def export(controller, out, name: str | None = None, period: float = 5e-3, u_max=None, tuned_for=None) -> list:
    """Write the C, Python and sheet files of ``controller`` into ``out``
    (created if missing); returns their paths.  ``name`` defaults to
    ``crane_<law>``; ``period``: control period, s; ``u_max``: (3,) limits
    (default none); ``tuned_for``: the controller file's record (for the sheet)."""
    spec = spec_of(controller, period, u_max)
    name = check_name(name or f"crane_{spec.law}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    return c99.write(spec, name, out) + python.write(spec, name, out) + sheet.write(spec, name, out, tuned_for)
