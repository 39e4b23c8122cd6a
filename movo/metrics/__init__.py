"""Trajectory metrics users publish: file I/O, association, alignment, KITTI t_rel / r_rel, ATE and RPE.

Every function names the reference tool whose definition it follows (the KITTI odometry devkit,
kitti-odom-eval, evo / the TUM RGB-D tools, the paper authors' code) and reproduces its numbers in float64.
``movo eval`` (``movo.metrics.cli``) prints them for trajectory files; :func:`sequence_metrics` is the
dictionary training and the experiment tables report.
"""

from movo.metrics.alignment import ALIGNMENTS, align_trajectory, umeyama_alignment
from movo.metrics.association import (
    ASSOCIATIONS,
    DEFAULT_MAX_DIFFERENCE,
    Matching,
    associate_timestamps,
    match_frames,
    match_trajectories,
)
from movo.metrics.comparison import OdometryScores, score_odometry
from movo.metrics.errors import (
    AbsoluteTrajectoryError,
    ErrorStatistics,
    RelativePoseError,
    ate,
    rpe,
    rpe_pairs,
)
from movo.metrics.kitti import (
    KITTI_LENGTHS,
    KittiErrors,
    KittiRMSE,
    kitti_errors,
    kitti_rmse,
    kitti_segments,
    pool_kitti_errors,
    trajectory_distances,
)
from movo.metrics.kitti_odom_eval import KittiOdomEvalResult, kitti_odom_eval
from movo.metrics.sequence import sequence_metrics
from movo.metrics.trajectory import (
    Trajectory,
    TrajectoryFileError,
    TrajectoryFileWarning,
    read_trajectory,
    write_trajectory,
)

__all__ = [
    "ALIGNMENTS",
    "ASSOCIATIONS",
    "DEFAULT_MAX_DIFFERENCE",
    "KITTI_LENGTHS",
    "AbsoluteTrajectoryError",
    "ErrorStatistics",
    "KittiErrors",
    "KittiOdomEvalResult",
    "KittiRMSE",
    "Matching",
    "OdometryScores",
    "RelativePoseError",
    "Trajectory",
    "TrajectoryFileError",
    "TrajectoryFileWarning",
    "align_trajectory",
    "associate_timestamps",
    "ate",
    "kitti_errors",
    "kitti_odom_eval",
    "kitti_rmse",
    "kitti_segments",
    "match_frames",
    "match_trajectories",
    "pool_kitti_errors",
    "read_trajectory",
    "rpe",
    "rpe_pairs",
    "score_odometry",
    "sequence_metrics",
    "trajectory_distances",
    "umeyama_alignment",
    "write_trajectory",
]
