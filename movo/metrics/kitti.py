"""KITTI odometry metrics: the devkit's segment errors (t_rel, r_rel) and the paper's RMSE variant.

The devkit (``evaluate_odometry.cpp``) evaluates sub-sequences that start every 10 frames and are 100, 200,
..., 800 m long along the ground-truth path; kitti-odom-eval (Huangying Zhan) is a float64 Python port of
it. Both are reproduced here in float64 and vectorised over all segments.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from movo.metrics._inputs import pair_inputs
from movo.metrics._se3 import as_poses, rotation_angle
from movo.metrics.association import Matching

__all__ = [
    "KITTI_LENGTHS",
    "KittiErrors",
    "KittiRMSE",
    "kitti_errors",
    "kitti_rmse",
    "kitti_segments",
    "pool_kitti_errors",
    "trajectory_distances",
]

#: Segment lengths (m) of the KITTI odometry benchmark.
KITTI_LENGTHS: tuple[float, ...] = (100.0, 200.0, 300.0, 400.0, 500.0, 600.0, 700.0, 800.0)


def trajectory_distances(poses: Any) -> np.ndarray:
    """Path length from frame 0 to every frame: ``dist[i] = dist[i-1] + |t_i - t_(i-1)|``.

    Accumulated in order, as the devkit's ``trajectoryDistances`` (float64 here, float32 there).

    Args:
        poses: (N, 4, 4).

    Returns:
        (N,) float64, ``dist[0] = 0``.
    """
    poses = as_poses(poses)
    step = poses[1:, :3, 3] - poses[:-1, :3, 3]
    step_length = np.sqrt(step[:, 0] * step[:, 0] + step[:, 1] * step[:, 1] + step[:, 2] * step[:, 2])
    return np.concatenate([[0.0], np.cumsum(step_length)])


def kitti_segments(
    gt: Any, lengths: Sequence[float] = KITTI_LENGTHS, step: int = 10, stride_from: int = 0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The devkit's sub-sequences of a ground-truth trajectory.

    A segment starts at every ``step``-th frame (0, 10, 20, ...) and, for each length L, ends at the
    first frame j whose path distance exceeds the start's by more than L: ``dist[j] > dist[i] + L``
    (``lastFrameFromSegmentLength``). When no frame is that far there is no segment.

    Args:
        gt: (N, 4, 4) ground-truth poses, one per frame.
        lengths: segment lengths (m).
        step: frames between segment starts (10 in the devkit, 1 for the RMSE variant).
        stride_from: the first start frame.

    Returns:
        ``(first_frame, last_frame, length)``: (S,) int64, (S,) int64, (S,) float64, ordered by start
        frame, then length, as the devkit lists them.

    Example:
        >>> t = np.eye(4)[None].repeat(121, 0); t[:, 2, 3] = np.arange(121.0)  # 1 m per frame
        >>> first, last, length = kitti_segments(t, lengths=[100])
        >>> first.tolist(), last.tolist()  # dist must exceed 100 m: 101 frames on
        ([0, 10], [101, 111])
    """
    dist = trajectory_distances(gt)
    lengths = np.asarray(lengths, dtype=np.float64)
    if lengths.ndim != 1 or lengths.size == 0 or np.any(lengths <= 0):
        raise ValueError(f"lengths must be a non-empty list of positive numbers, got {lengths.tolist()}")
    if step < 1:
        raise ValueError(f"step must be >= 1, got {step}")
    starts = np.arange(stride_from, len(dist), step)
    first = np.repeat(starts, len(lengths))
    length = np.tile(lengths, len(starts))
    # dist is non-decreasing, so the first frame beyond dist[first] + L is a right-sided search.
    last = np.searchsorted(dist, dist[first] + length, side="right")
    valid = last < len(dist)
    return first[valid], last[valid].astype(np.int64), length[valid]


@dataclass(repr=False)
class KittiErrors:
    """Per-segment KITTI errors of one or more sequences (the devkit's ``errors/NN.txt`` columns).

    Attributes:
        first_frame: (S,) start frame of each segment.
        last_frame: (S,) end frame.
        length: (S,) segment length (m).
        r_err: (S,) rotation error per metre (rad/m).
        t_err: (S,) translation error per metre (m/m, a fraction).
        speed: (S,) ``length / (0.1 * (last - first + 1))`` (m/s at KITTI's 10 Hz), as the devkit writes.
        lengths: the lengths asked for.
        sequence: (S,) sequence name of each segment (pooled results), or empty.
        matching: how the poses were paired, when the inputs were trajectories (``None`` for arrays).
    """

    first_frame: np.ndarray
    last_frame: np.ndarray
    length: np.ndarray
    r_err: np.ndarray
    t_err: np.ndarray
    speed: np.ndarray
    lengths: tuple[float, ...] = KITTI_LENGTHS
    sequence: np.ndarray = field(default_factory=lambda: np.array([], dtype=str))
    matching: Matching | None = None

    @property
    def num_segments(self) -> int:
        return len(self.first_frame)

    def __repr__(self) -> str:
        lengths = f"{self.lengths[0]:g}..{self.lengths[-1]:g} m" if self.lengths else "none"
        return (
            f"KittiErrors(t_rel={self.t_rel:.6g} %, r_rel={self.r_rel:.6g} deg/100m, "
            f"num_segments={self.num_segments}, lengths {lengths}, per-segment arrays {self.t_err.shape})"
        )

    @property
    def t_rel(self) -> float:
        """Mean translation error over all segments, in % (devkit / kitti-odom-eval ``t_rel``)."""
        return float(np.mean(self.t_err) * 100.0) if self.num_segments else float("nan")

    @property
    def r_rel(self) -> float:
        """Mean rotation error over all segments, in deg/100 m (devkit / kitti-odom-eval ``r_rel``)."""
        return float(np.mean(self.r_err) / np.pi * 180.0 * 100.0) if self.num_segments else float("nan")

    def per_length(self) -> dict[float, tuple[float, float, int]]:
        """``{length: (t_rel %, r_rel deg/100 m, number of segments)}`` for every length with segments."""
        out = {}
        for length in self.lengths:
            mask = self.length == length
            if mask.any():
                out[float(length)] = (
                    float(np.mean(self.t_err[mask]) * 100.0),
                    float(np.mean(self.r_err[mask]) / np.pi * 180.0 * 100.0),
                    int(mask.sum()),
                )
        return out

    def as_table(self) -> np.ndarray:
        """(S, 5) ``first_frame r_err t_err length speed``, the layout of the devkit's error files."""
        return np.stack([self.first_frame, self.r_err, self.t_err, self.length, self.speed], axis=1)


def kitti_errors(
    gt: Any,
    pred: Any,
    *,
    frames: Any = None,
    lengths: Sequence[float] = KITTI_LENGTHS,
    step: int = 10,
) -> KittiErrors:
    """Translation and rotation errors of the KITTI devkit over sub-sequences of 100..800 m.

    Follows the KITTI odometry devkit (``evaluate_odometry.cpp``) and kitti-odom-eval: for each segment
    (i, j) of :func:`kitti_segments`, with ``dG = inv(G_i) G_j`` and ``dP = inv(P_i) P_j``, the error pose
    ``E = inv(dP) dG``; ``t_err = |t_E| / L`` and ``r_err = arccos(clip((tr R_E - 1) / 2, -1, 1)) / L``.

    .. math::

        t_{rel} = 100 \\cdot \\operatorname{mean}_s \\frac{|t_{E_s}|}{L_s} \\,[\\%], \\quad
        r_{rel} = \\frac{180 \\cdot 100}{\\pi} \\operatorname{mean}_s \\frac{\\angle R_{E_s}}{L_s}
        \\,[\\mathrm{deg}/100\\,\\mathrm{m}]

    **Convention:** poses are ``T_w_c``; inverses are matrix inverses (``np.linalg.inv``) and the angle is
    the clamped arccos of the raw matrix, exactly as both tools, so on KITTI's 7-digit rotations the
    result matches kitti-odom-eval to about 1e-13. The devkit computes the per-segment values in float32
    (its r_rel differs by about 1e-5 relative). Segment errors are invariant to a rigid transform of
    either whole trajectory, not to its scale: scale-align first for a monocular estimate.

    Args:
        gt: (N, 4, 4) ground truth, one pose per frame 0..N-1 (numpy or torch), or a KITTI
            :class:`~movo.metrics.Trajectory` with every frame 0..N-1.
        pred: (M, 4, 4) estimate, or a KITTI :class:`~movo.metrics.Trajectory` (12 or 13 columns): two
            trajectories are paired by frame id, as ``movo eval`` pairs them.
        frames: (M,) frame of each ``pred`` row (e.g. kitti-odom-eval's 13-column files); ``None``
            means ``pred`` has every frame (M = N). Segments whose first or last frame has no estimate
            are skipped, as kitti-odom-eval does. Arrays only.
        lengths: segment lengths (m).
        step: frames between segment starts.

    Returns:
        :class:`KittiErrors`; ``.t_rel`` and ``.r_rel`` are the published numbers.

    Raises:
        ValueError: for trajectories with timestamps (TUM), a ground truth without every frame, or fewer
            than 2 matched poses.

    Example:
        >>> t = np.eye(4)[None].repeat(201, 0); t[:, 2, 3] = np.arange(201.0)  # 1 m per frame along z
        >>> p = t.copy(); p[:, 2, 3] *= 1.01  # 1 % too long: 101 m segments are 1.01 m off
        >>> e = kitti_errors(t, p, lengths=[100])
        >>> e.num_segments, round(e.t_rel, 9), e.r_rel
        (10, 1.01, 0.0)
    """
    gt, pred, frames, matching = pair_inputs(gt, pred, frames=frames, per_frame=True)
    gt = as_poses(gt, "gt")
    pred = as_poses(pred, "pred")
    row_of_frame, lengths, first, last, length = _matched_segments(gt, pred, frames, lengths, step)
    gt_inv = np.linalg.inv(gt)
    pred_inv = np.linalg.inv(pred)
    delta_gt = gt_inv[first] @ gt[last]
    delta_pred = pred_inv[row_of_frame[first]] @ pred[row_of_frame[last]]
    error = np.linalg.inv(delta_pred) @ delta_gt
    t = error[:, :3, 3]
    t_norm = np.sqrt(t[:, 0] * t[:, 0] + t[:, 1] * t[:, 1] + t[:, 2] * t[:, 2])
    r = rotation_angle(error[:, :3, :3], "arccos")
    speed = length / (0.1 * (last - first + 1.0))
    return KittiErrors(first, last, length, r / length, t_norm / length, speed, lengths, matching=matching)


def pool_kitti_errors(errors: dict[str, KittiErrors]) -> KittiErrors:
    """All segments of several sequences in one :class:`KittiErrors`: its ``t_rel`` / ``r_rel`` are the
    devkit's pooled ``stats.txt`` values (a mean over segments, not over sequences).

    Args:
        errors: ``{sequence name: KittiErrors}``.
    """
    if not errors:
        raise ValueError("no sequences to pool")
    items = list(errors.items())
    lengths = items[0][1].lengths

    def cat(name: str) -> np.ndarray:
        return np.concatenate([getattr(e, name) for _, e in items])

    sequence = np.concatenate([np.full(e.num_segments, name) for name, e in items])
    return KittiErrors(
        cat("first_frame"), cat("last_frame"), cat("length"), cat("r_err"), cat("t_err"), cat("speed"),
        lengths, sequence,
    )  # fmt: skip


@dataclass(repr=False)
class KittiRMSE:
    """The paper's RMSE variant of the KITTI metrics.

    Attributes:
        rmse_t: mean over lengths of the per-length RMS translation error divided by the length, in %.
        rmse_r: the same for the rotation angle, in deg/100 m.
        per_length: ``{length: (rmse_t %, rmse_r deg/100 m, number of segments)}``.
        matching: how the poses were paired, when the inputs were trajectories (``None`` for arrays).
    """

    rmse_t: float
    rmse_r: float
    per_length: dict[float, tuple[float, float, int]]
    matching: Matching | None = None

    def __repr__(self) -> str:
        segments = sum(v[2] for v in self.per_length.values())
        return (
            f"KittiRMSE(rmse_t={self.rmse_t:.6g} %, rmse_r={self.rmse_r:.6g} deg/100m, "
            f"{len(self.per_length)} lengths, {segments} segments)"
        )


def kitti_rmse(
    gt: Any,
    pred: Any,
    *,
    frames: Any = None,
    lengths: Sequence[float] = KITTI_LENGTHS,
    step: int = 1,
) -> KittiRMSE:
    """The RMSE variant of t_rel / r_rel used by the paper's authors (SamsungLabs/odometry).

    Follows ``slam/evaluation/evaluate.py`` of SamsungLabs/odometry (``calculate_relative_pose_error``
    with ``rpe_indices='kitti', rpe_mode='rmse'``): segments are the devkit's (:func:`kitti_segments`) but
    start at *every* frame (``step=1``); for the segments of length L,

    .. math::

        RMSE_t(L) = \\frac{100}{L}\\sqrt{\\operatorname{mean}|\\Delta g - R_{G_i} R_{P_i}^T \\Delta p|^2},
        \\quad RMSE_r(L) = \\frac{100}{L}\\sqrt{\\operatorname{mean}\\,\\theta_{deg}^2},
        \\quad \\theta = \\arccos\\frac{\\operatorname{tr}(R_{G_j}^T R_{G_i} R_{P_i}^T R_{P_j}) - 1}{2}

    with ``Δg = g_j - g_i``, ``Δp = p_j - p_i`` (positions), and the reported value is the mean over the
    lengths that have segments.

    **Convention:** inverses of rotations are transposes, as in that code (so on KITTI's 7-digit rotations
    it differs from a matrix-inverse formulation by about 1e-7 relative); the angle is the clamped
    arccos. The authors' code divides by all 8 lengths even when a length has no segment; here such a
    length is left out of the mean (the two agree whenever every length has segments).

    Args:
        gt: (N, 4, 4) ground truth, one pose per frame, or a KITTI :class:`~movo.metrics.Trajectory`.
        pred: (M, 4, 4) estimate, or a KITTI :class:`~movo.metrics.Trajectory` (paired by frame id, as
            in :func:`kitti_errors`).
        frames: (M,) frame of each ``pred`` row, ``None`` when M = N (arrays only).
        lengths: segment lengths (m).
        step: frames between segment starts (1 in the authors' code).

    Returns:
        :class:`KittiRMSE`.

    Example:
        >>> t = np.eye(4)[None].repeat(301, 0); t[:, 2, 3] = np.arange(301.0)
        >>> p = t.copy(); p[:, 2, 3] *= 1.02  # 2 % too long
        >>> r = kitti_rmse(t, p, lengths=[100, 200])
        >>> round(r.rmse_t, 9), r.per_length[100.0][2]  # (2.02 + 2.01) / 2; starts 0..199
        (2.015, 200)
    """
    gt, pred, frames, matching = pair_inputs(gt, pred, frames=frames, per_frame=True)
    gt = as_poses(gt, "gt")
    pred = as_poses(pred, "pred")
    row_of_frame, lengths, first, last, length = _matched_segments(gt, pred, frames, lengths, step)
    pi, pj = row_of_frame[first], row_of_frame[last]
    rg, rp = gt[:, :3, :3], pred[:, :3, :3]
    r_gp = rg[first] @ np.swapaxes(rp[pi], 1, 2)  # R_gt_i R_pred_i^T
    delta_p = (pred[pj, :3, 3] - pred[pi, :3, 3])[..., None]
    delta_g = gt[last, :3, 3] - gt[first, :3, 3]
    e_t = (r_gp @ delta_p)[..., 0] - delta_g
    sq_t = np.sum(e_t**2, axis=1)
    e_r = (np.swapaxes(rg[last], 1, 2) @ r_gp) @ rp[pj]
    theta = rotation_angle(e_r, "arccos") * 180.0 / np.pi
    per_length = {}
    for value in lengths:
        mask = length == value
        if mask.any():
            scale = 100.0 / value
            per_length[value] = (
                float(np.mean(sq_t[mask]) ** 0.5 * scale),
                float(np.mean(theta[mask] ** 2) ** 0.5 * scale),
                int(mask.sum()),
            )
    if not per_length:
        return KittiRMSE(float("nan"), float("nan"), {}, matching)
    return KittiRMSE(
        float(np.mean([v[0] for v in per_length.values()])),
        float(np.mean([v[1] for v in per_length.values()])),
        per_length,
        matching,
    )


def _matched_segments(
    gt: np.ndarray, pred: np.ndarray, frames: Any, lengths: Sequence[float], step: int
) -> tuple[np.ndarray, tuple[float, ...], np.ndarray, np.ndarray, np.ndarray]:
    """Row of ``pred`` for each ground-truth frame (-1: none), and the devkit segments both ends of which
    have an estimate: ``(row_of_frame, lengths, first, last, length)``."""
    n = len(gt)
    row_of_frame = np.full(n, -1, dtype=np.int64)
    if frames is None:
        if len(pred) != n:
            raise ValueError(f"gt has {n} poses and pred {len(pred)}: pass frames= for a partial estimate")
        row_of_frame[:] = np.arange(n)
    else:
        frames = np.asarray(frames, dtype=np.int64)
        if frames.shape != (len(pred),):
            raise ValueError(f"frames must have shape ({len(pred)},), got {frames.shape}")
        if frames.size and (frames.min() < 0 or frames.max() >= n):
            raise ValueError(f"frames must lie in [0, {n - 1}] (the ground-truth frames)")
        if np.unique(frames).size != frames.size:
            raise ValueError("frames must be unique")
        row_of_frame[frames] = np.arange(len(pred))
    lengths = tuple(float(x) for x in lengths)
    first, last, length = kitti_segments(gt, lengths, step)
    keep = (row_of_frame[first] >= 0) & (row_of_frame[last] >= 0)
    return row_of_frame, lengths, first[keep], last[keep], length[keep]
