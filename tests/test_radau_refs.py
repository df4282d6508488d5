"""The committed Radau references (``tests/data/radau_refs.npz``) are what Radau gives today:
``radau_refs.compute`` solves every one again (most of a minute) and must match the file."""

from __future__ import annotations

import numpy as np
import pytest
import radau_refs


@pytest.mark.slow
def test_committed_radau_references_regenerate():
    committed, fresh = radau_refs.load(), radau_refs.compute()
    assert set(committed) == set(fresh) == {"closed_loop/damped-0.8kg", "closed_loop/paper-1kg",
                                                 "closed_loop/damped-0.8kg-kicked", "open_loop"}
    for name, ref in fresh.items():
        assert committed[name].shape == ref.shape, name
        np.testing.assert_allclose(committed[name], ref, rtol=1e-9, atol=1e-12, err_msg=name)
