"""Recorded runs for a fit: read a CSV log and check it.

A log has ``trajectory.csv``'s column names (``cranejax simulate --out``
writes them): ``t``, the positions ``theta_s x l theta_1 theta_2`` (rad, m)
and the applied inputs ``tau_s F_x F_l`` (N·m, N), each held from its row
to the next (zero-order hold).  Other columns (velocities, ``m_hat``,
filter states) are allowed and ignored: velocities are not trusted.

Checks, each a one-line ``ConfigError`` naming the file and the row
(1-based line of the file, the header being line 1) or the column:
a missing column, a cell that is not a number, a NaN or infinite value,
``t`` not increasing, uneven sampling (a step more than 1e-6 relative off
the median), a log shorter than one window.
"""

from __future__ import annotations

import csv
import io
import os

import numpy as np

from ..common.config import ConfigError, _read_capped
from .synth import INPUT_COLUMNS, POSITION_COLUMNS

REQUIRED = ("t", *POSITION_COLUMNS, *INPUT_COLUMNS)
#: Relative tolerance of the sampling interval.
EVEN_TOL = 1e-6


def read_log(path, window: float | None = None, where: str = "") -> dict:
    """{"t": (T,), "q": (T, 5), "u": (T, 3), "path": path} of the CSV log
    ``path``; ``window`` (s): refuse a log shorter than one window.
    ``where`` prefixes messages (e.g. ``logs.fit[0]``)."""
    name = os.fspath(path)
    pre = f"{where}: " if where else ""
    if os.path.isdir(name):
        raise ConfigError(f"{pre}{name}: is a directory, not a CSV log")
    try:
        data = _read_capped(name, f"{pre}{name}", "a device, pipe or socket", "a CSV log")
    except OSError as exc:
        raise ConfigError(f"{pre}{name}: {exc.strerror}") from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{pre}{name}: not UTF-8 text (byte {exc.start})") from None
    rows = list(csv.reader(io.StringIO(text)))
    if not rows:
        raise ConfigError(f"{pre}{name}: empty file (expected a header row with columns {', '.join(REQUIRED)})")
    header = [h.strip() for h in rows[0]]
    missing = [c for c in REQUIRED if c not in header]
    if missing:
        raise ConfigError(f"{pre}{name}: column {missing[0]!r} missing (a log needs {', '.join(REQUIRED)}; "
                          f"the header has {', '.join(header) or 'nothing'})")
    cols = [header.index(c) for c in REQUIRED]
    table = np.empty((len(rows) - 1, len(REQUIRED)))
    for i, row in enumerate(rows[1:]):
        line = i + 2
        if len(row) < len(header):
            raise ConfigError(f"{pre}{name}: row {line}: {len(row)} cells, the header has {len(header)}")
        for j, c in enumerate(cols):
            try:
                v = float(row[c])
            except ValueError:
                raise ConfigError(f"{pre}{name}: row {line}, column {REQUIRED[j]!r}: not a number "
                                  f"({row[c]!r})") from None
            if not np.isfinite(v):
                raise ConfigError(f"{pre}{name}: row {line}, column {REQUIRED[j]!r}: {row[c].strip()} "
                                  "(NaN or infinite values are not allowed)")
            table[i, j] = v
    if len(table) < 3:
        raise ConfigError(f"{pre}{name}: {len(table)} data rows; a log needs at least 3")
    t = table[:, 0]
    dt = np.diff(t)
    bad = np.flatnonzero(dt <= 0)
    if bad.size:
        i = int(bad[0]) + 1
        raise ConfigError(f"{pre}{name}: row {i + 2}, column 't': t = {t[i]!r} does not increase "
                          f"(previous row {t[i - 1]!r})")
    step = float(np.median(dt))
    off = np.flatnonzero(np.abs(dt - step) > EVEN_TOL * step + 1e-12)
    if off.size:
        i = int(off[0]) + 1
        raise ConfigError(f"{pre}{name}: row {i + 2}, column 't': uneven sampling (step {dt[i - 1]:.9g} s, the log's "
                          f"is {step:.9g} s); a log must be sampled at one constant interval")
    if window is not None and t[-1] - t[0] < window * (1 - 1e-9):
        raise ConfigError(f"{pre}{name}: {t[-1] - t[0]:.6g} s long, shorter than one window ({window:g} s, "
                          "windows.length)")
    return {"t": t, "q": table[:, 1:6], "u": table[:, 6:9], "path": name, "step": step}
