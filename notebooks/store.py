"""Execute notebooks and store them with their outputs.

    python notebooks/store.py [NAME.ipynb ...]     # default: every notebook here

Runs each top to bottom in a fresh kernel at the small size the tests use
(``CRANEJAX_NB_SMALL=1``), figures written under a temporary folder, and
saves it in place with its outputs, so that a repository viewer shows them.
"""

from __future__ import annotations

import os
import pathlib
import sys
import tempfile
import time

import nbformat
from nbclient import NotebookClient

HERE = pathlib.Path(__file__).resolve().parent
MAX_WIDTH = 1000  # px: stored figures are scaled down to this width, so the notebooks stay small


def shrink_figures(nb) -> None:
    """Scale every stored PNG wider than ``MAX_WIDTH`` down to it (the files the
    notebook wrote keep their full resolution)."""
    import base64
    import io

    from PIL import Image

    for cell in nb.cells:
        for out in cell.get("outputs", []):
            data = out.get("data", {})
            if "image/png" not in data:
                continue
            img = Image.open(io.BytesIO(base64.b64decode(data["image/png"])))
            if img.width <= MAX_WIDTH:
                continue
            img = img.convert("RGB").resize((MAX_WIDTH, round(img.height * MAX_WIDTH / img.width)), Image.LANCZOS)
            buf = io.BytesIO()
            img.quantize(colors=128).save(buf, format="PNG", optimize=True)
            data["image/png"] = base64.b64encode(buf.getvalue()).decode()


def neutral_paths(nb, tmp: str) -> None:
    """Write this machine's paths in the stored text outputs as the reader's:
    the temporary output folder as ``$CRANEJAX_NB_OUT``, the repository as ``.``."""
    for cell in nb.cells:
        for out in cell.get("outputs", []):
            if out.get("output_type") == "stream":
                out["text"] = out["text"].replace(tmp, "$CRANEJAX_NB_OUT").replace(str(HERE.parent) + "/", "")


def store(path: pathlib.Path) -> float:
    """Execute ``path`` and save it with outputs; returns the seconds taken."""
    nb = nbformat.read(path, as_version=4)
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        os.environ.update(CRANEJAX_NB_SMALL="1", CRANEJAX_NB_OUT=tmp)
        NotebookClient(nb, timeout=1800, kernel_name="python3", store_widget_state=False,
                       resources={"metadata": {"path": str(HERE)}}).execute()
        neutral_paths(nb, tmp)
    for cell in nb.cells:
        cell.metadata.pop("execution", None)
    shrink_figures(nb)
    nbformat.write(nb, path)
    return time.perf_counter() - t0


def main(argv=None) -> int:
    names = (argv if argv is not None else sys.argv[1:]) or sorted(p.name for p in HERE.glob("*.ipynb"))
    for name in names:
        print(f"{name}: {store(HERE / pathlib.Path(name).name):.0f} s", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
