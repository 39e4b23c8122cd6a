"""The inputs of the metric functions: pose arrays as given, or two trajectories paired as ``movo eval``
pairs them.

Kept apart from :mod:`movo.metrics.association` (which :mod:`movo.metrics.trajectory` imports) so that
neither module imports the other's importer.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from movo.metrics.association import Matching, match_trajectories
from movo.metrics.trajectory import Trajectory

__all__ = ["pair_inputs"]


def pair_inputs(
    gt: Any,
    pred: Any,
    *,
    frames: Any = None,
    per_frame: bool = False,
    max_difference: float | None = None,
    association: str = "unique",
    name: str | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, Matching | None]:
    """The inputs of a metric function, matched when they are :class:`~movo.metrics.Trajectory` objects.

    Arrays are returned unchanged (with ``frames``). Two trajectories are paired by
    :func:`match_trajectories`, as ``movo eval`` pairs them; at least 2 poses must match.

    Args:
        gt, pred: two arrays, or two trajectories.
        frames: the ``frames=`` argument of the metric (arrays only).
        per_frame: the metric counts in ground-truth frames (KITTI segments): the ground truth is returned
            whole and must have frame ids 0..N-1, and ``frames`` becomes the matched ground-truth rows.
            Otherwise both are returned as matched rows and ``frames`` is ``None``.
        max_difference, association: the timestamp association (TUM files).
        name: what to call the pair in messages (a sequence name); the file names by default.

    Returns:
        ``(gt, pred, frames, matching)``; ``matching`` is ``None`` for arrays.

    Raises:
        TypeError: when only one of the two is a trajectory.
        ValueError: when ``frames`` is given with trajectories, fewer than 2 poses match, or a per-frame
            metric gets a ground truth without every frame 0..N-1 or with timestamps.
    """
    gt_is, pred_is = isinstance(gt, Trajectory), isinstance(pred, Trajectory)
    if not (gt_is or pred_is):
        return gt, pred, frames, None
    if not (gt_is and pred_is):
        raise TypeError(
            "gt and pred must both be Trajectory objects (read_trajectory) or both pose arrays, got "
            f"{type(gt).__name__} and {type(pred).__name__}"
        )
    label = f"sequence {name}" if name is not None else f"{gt.path} / {pred.path}"
    if frames is not None:
        raise ValueError(f"{label}: frames= is for pose arrays; trajectories are paired by their own ids")
    if per_frame:
        if gt.frames is None:
            raise ValueError(
                f"{label}: KITTI segment metrics need frame ids (KITTI files); {gt.path} has timestamps"
            )
        if not np.array_equal(gt.frames, np.arange(len(gt))):
            raise ValueError(
                f"{label}: the ground truth {gt.path} must have every frame 0..N-1 (KITTI segments are "
                "counted in frames)"
            )
    matching = match_trajectories(gt, pred, max_difference, association=association)
    if matching.num_matched < 2:
        raise ValueError(f"{label}: {matching.report()}; at least 2 are needed")
    if per_frame:
        return gt.poses, pred.poses[matching.pred_index], matching.gt_index, matching
    return gt.poses[matching.gt_index], pred.poses[matching.pred_index], None, matching
