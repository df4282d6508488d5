"""Robustness figures (heat maps, CDFs, envelopes) and the run animation."""

from __future__ import annotations

import math

import numpy as np
import pytest

import cranejax as cj
from cranejax import robustness as rb


def test_heatmap_table_cells_and_binning():
    x = np.array([0.5, 0.5, 1.0, 1.0, 1.0])
    y = np.array([0.0, 10.0, 0.0, 0.0, 10.0])
    v = np.array([1.0, 2.0, 3.0, 5.0, np.inf])
    xl, yl, t = rb.heatmap_table(x, y, v, "mean")
    assert xl == ["0.5", "1"] and yl == ["0", "10"]
    assert t.tolist() == [[1.0, 4.0], [2.0, math.inf]]
    # many distinct values are binned
    rng = np.random.default_rng(0)
    xl, yl, t = rb.heatmap_table(rng.uniform(0, 1, 200), rng.uniform(0, 1, 200), np.ones(200), "median", bins=4)
    assert len(xl) == 4 and len(yl) == 4 and np.all(t == 1.0)


def test_figures_write_pngs(tmp_path):
    rng = np.random.default_rng(1)
    n = 30
    res = {}
    for name in ("a", "b"):
        m = {k: rng.uniform(0, 2, n) for k in rb.METRICS}
        m["failed"] = (rng.uniform(size=n) < 0.2).astype(float)
        m["settling_time_l_s"][:5] = np.inf
        m["success"] = (rng.uniform(size=n) < 0.5).astype(float)
        res[name] = m
    t = np.linspace(0, 2, 41)
    rb.plot_swing_envelopes(t, {k: rng.uniform(0, 5, (n, 41)) for k in res}, tmp_path / "env.png",
                            failed={k: r["failed"] > 0 for k, r in res.items()})
    rb.plot_cdfs(res, ["peak_swing_deg", "settling_time_l_s", "final_error_x_m"], tmp_path / "cdf.png")
    x, y = rng.choice([0.5, 1.0, 1.5], n), rng.uniform(-10, 10, n)
    rb.plot_heatmap(x, y, res, tmp_path / "hm.png", x_name="m_c", y_name="start_theta1_deg", metric="success")
    rb.plot_heatmap(x, y, res, tmp_path / "hm2.png", x_name="m_c", y_name="start_theta1_deg",
                    metric="settling_time_l_s", statistic="max")
    for f in ("env.png", "cdf.png", "hm.png", "hm2.png"):
        data = (tmp_path / f).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000


@pytest.mark.slow
def test_animation_writes_a_gif(tmp_path):
    from PIL import Image

    from cranejax.animation import animate, cargo_positions

    c, sc, _ = cj.experiments.get("3a", "lqr")
    tr = cj.simulate(c, sc, duration=0.5)
    path = animate(tr, tmp_path / "run.gif", fps=10, title="test", dpi=40)
    with Image.open(path) as im:
        assert im.n_frames == 6
    # the cargo positions agree with the library's kinematics
    q = np.asarray(tr.q)
    np.testing.assert_allclose(cargo_positions(q)[3], np.asarray(cj.cargo_position(q[3])), rtol=1e-5, atol=1e-6)
    batch = cj.simulate(c, cj.stack_scenarios([sc, sc]), duration=0.2)
    with pytest.raises(ValueError, match="index"):
        animate(batch, tmp_path / "b.gif")
    with pytest.raises(ValueError, match=".gif"):
        animate(tr, tmp_path / "run.avi")
