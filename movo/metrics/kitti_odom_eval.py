"""The evaluation protocol of kitti-odom-eval (Huangying Zhan), for numbers comparable with papers using it.

Many monocular VO papers report ``python eval_odom.py --align 7dof``. Its ATE and RPE differ from evo's,
and its alignment acts on trajectories first moved to the first predicted frame, so it is reproduced here
as a whole rather than assembled from :func:`~movo.metrics.ate` and :func:`~movo.metrics.rpe`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from movo.metrics._inputs import pair_inputs
from movo.metrics._se3 import as_poses, rotation_angle
from movo.metrics.alignment import umeyama_alignment
from movo.metrics.association import Matching
from movo.metrics.kitti import KITTI_LENGTHS, KittiErrors, kitti_errors

__all__ = ["KITTI_ODOM_EVAL_ALIGNMENTS", "KittiOdomEvalResult", "kitti_odom_eval"]

#: kitti-odom-eval's ``--align`` choices (its own meaning of each name), plus the unambiguous movo names
#: ``origin``, ``se3`` and ``sim3`` as aliases. Note that kitti-odom-eval's ``scale`` is a least-squares
#: scale, not the Umeyama scale that movo's ``align="scale"`` (and evo ``-s``) means: that one is
#: kitti-odom-eval's ``scale_7dof``.
KITTI_ODOM_EVAL_ALIGNMENTS: dict[str, str] = {
    "none": "none",
    "origin": "none",
    "scale": "scale",
    "scale_7dof": "scale_7dof",
    "6dof": "6dof",
    "se3": "6dof",
    "7dof": "7dof",
    "sim3": "7dof",
}


@dataclass(repr=False)
class KittiOdomEvalResult:
    """What ``eval_odom.py`` prints for one sequence, plus the per-segment errors.

    Attributes:
        t_rel: translation error (%).
        r_rel: rotation error (deg/100 m).
        ate: RMSE of position errors (m) over the predicted frames.
        rpe_trans: mean translation error of consecutive-frame relative poses (m).
        rpe_rot: mean rotation error of consecutive-frame relative poses (deg).
        segments: the :class:`~movo.metrics.KittiErrors` behind t_rel / r_rel.
        align: kitti-odom-eval's name of the alignment.
        scale: the scale applied to the estimate.
        gt_moved: (N, 4, 4) the ground truth after step 1 (moved to the first predicted frame).
        aligned: (M, 4, 4) the estimate after steps 1-2.
        ate_errors: (M,) position errors (m).
        rpe_translation_errors: (M-1,) consecutive-frame translation errors (m).
        rpe_rotation_errors: (M-1,) consecutive-frame rotation errors (deg).
        matching: how the poses were paired, when the inputs were trajectories (``None`` for arrays).
    """

    t_rel: float
    r_rel: float
    ate: float
    rpe_trans: float
    rpe_rot: float
    segments: KittiErrors
    align: str
    scale: float
    gt_moved: np.ndarray
    aligned: np.ndarray
    ate_errors: np.ndarray
    rpe_translation_errors: np.ndarray
    rpe_rotation_errors: np.ndarray
    matching: Matching | None = None

    def __repr__(self) -> str:
        return (
            f"KittiOdomEvalResult(t_rel={self.t_rel:.6g} %, r_rel={self.r_rel:.6g} deg/100m, "
            f"ate={self.ate:.6g} m, rpe_trans={self.rpe_trans:.6g} m, rpe_rot={self.rpe_rot:.6g} deg, "
            f"align={self.align!r}, scale={self.scale:.9g}, num_segments={self.segments.num_segments}, "
            f"poses gt {self.gt_moved.shape} / aligned {self.aligned.shape})"
        )


def kitti_odom_eval(
    gt: Any,
    pred: Any,
    *,
    frames: Any = None,
    align: str = "none",
) -> KittiOdomEvalResult:
    """kitti-odom-eval's ``KittiEvalOdom.eval`` for one sequence (commit 4b850b0, 2019).

    Steps, as that tool performs them:

    1. Both trajectories are moved to the first predicted frame f: ``P <- inv(P_f) P``,
       ``G <- inv(G_f) G`` (matrix inverse).
    2. Alignment on the positions of the predicted frames: ``"scale"`` is the least-squares scale
       ``Σ x·y / Σ x·x``; ``"scale_7dof"`` the Umeyama Sim(3) scale only;
       ``"6dof"`` / ``"7dof"`` the Umeyama SE(3) / Sim(3) transform (translations scaled, then ``T P``).
    3. t_rel, r_rel: :func:`~movo.metrics.kitti_errors` (devkit segments, arccos angle) on the result.
    4. ATE: ``sqrt(mean |g_i - p_i|^2)`` over the predicted frames, after steps 1-2.
    5. RPE: mean over consecutive predicted frames i, i+1 of ``|t_E|`` and of the arccos angle of
       ``E = inv(inv(G_i) G_(i+1)) inv(P_i) P_(i+1)`` (matrix inverses) -- a mean, not evo's RMSE, and
       with kitti-odom-eval's inverse and angle.

    **Convention:** poses ``T_w_c``. kitti-odom-eval moves only the ground-truth frames that have a
    prediction in step 1 and accumulates path lengths over all frames, which makes its segment lengths
    wrong when predictions have gaps *inside* the sequence; here every ground-truth frame is moved (the
    same numbers whenever the predicted frames are contiguous, as in its examples).

    Args:
        gt: (N, 4, 4) ground truth for frames 0..N-1, or a KITTI :class:`~movo.metrics.Trajectory` with
            every frame 0..N-1.
        pred: (M, 4, 4) estimate, or a KITTI :class:`~movo.metrics.Trajectory` (12 or 13 columns): two
            trajectories are paired by frame id, as ``movo eval --protocol kitti-odom-eval`` pairs them.
        frames: (M,) frame of each ``pred`` row (13-column files); ``None`` when M = N. Arrays only.
        align: kitti-odom-eval's ``"none"``, ``"scale"``, ``"scale_7dof"``, ``"6dof"``, ``"7dof"``, or the
            aliases ``"origin"`` (= none: the tool always starts both at the first predicted frame),
            ``"se3"`` (= 6dof) and ``"sim3"`` (= 7dof).

    Returns:
        :class:`KittiOdomEvalResult` with the numbers ``eval_odom.py`` prints.

    Example:
        >>> t = np.eye(4)[None].repeat(301, 0); t[:, 2, 3] = np.arange(301.0)
        >>> t[:, 0, 3] = 5 * np.sin(np.arange(301) / 50)  # a gentle slalom (a line has no Umeyama rotation)
        >>> p = t.copy(); p[:, :3, 3] *= 0.5  # a monocular estimate at half scale
        >>> r = kitti_odom_eval(t, p, align="7dof")
        >>> round(r.scale, 9), round(r.t_rel, 9), round(r.ate, 9)
        (2.0, 0.0, 0.0)
    """
    if align not in KITTI_ODOM_EVAL_ALIGNMENTS:
        raise ValueError(f"align must be one of {sorted(KITTI_ODOM_EVAL_ALIGNMENTS)}, got {align!r}")
    mode = KITTI_ODOM_EVAL_ALIGNMENTS[align]
    gt, pred, frames, matching = pair_inputs(gt, pred, frames=frames, per_frame=True)
    gt = as_poses(gt, "gt")
    pred = as_poses(pred, "pred")
    if frames is None:
        if len(pred) != len(gt):
            raise ValueError(
                f"gt has {len(gt)} poses and pred {len(pred)}: pass frames= for a partial estimate"
            )
        frames = np.arange(len(gt))
    frames = np.asarray(frames, dtype=np.int64)
    if frames.shape != (len(pred),) or frames.min() < 0 or frames.max() >= len(gt):
        raise ValueError(f"frames must have shape ({len(pred)},) with values in [0, {len(gt) - 1}]")
    first = int(np.argmin(frames))
    pred = np.linalg.inv(pred[first]) @ pred
    gt = np.linalg.inv(gt[frames[first]]) @ gt
    gt_matched = gt[frames]
    scale = 1.0
    if mode == "scale":
        x, y = pred[:, :3, 3], gt_matched[:, :3, 3]
        scale = float(np.sum(x * y) / np.sum(x**2))
        pred[:, :3, 3] *= scale
    elif mode in ("scale_7dof", "6dof", "7dof"):
        rotation, translation, scale = umeyama_alignment(pred[:, :3, 3], gt_matched[:, :3, 3], mode != "6dof")
        pred[:, :3, 3] *= scale
        if mode != "scale_7dof":
            transform = np.eye(4)
            transform[:3, :3] = rotation
            transform[:3, 3] = translation
            pred = transform @ pred
    segments = kitti_errors(gt, pred, frames=frames, lengths=KITTI_LENGTHS, step=10)
    difference = gt_matched[:, :3, 3] - pred[:, :3, 3]
    ate_errors = np.sqrt(np.sum(difference**2, axis=1))
    ate = float(np.sqrt(np.mean(ate_errors**2)))
    # consecutive predicted frames only (the tool looks up frame i + 1 for each predicted i)
    order = np.argsort(frames)
    rows = order[:-1]
    following = order[1:]
    consecutive = frames[following] == frames[rows] + 1
    if not consecutive.all():
        raise ValueError("kitti-odom-eval's RPE needs the predicted frames to be consecutive")
    gt_rel = np.linalg.inv(gt_matched[rows]) @ gt_matched[following]
    pred_rel = np.linalg.inv(pred[rows]) @ pred[following]
    error = np.linalg.inv(gt_rel) @ pred_rel
    rpe_translation_errors = np.sqrt(np.sum(error[:, :3, 3] ** 2, axis=1))
    rpe_rotation = rotation_angle(error[:, :3, :3], "arccos")
    rpe_trans = float(np.mean(rpe_translation_errors))
    rpe_rot = float(np.mean(rpe_rotation) * 180.0 / np.pi)
    return KittiOdomEvalResult(
        t_rel=segments.t_rel,
        r_rel=segments.r_rel,
        ate=ate,
        rpe_trans=rpe_trans,
        rpe_rot=rpe_rot,
        segments=segments,
        align=mode,
        scale=scale,
        gt_moved=gt,
        aligned=pred,
        ate_errors=ate_errors,
        rpe_translation_errors=rpe_translation_errors,
        rpe_rotation_errors=rpe_rotation * 180.0 / np.pi,
        matching=matching,
    )
