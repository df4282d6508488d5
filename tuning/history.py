"""Reading a tuning run's ``history.jsonl``: one strict-JSON object per
iteration, appended as the run goes (``tuning.optimize.Tuner``), so a run
killed mid-write leaves at most a torn last line."""

from __future__ import annotations

import os

from cranejax.common import jsonio


def read_history(path) -> list[dict]:
    """The history lines of a run (skips a torn last line)."""
    out = []
    if not os.path.exists(path):
        return out
    with open(path) as fh:
        for line in fh:
            line = line.strip()
            if not line:
                continue
            try:
                out.append(jsonio.loads(line))
            except ValueError:  # json.JSONDecodeError included
                break
    return out
