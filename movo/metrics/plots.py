"""PNG figures of an evaluation: top view of the trajectories and error versus segment length.

Figures are drawn with matplotlib's object API on the Agg canvas (no pyplot state, no display needed) and
written atomically.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from movo._atomic import atomic_path
from movo.metrics.kitti import KittiErrors

__all__ = ["plot_errors_by_length", "plot_top_view"]


def _save(figure, path: Path) -> Path:
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(figure)
    with atomic_path(path, suffix=".png") as temporary:
        figure.savefig(temporary, dpi=110, bbox_inches="tight")
    return path


def plot_top_view(
    path: str | os.PathLike,
    gt_positions: np.ndarray,
    pred_positions: np.ndarray,
    *,
    plane: str = "xz",
    title: str = "",
) -> Path:
    """Top view of the ground truth and the (aligned) estimate.

    **Convention:** KITTI's camera frame has y down, so its top view is the x-z plane (``plane="xz"``);
    TUM / motion-capture worlds usually have z up (``plane="xy"``).

    Args:
        path: the PNG written.
        gt_positions: (N, 3) ground-truth positions.
        pred_positions: (M, 3) estimated positions.
        plane: two of ``"xyz"``, horizontal axis first.
        title: figure title.

    Returns:
        The path written.
    """
    from matplotlib.figure import Figure

    if len(plane) != 2 or any(c not in "xyz" for c in plane):
        raise ValueError(f"plane must be two of 'xyz', got {plane!r}")
    a, b = ("xyz".index(c) for c in plane)
    figure = Figure(figsize=(6, 6))
    axes = figure.add_subplot()
    axes.plot(gt_positions[:, a], gt_positions[:, b], "k-", label="ground truth", linewidth=1.2)
    axes.plot(pred_positions[:, a], pred_positions[:, b], "r-", label="estimate", linewidth=1.0)
    axes.plot(gt_positions[:1, a], gt_positions[:1, b], "ko", markersize=4)
    axes.set_xlabel(f"{plane[0]} (m)")
    axes.set_ylabel(f"{plane[1]} (m)")
    axes.set_aspect("equal", adjustable="datalim")
    axes.grid(True, linewidth=0.3)
    axes.legend(loc="best")
    axes.set_title(title)
    return _save(figure, Path(path))


def plot_errors_by_length(path: str | os.PathLike, errors: KittiErrors, *, title: str = "") -> Path:
    """Translation (%) and rotation (deg/100 m) errors per segment length, as the devkit's plots.

    Args:
        path: the PNG written.
        errors: the per-segment errors of one sequence (or pooled).
        title: figure title.

    Returns:
        The path written.
    """
    from matplotlib.figure import Figure

    per_length = errors.per_length()
    lengths = np.array(list(per_length))
    t_rel = np.array([v[0] for v in per_length.values()])
    r_rel = np.array([v[1] for v in per_length.values()])
    figure = Figure(figsize=(10, 4))
    left, right = figure.subplots(1, 2)
    left.plot(lengths, t_rel, "bs-")
    left.set_xlabel("path length (m)")
    left.set_ylabel("translation error (%)")
    right.plot(lengths, r_rel, "bs-")
    right.set_xlabel("path length (m)")
    right.set_ylabel("rotation error (deg/100 m)")
    for axes in (left, right):
        axes.grid(True, linewidth=0.3)
        axes.set_ylim(bottom=0)
    figure.suptitle(title)
    return _save(figure, Path(path))
