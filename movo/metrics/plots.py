"""PNG figures of trajectories: the top view of ground truth and estimates, error versus segment length.

Figures are drawn with matplotlib's object API on the Agg canvas (no pyplot state, no display needed, the
user's backend is left as it is) and written atomically. :func:`top_view_figure` is the one top-view
drawing of movo: ``movo eval --plot``, ``movo odometry``, the training callbacks and the experiment tables
all use it.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from movo._atomic import atomic_path
from movo.metrics.kitti import KittiErrors

__all__ = ["plot_errors_by_length", "plot_top_view", "save_figure", "top_view_figure"]


def _figure(size: tuple[float, float], dpi: float = 100) -> Any:
    """An empty matplotlib figure on its own Agg canvas."""
    # matplotlib is imported on first use: importing movo.metrics stays light.
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    figure = Figure(figsize=size, dpi=dpi)
    FigureCanvasAgg(figure)
    return figure


def save_figure(figure: Any, path: str | os.PathLike, **options: Any) -> Path:
    """Write ``figure`` as a PNG under a temporary name, then rename it; returns the path.

    Args:
        figure: a :class:`matplotlib.figure.Figure`.
        path: the PNG written.
        **options: more arguments of ``Figure.savefig`` (``dpi``, ``bbox_inches``).
    """
    path = Path(path)
    with atomic_path(path, suffix=".png") as temporary:
        figure.savefig(temporary, format="png", **options)
    return path


def _plane_axes(plane: str) -> tuple[int, int]:
    if len(plane) != 2 or any(c not in "xyz" for c in plane) or plane[0] == plane[1]:
        raise ValueError(f"plane must be two of 'xyz', got {plane!r}")
    return "xyz".index(plane[0]), "xyz".index(plane[1])


def top_view_figure(
    gt_positions: np.ndarray | None,
    estimates: Mapping[str, np.ndarray],
    *,
    plane: str = "xz",
    title: str = "",
    size: float = 6.0,
) -> Any:
    """Top view of the ground truth (black) and one or more estimates, as a matplotlib figure.

    **Convention:** KITTI's and movo's camera frame has y down, so the ground plane of driving and of a
    home robot is x-z (``plane="xz"``, x horizontal, z vertical); TUM / motion-capture worlds usually have
    z up (``plane="xy"``). One estimate is drawn red, several take matplotlib's colour cycle; the dot
    marks the first ground-truth position (the first estimate's without ground truth). Axes are equal.

    Args:
        gt_positions: (N, 3) ground-truth positions, or ``None``.
        estimates: legend label -> (M, 3) estimated positions, drawn in this order.
        plane: two of ``"xyz"``, horizontal axis first.
        title: figure title.
        size: width and height in inches (100 dpi).

    Returns:
        The :class:`matplotlib.figure.Figure`.

    Example:
        >>> line = np.zeros((3, 3)); line[:, 2] = [0.0, 1.0, 2.0]
        >>> figure = top_view_figure(line, {"estimate": line * 1.1})
        >>> [text.get_text() for text in figure.axes[0].get_legend().get_texts()]
        ['ground truth', 'estimate']
    """
    a, b = _plane_axes(plane)
    if gt_positions is None and not estimates:
        raise ValueError("top_view_figure needs ground truth or at least one estimate")
    figure = _figure((size, size))
    axes = figure.add_subplot()
    if gt_positions is not None:
        gt_positions = np.asarray(gt_positions)
        axes.plot(gt_positions[:, a], gt_positions[:, b], "k-", label="ground truth", linewidth=2.0)
    single = len(estimates) == 1
    for label, positions in estimates.items():
        positions = np.asarray(positions)
        axes.plot(positions[:, a], positions[:, b], "r-" if single else "-", label=label, linewidth=1.2)
    start = gt_positions if gt_positions is not None else np.asarray(next(iter(estimates.values())))
    axes.plot(start[:1, a], start[:1, b], "ko", markersize=4)
    axes.set_xlabel(f"{plane[0]} (m)")
    axes.set_ylabel(f"{plane[1]} (m)")
    axes.set_aspect("equal", adjustable="datalim")
    axes.grid(True, alpha=0.3)
    axes.legend(loc="best", fontsize=None if single else 7)
    axes.set_title(title, fontsize=None if single else 9)
    figure.tight_layout()
    return figure


def plot_top_view(
    path: str | os.PathLike,
    gt_positions: np.ndarray | None,
    pred_positions: np.ndarray,
    *,
    plane: str = "xz",
    title: str = "",
) -> Path:
    """Write the top view of the ground truth and one (aligned) estimate (:func:`top_view_figure`).

    Args:
        path: the PNG written.
        gt_positions: (N, 3) ground-truth positions, or ``None`` (an estimate alone).
        pred_positions: (M, 3) estimated positions.
        plane: two of ``"xyz"``, horizontal axis first.
        title: figure title.

    Returns:
        The path written.
    """
    figure = top_view_figure(gt_positions, {"estimate": pred_positions}, plane=plane, title=title)
    return save_figure(figure, path, dpi=110, bbox_inches="tight")


def plot_errors_by_length(path: str | os.PathLike, errors: KittiErrors, *, title: str = "") -> Path:
    """Translation (%) and rotation (deg/100 m) errors per segment length, as the devkit's plots.

    Args:
        path: the PNG written.
        errors: the per-segment errors of one sequence (or pooled).
        title: figure title.

    Returns:
        The path written.
    """
    per_length = errors.per_length()
    lengths = np.array(list(per_length))
    t_rel = np.array([v[0] for v in per_length.values()])
    r_rel = np.array([v[1] for v in per_length.values()])
    figure = _figure((10, 4))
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
    return save_figure(figure, path, dpi=110, bbox_inches="tight")
