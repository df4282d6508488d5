"""The notebooks in notebooks/ are stored with their outputs (every code cell
run once, in order, without an error: ``python notebooks/store.py``), open with
a markdown cell saying what they show and how long they take, and run top to
bottom (at a small size: CRANEJAX_NB_SMALL=1) without an error.  The
interactive one drives a jitted rollout from its sliders."""

from __future__ import annotations

import pathlib
import sys

import nbformat
import pytest

ROOT = pathlib.Path(__file__).resolve().parent.parent
NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))
INTERACTIVE = ROOT / "notebooks" / "d_interactive.ipynb"


def test_there_are_five_notebooks():
    assert [p.name[:2] for p in NOTEBOOKS] == ["a_", "b_", "c_", "d_", "e_"], [p.name for p in NOTEBOOKS]


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_is_stored_executed_and_introduced(path):
    nb = nbformat.read(path, as_version=4)
    nbformat.validate(nb)
    first = nb.cells[0]
    assert first.cell_type == "markdown" and first.source.startswith("# ")
    assert "Runtime" in first.source or "runtime" in first.source
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert [c.execution_count for c in code] == list(range(1, len(code) + 1)), "store it executed, top to bottom"
    assert not [o for c in code for o in c.outputs if o.output_type == "error"], "a cell failed when it was stored"
    assert sum(len(c.outputs) for c in code) >= len(code) // 2, "outputs stored"
    assert any("image/png" in o.get("data", {}) for c in code for o in c.outputs), "a figure is stored"


def test_interactive_notebook_has_the_sliders():
    src = "\n".join(c.source for c in nbformat.read(INTERACTIVE, as_version=4).cells if c.cell_type == "code")
    for name in ("kp_theta_s", "kp_x", "kp_l", "phi_theta_s", "phi_x", "phi_l", "m_c", "k_swing"):
        assert f'{name}=slider("{name}"' in src, name
    assert "@jax.jit" in src and "W.FloatSlider" in src and "observe(on_change" in src


@pytest.mark.slow
def test_interactive_callback_redraws_without_a_browser():
    """The sliders' callback (the notebook's cells tagged "app") re-simulates
    and re-draws: new lines, a new PNG, a failure caught in the title."""
    sys.path.insert(0, str(ROOT))
    from benchmarks.interactive_redraw import app_namespace

    ns = app_namespace(INTERACTIVE)
    before, png = ns["l2"].get_ydata().copy(), ns["last_png"]
    assert ns["redraw"](k_swing=60.0) > 0
    after = ns["l2"].get_ydata()
    assert ns["last_png"] != png and ns["last_png"].startswith(b"\x89PNG")
    late = slice(len(after) * 3 // 4, None)
    assert abs(after[late]).max() < 0.5 < abs(before[late]).max(), "the swing term damps the swing in the plot"
    ns["redraw"](phi_theta_s=0.1, phi_x=0.1, phi_l=0.1, kp_l=1500.0, k_swing=0.0)  # the paper's light damping
    assert "kg" in ns["status"].get_text()


def execute_notebook(path, tmp_path, monkeypatch):
    """Run ``path`` top to bottom at the small size in a fresh kernel; it must
    write under CRANEJAX_NB_OUT and nothing into notebooks/."""
    from nbclient import NotebookClient

    monkeypatch.setenv("CRANEJAX_NB_SMALL", "1")
    monkeypatch.setenv("CRANEJAX_NB_OUT", str(tmp_path))
    monkeypatch.setenv("JAX_PLATFORMS", "cpu")
    before = sorted(p.name for p in path.parent.iterdir())
    nb = nbformat.read(path, as_version=4)
    client = NotebookClient(nb, timeout=900, kernel_name="python3",
                            resources={"metadata": {"path": str(path.parent)}})
    client.execute()  # raises CellExecutionError naming the failing cell
    assert any(p.is_file() for p in tmp_path.rglob("*")), "the notebook wrote nothing under CRANEJAX_NB_OUT"
    assert sorted(p.name for p in path.parent.iterdir()) == before, "the notebook wrote into notebooks/"


#: executed by tests/test_notebook_fit.py: a file of its own, so that the two
#: test workers (``--dist loadfile``) can run it beside the others
OWN_FILE = {"e_fit_your_crane"}


@pytest.mark.slow
@pytest.mark.parametrize("path", [p for p in NOTEBOOKS if p.stem not in OWN_FILE], ids=lambda p: p.stem)
def test_notebook_executes(path, tmp_path, monkeypatch):
    execute_notebook(path, tmp_path, monkeypatch)
