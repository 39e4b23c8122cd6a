"""One evaluation protocol applied to pairs of trajectories: what ``movo eval`` computes, prints and saves.

Two protocols:

- ``"movo"``: KITTI devkit t_rel / r_rel and the authors' RMSE variant (on the scale-aligned estimate),
  evo's APE (ATE) and RPE with the chosen alignment.
- ``"kitti-odom-eval"``: the whole of kitti-odom-eval's ``eval_odom.py`` (:func:`kitti_odom_eval`), for
  numbers comparable with papers that used it, plus the RMSE variant on its aligned estimate.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from movo.metrics._inputs import pair_inputs
from movo.metrics.association import ASSOCIATIONS, DEFAULT_MAX_DIFFERENCE, Matching
from movo.metrics.errors import AbsoluteTrajectoryError, ErrorStatistics, RelativePoseError, ate, rpe
from movo.metrics.kitti import (
    KITTI_LENGTHS,
    KittiErrors,
    KittiRMSE,
    kitti_errors,
    kitti_rmse,
    pool_kitti_errors,
)
from movo.metrics.kitti_odom_eval import kitti_odom_eval
from movo.metrics.trajectory import Trajectory

__all__ = ["PROTOCOLS", "EvaluationSettings", "SequenceResult", "evaluate_sequence", "pool_results"]

PROTOCOLS: tuple[str, ...] = ("movo", "kitti-odom-eval")

#: movo alignment name -> kitti-odom-eval's name (its "scale" is a least-squares scale: "scale_lsq").
_TO_KITTI_ODOM_EVAL = {"none": "none", "origin": "none", "se3": "6dof", "sim3": "7dof", "scale": "scale_7dof",
                       "scale_lsq": "scale"}  # fmt: skip

_ALIGN_TEXT = {
    "none": "none",
    "origin": "origin: first estimated pose onto the first ground-truth pose (evo --align_origin)",
    "se3": "SE(3) Umeyama on matched positions (evo -a)",
    "sim3": "Sim(3) Umeyama on matched positions (evo -a -s)",
    "scale": "scale only, the Umeyama Sim(3) scale (evo -s)",
    "scale_lsq": "scale only, least squares sum(x.y)/sum(x.x) (kitti-odom-eval --align scale)",
}


@dataclass
class EvaluationSettings:
    """The protocol of one ``movo eval`` run.

    ``association`` is the timestamp rule (``"unique"`` or ``"evo"``, see
    :func:`~movo.metrics.associate_timestamps`); ``max_difference`` ``None`` becomes its default
    (0.02 s or 0.01 s).
    """

    protocol: str = "movo"
    align: str = "none"
    lengths: tuple[float, ...] = KITTI_LENGTHS
    step: int = 10
    delta: float = 1
    delta_unit: str = "frames"
    all_pairs: bool = False
    max_difference: float | None = None
    kitti_metrics: bool = True
    association: str = "unique"

    def __post_init__(self) -> None:
        if self.protocol not in PROTOCOLS:
            raise ValueError(f"protocol must be one of {PROTOCOLS}, got {self.protocol!r}")
        if self.association not in ASSOCIATIONS:
            raise ValueError(f"association must be one of {ASSOCIATIONS}, got {self.association!r}")
        if self.max_difference is None:
            self.max_difference = DEFAULT_MAX_DIFFERENCE[self.association]
        allowed = tuple(_ALIGN_TEXT) if self.protocol == "kitti-odom-eval" else tuple(_ALIGN_TEXT)[:-1]
        if self.align not in allowed:
            raise ValueError(
                f"align must be one of {allowed} for protocol {self.protocol!r}, got {self.align!r}"
            )
        if self.delta_unit not in ("frames", "m", "s"):
            raise ValueError(f"delta_unit must be 'frames', 'm' or 's', got {self.delta_unit!r}")
        self.lengths = tuple(float(x) for x in self.lengths)
        if self.protocol == "kitti-odom-eval" and (
            self.lengths != KITTI_LENGTHS
            or self.step != 10
            or (self.delta, self.delta_unit, self.all_pairs) != (1, "frames", False)
        ):
            raise ValueError(
                "protocol kitti-odom-eval has fixed lengths 100..800 m, step 10 and 1-frame RPE: "
                "drop --lengths, --step, --delta, --delta-unit and --all-pairs"
            )

    def describe(self) -> list[str]:
        """The protocol as printed above the results."""
        lengths = ", ".join(f"{x:g}" for x in self.lengths)
        lines = [f"protocol: {self.protocol}"]
        if self.protocol == "kitti-odom-eval":
            lines += [
                f"alignment: {_TO_KITTI_ODOM_EVAL[self.align]} (kitti-odom-eval --align), after moving both "
                "trajectories to the first estimated frame",
                f"t_rel, r_rel: KITTI devkit segments of {lengths} m starting every 10 frames, ending at the "
                "first frame beyond start + length; mean over segments of |t_err|/L (%) and arccos "
                "angle/L (deg/100 m)",
                "RMSE_t, RMSE_r: per-length RMS of the same errors from every start frame, mean over lengths "
                "(SamsungLabs/odometry), on the aligned estimate",
                "ATE: RMSE of position errors over the estimated frames (kitti-odom-eval)",
                "RPE: MEAN over consecutive frames of |t_E| (m) and arccos angle of R_E (deg), "
                "E = inv(inv(G_i) G_i+1) inv(P_i) P_i+1 (kitti-odom-eval)",
            ]
        else:
            pairs = "all pairs" if self.all_pairs else "consecutive pairs"
            lines += [f"alignment: {_ALIGN_TEXT[self.align]}"]
            if self.kitti_metrics:
                lines += [
                    f"t_rel, r_rel: KITTI devkit segments of {lengths} m starting every {self.step} frames, "
                    "ending at the first frame beyond start + length; mean over segments of |t_err|/L (%) "
                    "and arccos angle/L (deg/100 m); only the alignment's scale applies",
                    "RMSE_t, RMSE_r: per-length RMS of the same errors from every start frame, mean over "
                    "lengths (SamsungLabs/odometry)",
                ]
            if self.delta_unit == "s":
                rpe_line = (
                    f"RPE: RMSE over pairs {self.delta:g} s apart of |t_E| (m) and SO(3)-log angle of R_E "
                    f"(deg), per {self.delta:g} s (m/s and deg/s at 1 s), "
                    "E = inv(inv(G_i) G_j) inv(P_i) P_j; pairs from every estimated pose i to the one "
                    "nearest t_i + delta, dropped when that is the last (TUM evaluate_rpe.py --fixed_delta)"
                )
            else:
                rpe_line = (
                    f"RPE: RMSE over {pairs} at delta = {self.delta:g} {self.delta_unit} of |t_E| (m) and "
                    "SO(3)-log angle of R_E (deg), E = inv(inv(G_i) G_j) inv(P_i) P_j (evo RPE)"
                )
            lines += ["ATE: RMSE of position errors after alignment (evo APE, translation part)", rpe_line]
        if self.association == "evo":
            rule = (
                f"nearest timestamp within {self.max_difference:g} s (<=) for each pose of the shorter "
                "trajectory, rows of the longer may repeat (evo associate_trajectories)"
            )
        else:
            rule = (
                f"timestamps within {self.max_difference:g} s (<), closest pairs first, each row once "
                "(TUM associate.py)"
            )
        lines += [
            f"association: equal frame ids (KITTI) or {rule} (TUM)",
            "pooled: t_rel/r_rel over all segments (devkit stats.txt), RMSE variant mean over sequences, "
            "ATE/RPE over all poses/pairs",
        ]
        return lines


@dataclass(repr=False)
class SequenceResult:
    """Everything computed for one sequence.

    ``rpe_statistic`` says which statistic the headline RPE is: ``"rmse"`` (evo) or ``"mean"``
    (kitti-odom-eval).
    """

    name: str
    matching: Matching
    kitti: KittiErrors | None
    rmse: KittiRMSE | None
    ate: ErrorStatistics
    ate_rotation: ErrorStatistics | None
    rpe_translation: ErrorStatistics
    rpe_rotation: ErrorStatistics
    scale: float
    gt_positions: np.ndarray = field(repr=False)
    aligned_positions: np.ndarray = field(repr=False)
    ate_errors: np.ndarray = field(repr=False)
    rpe_translation_errors: np.ndarray = field(repr=False)
    rpe_rotation_errors: np.ndarray = field(repr=False)
    rpe_statistic: str = "rmse"

    def __repr__(self) -> str:
        numbers = ", ".join(f"{k}={v:.6g}" for k, v in self.headline().items())
        return f"SequenceResult({self.name!r}, {self.matching.num_matched} poses matched, {numbers})"

    def headline(self) -> dict[str, float]:
        """The numbers of the printed table."""
        nan = float("nan")
        return {
            "t_rel": self.kitti.t_rel if self.kitti else nan,
            "r_rel": self.kitti.r_rel if self.kitti else nan,
            "rmse_t": self.rmse.rmse_t if self.rmse else nan,
            "rmse_r": self.rmse.rmse_r if self.rmse else nan,
            "ate": self.ate.rmse,
            "rpe_t": getattr(self.rpe_translation, self.rpe_statistic),
            "rpe_r": getattr(self.rpe_rotation, self.rpe_statistic),
        }

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready numbers of this sequence."""
        out: dict[str, Any] = {
            "poses_gt": self.matching.num_gt,
            "poses_pred": self.matching.num_pred,
            "poses_matched": self.matching.num_matched,
            "matching": self.matching.report(),
            "scale": self.scale,
            "ate_m": self.ate.as_dict(),
            "rpe_translation_m": self.rpe_translation.as_dict(),
            "rpe_rotation_deg": self.rpe_rotation.as_dict(),
            "rpe_headline_statistic": self.rpe_statistic,
        }
        if self.ate_rotation is not None:
            out["ape_rotation_deg"] = self.ate_rotation.as_dict()
        if self.kitti is not None:
            out["t_rel_percent"] = self.kitti.t_rel
            out["r_rel_deg_per_100m"] = self.kitti.r_rel
            out["num_segments"] = self.kitti.num_segments
            out["per_length"] = {
                f"{length:g}": {"t_rel_percent": t, "r_rel_deg_per_100m": r, "num_segments": n}
                for length, (t, r, n) in self.kitti.per_length().items()
            }
        if self.rmse is not None:
            out["rmse_t_percent"] = self.rmse.rmse_t
            out["rmse_r_deg_per_100m"] = self.rmse.rmse_r
        return out


def evaluate_sequence(
    name: str, gt: Trajectory, pred: Trajectory, settings: EvaluationSettings
) -> SequenceResult:
    """Match, align and evaluate one sequence under ``settings``.

    Args:
        name: the sequence name (for messages).
        gt: the ground truth; for KITTI metrics one pose per frame, in frame order.
        pred: the estimate.
        settings: the protocol.

    Raises:
        ValueError: when fewer than 2 poses match, or kitti-odom-eval's protocol gets TUM files.
    """
    if settings.protocol == "kitti-odom-eval" and gt.frames is None:
        raise ValueError(f"sequence {name}: protocol kitti-odom-eval needs KITTI files (frame ids)")
    _, pred_m, _, matching = pair_inputs(
        gt,
        pred,
        per_frame=gt.frames is not None,
        max_difference=settings.max_difference,
        association=settings.association,
        name=name,
    )
    gt_m = gt.poses[matching.gt_index]
    if settings.protocol == "kitti-odom-eval":
        frames = matching.gt_index
        result = kitti_odom_eval(gt.poses, pred_m, frames=frames, align=_TO_KITTI_ODOM_EVAL[settings.align])
        return SequenceResult(
            name=name,
            matching=matching,
            kitti=result.segments,
            rmse=kitti_rmse(result.gt_moved, result.aligned, frames=frames, lengths=settings.lengths),
            ate=ErrorStatistics.from_errors(result.ate_errors),
            ate_rotation=None,
            rpe_translation=ErrorStatistics.from_errors(result.rpe_translation_errors),
            rpe_rotation=ErrorStatistics.from_errors(result.rpe_rotation_errors),
            scale=result.scale,
            gt_positions=result.gt_moved[frames, :3, 3],
            aligned_positions=result.aligned[:, :3, 3],
            ate_errors=result.ate_errors,
            rpe_translation_errors=result.rpe_translation_errors,
            rpe_rotation_errors=result.rpe_rotation_errors,
            rpe_statistic="mean",
        )
    ate_result: AbsoluteTrajectoryError = ate(gt_m, pred_m, settings.align)
    timestamps = None
    if settings.delta_unit == "s":
        if pred.timestamps is None:
            raise ValueError(
                f"sequence {name}: an RPE delta in seconds needs timestamps (TUM files); {pred.path} has "
                "frame ids"
            )
        timestamps = pred.timestamps[matching.pred_index]
    rpe_result: RelativePoseError = rpe(
        gt_m,
        pred_m,
        settings.delta,
        settings.delta_unit,
        all_pairs=settings.all_pairs,
        align=settings.align,
        timestamps=timestamps,
    )
    kitti = rmse = None
    if settings.kitti_metrics and gt.frames is not None:
        # segment errors ignore rigid motion of the estimate; only the alignment's scale matters
        scaled = pred_m.copy()
        scaled[:, :3, 3] *= ate_result.scale
        kitti = kitti_errors(
            gt.poses, scaled, frames=matching.gt_index, lengths=settings.lengths, step=settings.step
        )
        rmse = kitti_rmse(gt.poses, scaled, frames=matching.gt_index, lengths=settings.lengths)
    return SequenceResult(
        name=name,
        matching=matching,
        kitti=kitti,
        rmse=rmse,
        ate=ate_result.translation,
        ate_rotation=ate_result.rotation,
        rpe_translation=rpe_result.translation,
        rpe_rotation=rpe_result.rotation,
        scale=ate_result.scale,
        gt_positions=gt_m[:, :3, 3],
        aligned_positions=ate_result.aligned[:, :3, 3],
        ate_errors=ate_result.translation_errors,
        rpe_translation_errors=rpe_result.translation_errors,
        rpe_rotation_errors=rpe_result.rotation_errors,
    )


def pool_results(results: list[SequenceResult]) -> dict[str, Any]:
    """Pooled numbers over sequences (see :meth:`EvaluationSettings.describe`).

    Returns:
        ``{"headline": {...}, "kitti": KittiErrors | None, ...}``: t_rel / r_rel over all segments,
        the RMSE variant averaged over sequences, ATE / RPE statistics over all poses / pairs.
    """
    if not results:
        raise ValueError("no results to pool")
    nan = float("nan")
    with_kitti = {r.name: r.kitti for r in results if r.kitti is not None}
    pooled_kitti = pool_kitti_errors(with_kitti) if with_kitti else None
    rmse = [r.rmse for r in results if r.rmse is not None and r.rmse.per_length]
    ate_stats = ErrorStatistics.from_errors(np.concatenate([r.ate_errors for r in results]))
    rpe_t = ErrorStatistics.from_errors(np.concatenate([r.rpe_translation_errors for r in results]))
    rpe_r = ErrorStatistics.from_errors(np.concatenate([r.rpe_rotation_errors for r in results]))
    statistic = results[0].rpe_statistic
    return {
        "headline": {
            "t_rel": pooled_kitti.t_rel if pooled_kitti else nan,
            "r_rel": pooled_kitti.r_rel if pooled_kitti else nan,
            "rmse_t": float(np.mean([x.rmse_t for x in rmse])) if rmse else nan,
            "rmse_r": float(np.mean([x.rmse_r for x in rmse])) if rmse else nan,
            "ate": ate_stats.rmse,
            "rpe_t": getattr(rpe_t, statistic),
            "rpe_r": getattr(rpe_r, statistic),
        },
        "num_segments": pooled_kitti.num_segments if pooled_kitti else 0,
        "poses_matched": int(sum(r.matching.num_matched for r in results)),
        "ate_m": ate_stats.as_dict(),
        "rpe_translation_m": rpe_t.as_dict(),
        "rpe_rotation_deg": rpe_r.as_dict(),
        "kitti": pooled_kitti,
    }
