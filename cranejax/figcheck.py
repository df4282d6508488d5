"""Checks of drawn figures: no legend over data.

``legend_overlaps(fig)`` draws ``fig`` (any backend that can render: the
figures here use Agg) and returns one line per legend that covers plotted
data, in display (pixel) coordinates:

- lines (``Line2D``, including ``axhline``/``axvline``): their vertices
  and points every 2 px along each segment, where they lie inside the axes;
- markers and scatter points (``PathCollection`` offsets);
- filled areas (``fill_between``, polygons): their vertices, and whether
  the legend box's corners or centre lie inside the filled path;
- images (heat maps): their extent;
- 3-D axes, whose projected data is not exposed: the axes box itself
  (a legend must sit outside a 3-D axes).

A legend's own handles are not data.  The tests open every figure the
project writes through this check (``tests/test_figures.py``).
"""

from __future__ import annotations

import numpy as np

_STEP_PX = 2.0


def _legends(fig) -> list:
    out = list(fig.legends)
    for ax in fig.axes:
        leg = ax.get_legend()
        if leg is not None and leg.get_visible():
            out.append(leg)
    return out


def _densify(xy: np.ndarray) -> np.ndarray:
    """Points every ``_STEP_PX`` along the polyline ``xy`` (N, 2), display px."""
    xy = xy[np.all(np.isfinite(xy), axis=1)]
    if len(xy) < 2:
        return xy
    seg = np.diff(xy, axis=0)
    n = np.maximum(1, np.ceil(np.hypot(seg[:, 0], seg[:, 1]) / _STEP_PX).astype(int))
    if n.sum() > 2_000_000:  # a pathological line: its vertices are enough
        return xy
    rep = np.repeat(np.arange(len(seg)), n)
    frac = (np.arange(rep.size) - np.repeat(np.cumsum(n) - n, n)) / np.repeat(n, n)
    return np.concatenate([xy[rep] + seg[rep] * frac[:, None], xy[-1:]])


def _inside(points: np.ndarray, box) -> np.ndarray:
    return ((points[:, 0] > box.x0) & (points[:, 0] < box.x1) & (points[:, 1] > box.y0) & (points[:, 1] < box.y1))


def _data_points(ax, renderer):
    """(label, display points (N, 2)) of the data of ``ax`` inside its box,
    plus filled paths and image boxes to test against a legend."""
    clip = ax.get_window_extent(renderer)
    pts, fills, boxes = [], [], []
    for line in ax.get_lines():
        if not line.get_visible():
            continue
        xy = line.get_transform().transform(np.asarray(line.get_xydata(), dtype=float))
        p = _densify(xy) if line.get_linestyle() not in ("None", "none", "", " ") else xy
        pts.append((f"line {line.get_label()!r}", p[_inside(p, clip.expanded(1.0, 1.0))]))
    for coll in ax.collections:
        if not coll.get_visible():
            continue
        offs = np.asarray(coll.get_offsets(), dtype=float)
        if offs.size and len(coll.get_paths()) <= 1 and not coll.get_paths()[0].vertices.shape[0] > 64:
            p = coll.get_offset_transform().transform(offs)
            pts.append((f"points {coll.get_label()!r}", p[_inside(p, clip)]))
        for path in coll.get_paths():
            tpath = path.transformed(coll.get_transform())
            if len(tpath.vertices) > 2:
                fills.append((f"area {coll.get_label()!r}", tpath))
                v = _densify(np.asarray(tpath.vertices, dtype=float))
                pts.append((f"area {coll.get_label()!r}", v[_inside(v, clip)]))
    for im in ax.images:
        boxes.append(("image", im.get_window_extent(renderer)))
    return pts, fills, boxes


def legend_overlaps(fig) -> list:
    """Lines describing each legend of ``fig`` that covers data (empty: none)."""
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    problems = []
    for leg in _legends(fig):
        box = leg.get_window_extent(renderer)
        where = "figure legend" if leg in fig.legends else "legend"
        for k, ax in enumerate(fig.axes):
            if not ax.get_visible():
                continue
            if getattr(ax, "name", "") == "3d":
                if ax.get_window_extent(renderer).overlaps(box):
                    problems.append(f"{where} {_title(leg)} over 3-D axes {k}")
                continue
            pts, fills, boxes = _data_points(ax, renderer)
            for label, p in pts:
                n = int(np.count_nonzero(_inside(p, box)))
                if n:
                    problems.append(f"{where} {_title(leg)} covers {n} points of {label} in axes {k} "
                                    f"({ax.get_ylabel() or ax.get_title()!r})")
            corners = np.array([[box.x0, box.y0], [box.x1, box.y0], [box.x0, box.y1], [box.x1, box.y1],
                                [(box.x0 + box.x1) / 2, (box.y0 + box.y1) / 2]])
            for label, path in fills:
                if np.any(path.contains_points(corners)):
                    problems.append(f"{where} {_title(leg)} lies on {label} in axes {k}")
            for label, b in boxes:
                if b.overlaps(box):
                    problems.append(f"{where} {_title(leg)} over an {label} in axes {k}")
    return sorted(set(problems))


def _title(leg) -> str:
    texts = [t.get_text() for t in leg.get_texts()]
    return repr(texts[:2] + (["..."] if len(texts) > 2 else []))
