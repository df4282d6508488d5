"""User-facing file output: the checks every command makes on an output
folder or file before writing, and the one atomic write.

The rules, shared by ``cranejax simulate``, ``robustness`` and ``tune``:

- An output path must not be empty, and nothing on it may be a file where a
  folder is needed: ``--out`` names a folder (created with its parents), so
  ``--out FILE`` or ``--out FILE/sub`` is refused, and so is a folder that
  cannot be created (no permission, read-only or virtual file system).
- An output *file* (``--export-scenarios``) is never overwritten: an existing
  file or folder of that name is refused, and so is a missing parent folder.
- Which existing files a command may replace inside its ``--out`` folder is
  the command's contract (``simulate`` overwrites its own outputs; ``tune``
  and ``robustness`` refuse a folder holding any of theirs without
  ``--resume``): :func:`existing` lists the names that are there.

Every refusal raises :class:`PathError` (a ``ValueError``) whose one-line
message starts with the user's flag and path, e.g.
``--out results.csv: is a file, not a folder``.
"""

from __future__ import annotations

import fnmatch
import os
import tempfile


class PathError(ValueError):
    """A user-supplied output path that cannot be used (names the flag)."""


def _nearest_existing(path: str) -> str:
    """``path`` or its closest ancestor that exists (lexically: '.' at worst)."""
    p = os.path.abspath(path)
    while not os.path.lexists(p):
        p = os.path.dirname(p)
    return p


def _check_path(path, flag: str, what: str) -> str:
    if path is None or not str(path).strip():
        raise PathError(f"{flag}: empty path; give {what} name")
    path = os.fspath(path)
    if "\0" in path:
        raise PathError(f"{flag} {path!r}: a path cannot contain a NUL byte")
    return path


def check_out_dir(path, flag: str = "--out") -> str:
    """Check, without creating anything, that ``path`` can be (or is) an
    output folder.  Returns ``path``; raises :class:`PathError`."""
    path = _check_path(path, flag, "a folder")
    if os.path.lexists(path) and not os.path.isdir(path):
        raise PathError(f"{flag} {path}: is a file, not a folder")
    anc = _nearest_existing(path)
    if not os.path.isdir(anc):
        raise PathError(f"{flag} {path}: {anc} is a file, not a folder")
    if not os.access(anc, os.W_OK | os.X_OK):
        raise PathError(f"{flag} {path}: {anc} is not writable")
    return path


def make_out_dir(path, flag: str = "--out") -> str:
    """:func:`check_out_dir`, then create the folder (and its parents).
    Returns ``path``; raises :class:`PathError` if it cannot be created."""
    path = check_out_dir(path, flag)
    try:
        os.makedirs(path, exist_ok=True)
    except OSError as exc:
        raise PathError(f"{flag} {path}: cannot create the folder ({exc.strerror})") from None
    if not os.access(path, os.W_OK | os.X_OK):
        raise PathError(f"{flag} {path}: the folder is not writable")
    return path


def existing(folder, patterns) -> list[str]:
    """Sorted names in ``folder`` matching any of the glob ``patterns``
    (``[]`` when the folder does not exist)."""
    if not os.path.isdir(folder):
        return []
    return sorted(n for n in os.listdir(folder) if any(fnmatch.fnmatchcase(n, p) for p in patterns))


def check_new_file(path, flag: str) -> str:
    """Check that ``path`` can be written as a new file: not empty, nothing
    there yet (never overwritten), its parent an existing writable folder.
    Returns ``path``; raises :class:`PathError`."""
    path = _check_path(path, flag, "a file")
    if os.path.isdir(path):
        raise PathError(f"{flag} {path}: is a folder; give a file name")
    if os.path.lexists(path):
        raise PathError(f"{flag} {path}: file exists; it is never overwritten, choose a new name or delete it")
    parent = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(parent):
        what = "is a file, not a folder" if os.path.lexists(parent) else "does not exist"
        raise PathError(f"{flag} {path}: the folder {parent} {what}")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise PathError(f"{flag} {path}: the folder {parent} is not writable")
    return path


def atomic_write_bytes(path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically: a temporary file in the same
    folder, fsync, then a rename over ``path``, so a reader (or a run killed
    at any moment) sees the old content or the new, never a torn file.
    The file takes the user's umask like any newly created file (0644 under
    umask 022), not the temporary file's private 0600."""
    d = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(dir=d, prefix=".tmp-", suffix=os.path.basename(path))
    try:
        os.fchmod(fd, 0o666 & ~current_umask())
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def current_umask() -> int:
    """The process's umask (read without changing it where ``/proc`` tells;
    else set and restored at once)."""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except OSError:
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def write_table(path, columns, table) -> None:
    """Write a header ``columns`` and the rows of the 2-D float array
    ``table`` as CSV, 17 significant digits (floats round-trip), atomically
    (``atomic_write_bytes``)."""
    import csv
    import io

    import numpy as np

    buf = io.StringIO(newline="")
    csv.writer(buf).writerow(columns)  # the header through csv (quoting); the numbers never need it
    table = np.asarray(table, float)
    row = ",".join(["%.17g"] * table.shape[1]) + "\r\n"  # csv's own line end; one %-format per row is 2x faster
    buf.write("".join([row % tuple(r) for r in table.tolist()]))
    atomic_write_bytes(path, buf.getvalue().encode())
