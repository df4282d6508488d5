"""Every figure the project writes: no legend over data (``cranejax.figcheck``),
failed runs drawn up to the failure with a labelled marker, best-so-far
curves monotone, readable labels; ``cranejax plot`` redraws saved outputs.

``saved`` spies on ``matplotlib.figure.Figure.savefig`` (pyplot and
object-oriented figures, animation frames too), so a figure is checked as it
is written by the real code: ``cranejax simulate``, ``cranejax robustness``,
``cranejax plot``, the tuning report and evaluation figures, and the
generators of the committed ``docs/tuning/*.png`` figures that can be redrawn
from their committed JSON.
"""

from __future__ import annotations

import json
import os
import types

import matplotlib

matplotlib.use("Agg")
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from cranejax.cli import main  # noqa: E402
from cranejax.figcheck import legend_overlaps  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _texts(fig) -> list:
    out = [t.get_text() for leg in fig.legends for t in leg.get_texts()]
    for ax in fig.axes:
        if ax.get_legend() is not None:
            out += [t.get_text() for t in ax.get_legend().get_texts()]
        out += [ax.get_xlabel(), ax.get_ylabel(), ax.get_title()]
    return out + ([fig._suptitle.get_text()] if fig._suptitle is not None else [])


@pytest.fixture
def saved(monkeypatch):
    """Records of every figure saved while the test runs: path, the legend
    overlaps found, the figure's texts and its lines' data."""
    records = []
    orig = Figure.savefig

    def spy(self, fname, *args, **kwargs):
        lines = [(ln.get_label(), np.asarray(ln.get_xdata(), float), np.asarray(ln.get_ydata(), float),
                  ln.get_marker()) for ax in self.axes if getattr(ax, "name", "") != "3d" for ln in ax.get_lines()]
        records.append({"path": str(fname), "overlaps": legend_overlaps(self), "texts": _texts(self), "lines": lines})
        return orig(self, fname, *args, **kwargs)

    monkeypatch.setattr(Figure, "savefig", spy)
    return records


def _no_overlaps(records, at_least=1):
    assert len(records) >= at_least, [r["path"] for r in records]
    bad = {r["path"]: r["overlaps"] for r in records if r["overlaps"]}
    assert not bad, bad


def _readable(records):
    """No raw config keys or a bare l / Fl as a label (they read as I / FI)."""
    for r in records:
        for text in r["texts"]:
            for raw in ("start_theta1_deg", "full_noclip", "_deg (", "(deg) (deg)"):
                assert raw not in text, (r["path"], text)
            words = text.replace("(", " ").replace(")", " ").replace(",", " ").split()
            assert "l" not in words and "Fl" not in words, (r["path"], text)


# ------------------------------------------------------------ the check itself
def test_figcheck_finds_a_legend_over_data():
    import matplotlib.pyplot as plt

    t = np.linspace(0, 1, 200)
    fig, ax = plt.subplots()
    ax.plot(t, t, label="a")
    ax.legend(loc="center")
    assert legend_overlaps(fig) and "line 'a'" in legend_overlaps(fig)[0]
    fig, ax = plt.subplots()
    ax.plot(t, t, label="a")
    ax.legend(loc="upper left")  # the diagonal stays clear of the top-left corner
    assert legend_overlaps(fig) == []
    fig, ax = plt.subplots()
    ax.fill_between(t, 0, 1, label="band")  # a filled area under the legend counts, not only points
    ax.axhline(0.5, label="h")
    ax.legend(loc="upper left")
    assert any("area" in p for p in legend_overlaps(fig))
    fig, ax = plt.subplots()
    ax.plot([0, 1], [0.5, 0.5], label="two points")  # a long segment through the box, no vertex inside
    ax.legend(loc="center")
    assert legend_overlaps(fig)
    plt.close("all")


# ------------------------------------------------------------ simulate and plot
@pytest.fixture(scope="module")
def sim_dir(tmp_path_factory):
    """Exp. 1, 3 s, both laws, saturated inputs: the paper's gains fail at
    2.55 s (swing to 90°), the LQR does not."""
    out = tmp_path_factory.mktemp("figsim")
    assert main(["simulate", "--controller", "both", "--duration", "3", "--u-max", "40", "60", "300",
                 "--mass", "1.25", "--out", str(out)]) == 0
    return out


@pytest.mark.slow
def test_simulate_figures(sim_dir, saved):
    saved.clear()
    assert main(["plot", str(sim_dir), "--out", str(sim_dir / "redrawn")]) == 0
    _no_overlaps(saved, at_least=2)
    _readable(saved)
    ts = next(r for r in saved if r["path"].endswith("time_series.png"))
    legend = " ".join(ts["texts"])
    tf = json.loads((sim_dir / "metrics.json").read_text())["proposed"]["flags"]["fail_time_s"]
    assert 1.0 < tf < 3.0
    assert f"proposed: failed at {tf:.2f} s (swing angle reached ±90°)" in legend
    assert "actuator limit" in legend and "$m_c$ = 1.25 kg" in legend  # the run's own mass, not the preset's
    # the failed run is drawn up to its failure, then a marker (on each of the 9 panels); the LQR to the end
    drawn = {}
    for lab, x, _, mk in ts["lines"]:
        if lab in ("proposed", "lqr") or lab.startswith("_child"):
            drawn.setdefault(lab, []).append(x)
    fail = [x for _, x, _, mk in ts["lines"] if mk == "X"]
    assert len(fail) == 9 and all(tf - 0.011 < x[0] < tf for x in fail)
    ends = sorted({round(float(max(x)), 3) for xs in drawn.values() for x in xs if len(x) > 2})
    assert ends[0] < tf and ends[-1] >= 2.99  # the failed run stops before its failure, the LQR runs to the end
    top = next(r for r in saved if r["path"].endswith("cargo_path_3d.png"))
    assert "top view (seen from above)" in top["texts"] and "start" in " ".join(top["texts"])


def test_simulate_writes_its_figures_checked(tmp_path, saved):
    assert main(["simulate", "--controller", "lqr", "--duration", "0.5", "--experiment", "3a",
                 "--out", str(tmp_path / "o")]) == 0
    _no_overlaps(saved, at_least=2)
    _readable(saved)
    assert any("$\\theta_1(0)$ = 11.2°" in t for r in saved for t in r["texts"])  # the LQR's own start


# ------------------------------------------------------------ robustness
STUDY = """[study]
name = "figs"
seed = 3
samples_per_cell = 2
[simulation]
duration = 3.0
[controllers]
paper = { type = "proposed" }
[factors]
m_c = { grid = [0.8, 1.6] }
start_theta1_deg = { grid = [0.0, 8.0] }
"""


@pytest.mark.slow
def test_robustness_figures_and_redraw(tmp_path, saved):
    cfg = tmp_path / "s.toml"
    cfg.write_text(STUDY)
    out = tmp_path / "study"
    assert main(["robustness", "--config", str(cfg), "--out", str(out), "--quiet"]) == 0
    n = len(saved)
    assert n >= 3
    assert main(["plot", str(out), "--out", str(tmp_path / "again")]) == 0
    assert len(saved) == 2 * n
    _no_overlaps(saved)
    _readable(saved)
    env = next(r for r in saved if r["path"].endswith("swing_envelope.png"))
    assert any("failed run" in t for t in env["texts"])  # the paper's gains fail within 3 s
    assert any(mk == "X" for _, _, _, mk in env["lines"])


# ------------------------------------------------------------ tuning figures
def _fake_batch(n=6, T=1201, seed=0):
    """A batch of trajectories shaped like cranejax.simulate's, 12 s, 2 failed."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 12, T)
    decay = np.exp(-t / rng.uniform(1, 6, (n, 1)))
    q = np.zeros((n, T, 5))
    q[:, :, 0] = 0.78 * (1 - decay)
    q[:, :, 1] = 0.5 * (1 - decay)
    q[:, :, 2] = 0.3 + 0.2 * (1 - decay)
    q[:, :, 3] = 0.1 * np.cos(3 * t) * decay
    q[:, :, 4] = 0.08 * np.cos(2 * t) * decay
    fail_time = np.full(n, np.inf)
    fail_time[:2] = [3.0, 7.5]
    for i in range(2):
        k = np.searchsorted(t, fail_time[i])
        q[i, k:] = q[i, k - 1]
    tr = types.SimpleNamespace(t=t, q=q, target=np.tile([0.78, 0.5, 0.5], (n, 1)), m_hat=1 + 0 * q[:, :, 0],
                               u=np.zeros((n, T, 3)), failed=np.isfinite(fail_time), fail_time=fail_time)
    m_c = np.linspace(1.0, 1.5, n)
    m_c[:2] = [0.5, 2.0]  # the failed runs are the lightest and the heaviest: the figures that pick one show it
    scen = types.SimpleNamespace(plant=types.SimpleNamespace(m_c=m_c), q0=q[:, 0])
    return tr, scen


def test_tuning_report_and_evaluation_figures(tmp_path, saved):
    from tuning import figures as report  # the figures of tuning.report and tuning.evaluate

    a, scen = _fake_batch(seed=0)
    b, _ = _fake_batch(seed=1)
    trajs = {"paper gains": a, "tuned": b}
    report.heldout_timeseries_figure(trajs, scen, tmp_path / "ts.png")
    report.residual_vs_mass_figure(trajs, scen, tmp_path / "mass.png")
    report.swing_envelope_figure(trajs, tmp_path / "env.png")
    report.light_heavy_figure(trajs, scen, tmp_path / "lh.png")
    hist = tmp_path / "history.jsonl"
    hist.write_text("".join(json.dumps({"iteration": i, "cost": 10.0 / (i + 1), "stage": i // 5}) + "\n"
                            for i in range(12)))
    report.training_curves_figure({"run": str(hist)}, tmp_path / "train.png")
    _no_overlaps(saved, at_least=5)
    _readable(saved)
    for r in saved[:1] + saved[2:4]:  # failed runs end in a marker named in the legend
        assert any(mk == "X" for _, _, _, mk in r["lines"]), r["path"]
        assert any("fail" in t for t in r["texts"]), r["path"]


def test_committed_docs_figure_generators(tmp_path, saved):
    """The generators of docs/tuning/tuning_vs_cma_scheduled.png and
    horizon_study.png, redrawn from their committed JSON: no legend over
    data, readable labels, best-so-far curves never rise."""
    from benchmarks.tuning_vs_cma import plot as cma_plot
    from cranejax.common import jsonio
    from studies.horizon_study import plot as horizon_plot

    for name in ("tuning_vs_cma_scheduled", "tuning_vs_cma"):  # the scheduled law's 155 parameters, the paper's 17
        cma_plot(jsonio.load(os.path.join(ROOT, "docs", "tuning", f"{name}.json")), tmp_path / f"{name}.png")
    horizon_plot(jsonio.load(os.path.join(ROOT, "docs", "tuning", "horizon_study.json")), tmp_path / "h.png")
    _no_overlaps(saved, at_least=3)
    _readable(saved)
    for cma in saved[:2]:
        for label, _, y, _ in cma["lines"]:
            y = y[np.isfinite(y)]
            assert y.size > 2 and np.all(np.diff(y) <= 0), label


def test_benchmark_throughput_figure(tmp_path, saved):
    from benchmarks.plot import throughput

    recs = [{"impl": impl, "dtype": dt, "batch": b, "median_steps_per_s": f * b ** 0.9, "min_steps_per_s": 0.9 * f * b ** 0.9}
            for impl, f in (("cranejax", 3e4), ("numpy", 1e3), ("mujoco", 2e4)) for dt in ("float32", "float64")
            for b in (1, 16, 256, 4096)]
    throughput(recs, tmp_path / "t.png")
    _no_overlaps(saved)


def test_animation_frames(tmp_path, saved):
    from cranejax.animation import animate

    a, _ = _fake_batch(n=2, T=301)
    animate(a, tmp_path / "run.gif", index=0, fps=1, speed=4.0, dpi=40, title="test")  # 4 frames; failed at 3 s
    _no_overlaps(saved, at_least=3)
    assert "top view (seen from above)" in saved[0]["texts"]
    assert any(t.startswith("failed at 3.00 s") for t in saved[0]["texts"])  # the ✕ is named in the legend
    for frame in saved:  # the ✕ (marker X) holds a point from the failure on, and only then
        marks = [x for _, x, _, mk in frame["lines"] if mk == "X" and len(x)]
        assert len(marks) in (0, 2)
    counts = [len([1 for _, x, _, mk in f["lines"] if mk == "X" and len(x)]) for f in saved]
    assert counts[0] == 0 and counts[-1] == 2, counts  # t = 0 s: not yet; t = 12 s: failed (at 3 s)


def test_animation_draws_each_frame_once(tmp_path, monkeypatch):
    """The figure is drawn once for its layout, then once per frame (by the writer's savefig).  Mutations that
    fail it: ``FuncAnimation(fig, draw, frames).save(path, writer)`` (two draws per frame), the layout engine
    set to ``"none"`` after the layout (a placeholder engine: savefig lays each frame out in one more pass)."""
    from cranejax.animation import animate

    draws = []
    orig = Figure.draw
    monkeypatch.setattr(Figure, "draw", lambda self, renderer: (draws.append(1), orig(self, renderer))[1])
    a, _ = _fake_batch(n=2, T=301)
    frames = []
    orig_save = Figure.savefig
    monkeypatch.setattr(Figure, "savefig", lambda self, *args, **kw: (frames.append(1), orig_save(self, *args, **kw))[1])
    animate(a, tmp_path / "run.gif", index=0, fps=1, speed=4.0, dpi=40)
    assert len(frames) == 4 and len(draws) == 1 + len(frames), (len(draws), len(frames))


def test_plot_redraws_a_tune_run_from_its_history(tmp_path, saved):
    """``cranejax plot`` on a tune folder (the ``cranejax.plotters`` entry
    point of the tuning package) draws the training curve of its
    ``history.jsonl``, torn last line skipped; a folder with no history is
    refused with exit 2."""
    from cranejax.common import jsonio

    run = tmp_path / "tune_run"
    run.mkdir()
    costs = [4.2, 2.5, 1.7, 1.3, 1.1]
    lines = [jsonio.dumps({"iteration": i, "stage": int(i >= 3), "cost": c}) for i, c in enumerate(costs)]
    (run / "history.jsonl").write_text("\n".join(lines) + '\n{"iteration": 5, "co')
    assert main(["plot", str(run), "--out", str(tmp_path / "again")]) == 0
    assert os.path.isfile(tmp_path / "again" / "training_curves.png")
    _no_overlaps(saved, at_least=1)
    (_label, x, y, _mk), = [ln for ln in saved[0]["lines"] if ln[0] == "tune_run"]
    assert list(x) == [0, 1, 2, 3, 4] and np.allclose(y, costs)
    (tmp_path / "empty").mkdir()
    assert main(["plot", str(tmp_path / "empty")]) == 2


def test_title_names_each_runs_own_start_when_the_runs_differ():
    """``--controller both`` on Exp. 3a: the LQR starts from other swings than
    the proposed law, and the title says so per run instead of showing the
    first run's start for both."""
    from cranejax.cli.simulate import title

    def scen(th1, th2):
        return {"m_c_kg": 1.0, "m_t_kg": 8.0, "J_kg_m2": 6.8, "kick": None, "friction": False, "u_max": None,
                "start": {"theta_s_deg": 0.0, "x_m": 0.0, "l_m": 0.3, "theta1_deg": th1, "theta2_deg": th2},
                "target": {"theta_s_deg": 45.0, "x_m": 0.5, "l_m": 0.5}}

    settings = {"time": {"continuous": False, "control_period": 0.005}}
    both = title(settings, {"proposed": scen(13.78, -16.99), "lqr": scen(11.16, -10.22)})
    assert "$\\theta_1(0)$ = 13.8°, $\\theta_2(0)$ = -17° (proposed); " in both
    assert "$\\theta_1(0)$ = 11.2°, $\\theta_2(0)$ = -10.2° (lqr)" in both
    assert both.count("$m_c$ = 1 kg") == 1 and both.endswith("($T_s$ = 5 ms)")
    same = title(settings, {"proposed": scen(5.0, 0.0), "lqr": scen(5.0, 0.0)})
    assert "(proposed)" not in same and same.count("$\\theta_1(0)$ = 5°") == 1
    one_at_rest = title(settings, {"proposed": scen(5.0, 0.0), "lqr": scen(0.0, 0.0)})
    assert "no initial swing (lqr)" in one_at_rest
