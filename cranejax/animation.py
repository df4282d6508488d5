"""Animation of one closed-loop run: the crane seen from above and from the side.

``animate(traj, "run.gif")`` writes a GIF (matplotlib's Pillow writer, no
extra dependency) or, for a path ending in ``.mp4``, an MP4 when ffmpeg is
installed.  Left panel, top view (inertial X-Y plane, seen from above): the jib at angle
θs, the trolley at x along it, the cargo's ground projection and its trail,
and the target.  Right panel, side view in the jib's vertical plane (radial
distance along the jib against height): trolley, cable and cargo; the
tangential swing θ2 moves the cargo out of that plane and is printed.

Optional: imports matplotlib only when called.
"""

from __future__ import annotations

import math

import numpy as np

from .common.units import DEG_PER_RAD


def _single(traj, index):
    q = np.asarray(traj.q, dtype=float)
    if q.ndim == 3:
        if index is None:
            raise ValueError(f"traj is a batch of {q.shape[0]} runs; pass index= to choose one")
        return (np.asarray(traj.t, float), q[index], np.asarray(traj.target, float)[index],
                bool(np.asarray(traj.failed)[index]), float(np.asarray(traj.fail_time)[index]))
    return (np.asarray(traj.t, float), q, np.asarray(traj.target, float), bool(np.asarray(traj.failed)),
            float(np.asarray(traj.fail_time)))


def cargo_positions(q) -> np.ndarray:
    """Inertial cargo positions (X, Y, Z), m, shape (T, 3), for q (T, 5)."""
    s, x, l, t1, t2 = np.asarray(q, dtype=float).T
    rho = x + l * np.sin(t1) * np.cos(t2)
    eta = l * np.sin(t2)
    zeta = -l * np.cos(t1) * np.cos(t2)
    return np.stack([rho * np.cos(s) - eta * np.sin(s), rho * np.sin(s) + eta * np.cos(s), zeta], axis=-1)


def animate(traj, path, *, index: int | None = None, fps: int = 20, speed: float = 1.0,
            title: str | None = None, trail: float = 3.0, dpi: int = 80) -> str:
    """Write an animation of one run to ``path`` (.gif, or .mp4 with ffmpeg).

    Args:
      traj: a single-scenario ``Trajectory`` (or a batch with ``index``).
      fps: frames per second of the file.
      speed: simulated seconds per second of animation (2.0 = twice as fast).
      title: figure title.
      trail: seconds of cargo trail shown in the vertical view.
      dpi: resolution (80 gives a 800×400-pixel GIF).
    The legend sits below the panels; a failed run shows a ✕ on the cargo
    (named in the legend) and "FAILED at t s" from its failure on (the
    simulator froze it there).
    Returns ``path``.  Frames sample the recorded times (nearest sample).
    """
    from matplotlib import animation
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    if fps < 1 or not speed > 0:
        raise ValueError(f"fps must be >= 1 and speed > 0, got fps={fps}, speed={speed}")
    path = str(path)
    if path.endswith(".mp4"):
        if not animation.writers.is_available("ffmpeg"):
            raise ValueError("MP4 needs ffmpeg on the PATH; write a .gif instead")
        writer = animation.FFMpegWriter(fps=fps)
    elif path.endswith(".gif"):
        writer = animation.PillowWriter(fps=fps)
    else:
        raise ValueError(f"animation path must end in .gif or .mp4, got {path!r}")

    t, q, target, failed, fail_time = _single(traj, index)
    p = cargo_positions(q)
    frame_times = np.arange(0.0, t[-1] + 1e-9, speed / fps)
    frames = np.clip(np.searchsorted(t, frame_times - 1e-9), 0, len(t) - 1)
    reach = max(1.0, float(np.max(np.abs(q[:, 1]))) + float(np.max(q[:, 2])) + 0.1)
    jib_len = max(1.0, float(np.max(q[:, 1])) + 0.2)
    lmax = float(np.max(q[:, 2]))

    fig = Figure(figsize=(10, 5))
    FigureCanvasAgg(fig)
    top, side = fig.subplots(1, 2)
    top.set_xlim(-reach, reach)
    top.set_ylim(-reach, reach)
    top.set_aspect("equal")
    top.set_title("top view (seen from above)")
    top.set_xlabel("X (m)")
    top.set_ylabel("Y (m)")
    top.grid(alpha=0.3)
    top.plot([0], [0], "ks", ms=6, label="mast")
    tx = target[1] * math.cos(target[0])
    ty = target[1] * math.sin(target[0])
    top.plot([tx], [ty], "x", color="tab:green", ms=10, mew=2, label="target (trolley)")
    jib_top, = top.plot([], [], "-", color="0.3", lw=3, label="jib")
    trolley_top, = top.plot([], [], "s", color="tab:orange", ms=8, label="trolley")
    trail_top, = top.plot([], [], "-", color="tab:red", lw=1, alpha=0.6, label=f"cargo trail ({trail:g} s)")
    cargo_top, = top.plot([], [], "o", color="tab:red", ms=7, label="cargo")
    # a failed run: a ✕ on the cargo from its failure on, as in every other figure
    fail_top, = top.plot([], [], "X", color="k", ms=10, label=f"failed at {fail_time:.2f} s (frozen)") if failed \
        else top.plot([], [])

    side.set_xlim(-0.1, max(jib_len, float(np.max(p[:, 0] ** 2 + p[:, 1] ** 2) ** 0.5)) + 0.1)
    side.set_ylim(-lmax - 0.15, 0.15)
    side.set_aspect("equal")
    side.set_title("from the side (jib plane)")
    side.set_xlabel("radial distance along the jib (m)")
    side.set_ylabel("height (m)")
    side.grid(alpha=0.3)
    side.plot([0, jib_len], [0, 0], "-", color="0.3", lw=3)
    side.axvline(target[1], color="tab:green", lw=0.8, ls="--")
    side.axhline(-target[2], color="tab:green", lw=0.8, ls="--")
    trolley_side, = side.plot([], [], "s", color="tab:orange", ms=8)
    cable_side, = side.plot([], [], "-", color="k", lw=1)
    cargo_side, = side.plot([], [], "o", color="tab:red", ms=8)
    fail_side, = side.plot([], [], "X", color="k", ms=10)
    text = side.text(0.02, 0.02, "", transform=side.transAxes, fontsize=8, family="monospace", va="bottom")
    if title:
        fig.suptitle(title)
    fig.set_layout_engine("constrained")
    fig.legend(*top.get_legend_handles_labels(), loc="outside lower center", ncol=6, fontsize=8, frameon=False)
    fig.canvas.draw()  # lay out once (legend and title off the panels), then keep it for every frame
    fig.set_layout_engine(None)  # no engine at all (not "none", a placeholder): savefig then draws once per frame
    n_trail = max(1, int(round(trail / max(t[1] - t[0], 1e-9)))) if len(t) > 1 else 1

    def draw(k):
        s, x, l, t1, t2 = q[k]
        c, sn = math.cos(s), math.sin(s)
        jib_top.set_data([0, jib_len * c], [0, jib_len * sn])
        trolley_top.set_data([x * c], [x * sn])
        lo = max(0, k - n_trail)
        trail_top.set_data(p[lo:k + 1, 0], p[lo:k + 1, 1])
        cargo_top.set_data([p[k, 0]], [p[k, 1]])
        r = x + l * math.sin(t1) * math.cos(t2)
        z = -l * math.cos(t1) * math.cos(t2)
        trolley_side.set_data([x], [0])
        cable_side.set_data([x, r], [0, z])
        cargo_side.set_data([r], [z])
        gone = failed and t[k] >= fail_time
        fail_top.set_data([p[k, 0]] if gone else [], [p[k, 1]] if gone else [])
        fail_side.set_data([r] if gone else [], [z] if gone else [])
        status = f"  FAILED at {fail_time:.2f} s (frozen)" if gone else ""
        text.set_text(f"t = {t[k]:5.2f} s{status}\nθs = {s * DEG_PER_RAD:6.1f}°  x = {x:.3f} m  l = {l:.3f} m\n"
                      f"θ1 = {t1 * DEG_PER_RAD:6.2f}°  θ2 = {t2 * DEG_PER_RAD:6.2f}°")

    # one figure draw per frame, the writer's (its savefig).  FuncAnimation.save drew each frame twice (its
    # draw_idle, then the writer's), and the layout engine "none" (a placeholder, not no engine) made each
    # savefig lay the figure out in one more pass (tests/test_figures.py::test_animation_draws_each_frame_once)
    with writer.saving(fig, path, dpi):
        for k in frames:
            draw(k)
            writer.grab_frame()
    return path
