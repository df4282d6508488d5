"""The fit's worked-example notebook runs top to bottom at the small size
(``tests/test_notebooks.py`` checks that it is stored executed and introduced)."""

from __future__ import annotations

import pytest
from test_notebooks import NOTEBOOKS, OWN_FILE, execute_notebook


@pytest.mark.slow
@pytest.mark.parametrize("path", [p for p in NOTEBOOKS if p.stem in OWN_FILE], ids=lambda p: p.stem)
def test_notebook_executes(path, tmp_path, monkeypatch):
    execute_notebook(path, tmp_path, monkeypatch)
