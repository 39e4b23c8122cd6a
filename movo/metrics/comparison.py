"""The scores of an odometry comparison: every method's trajectory against the ground truth by one function.

``benchmarks/bench_peers.py`` scores movo's methods and other tools with :func:`score_odometry`, so that
the rows of its table differ only in the trajectories. For TUM RGB-D it is called twice: against the
motion-capture file itself (each frame paired with the mocap pose nearest in time, within 0.02 s, by TUM
``associate.py``'s rule) and against the ground truth interpolated at the frame times (what
``movo odometry`` writes to ``ground_truth/`` and scores in ``metrics.json``).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from movo.metrics.evaluation import EvaluationSettings, evaluate_sequence
from movo.metrics.trajectory import Trajectory

__all__ = ["OdometryScores", "score_odometry"]


@dataclass(frozen=True)
class OdometryScores:
    """One row of an odometry comparison.

    Attributes:
        ate: RMSE of the positions after the alignment (m).
        rpe_t: RMSE over consecutive matched frames of the relative translation error (m).
        rpe_r: the same of the relative rotation error (deg).
        rpe_t_per_second: RMSE of the translation error over pairs ``seconds`` apart (TUM
            ``evaluate_rpe.py``'s pairs), per that time (m/s for 1 s); NaN without timestamps.
        rpe_r_per_second: the same of the rotation error (deg/s for 1 s); NaN without timestamps.
        matched: poses paired with the ground truth.
        pairs_per_second: pairs of the per-second RPE (0 without timestamps).
    """

    ate: float
    rpe_t: float
    rpe_r: float
    rpe_t_per_second: float
    rpe_r_per_second: float
    matched: int
    pairs_per_second: int

    def as_dict(self) -> dict[str, float | int]:
        return asdict(self)


def score_odometry(
    estimate: Trajectory,
    ground_truth: Trajectory,
    *,
    align: str = "se3",
    seconds: float = 1.0,
    max_difference: float = 0.02,
) -> OdometryScores:
    """Score one estimated trajectory: ATE, RPE over one frame, and RPE over ``seconds`` where it has times.

    **Convention:** poses are ``T_w_c``. Trajectories with timestamps are paired by TUM ``associate.py``'s
    rule (closest pairs first, each pose once, ``|dt| < max_difference``); with frame ids by equal ids.
    The ATE is taken after ``align`` (``"se3"``: the rigid Umeyama fit of the matched positions, evo's
    ``-a``); the RPE uses no alignment but its scale (none for ``"se3"``). "One frame" means consecutive
    matched poses. The per-second RPE pairs every matched estimated pose with the one nearest ``seconds``
    later (:func:`~movo.metrics.rpe_pairs` with ``unit="s"``), its errors divided by ``seconds``. An
    estimate that never moves (every position equal) has no direction to align: its best rigid (or
    similarity) fit puts it on the centroid of the matched ground truth, and its ATE is the RMS distance
    of the ground-truth positions from that centroid.

    Args:
        estimate: the method's trajectory.
        ground_truth: the reference (a TUM mocap file, its interpolation at the frame times, or KITTI
            poses).
        align: ``"none"``, ``"origin"``, ``"se3"`` or ``"sim3"``.
        seconds: the time between the poses of the per-second RPE.
        max_difference: the timestamp association tolerance (s).

    Returns:
        :class:`OdometryScores`.

    Example:
        >>> import numpy as np
        >>> gt = np.eye(4)[None].repeat(31, 0); gt[:, 0, 3] = np.linspace(0, 3, 31)  # 1 m/s along x
        >>> est = gt.copy(); est[:, 0, 3] *= 1.05  # 5 % too fast
        >>> stamps = np.arange(31) / 10
        >>> scores = score_odometry(Trajectory(est, timestamps=stamps), Trajectory(gt, timestamps=stamps),
        ...                         align="none")
        >>> round(scores.rpe_t * 1000, 6), round(scores.rpe_t_per_second, 6), scores.pairs_per_second
        (5.0, 0.05, 20)
        >>> still = Trajectory(np.eye(4)[None].repeat(31, 0), timestamps=stamps)
        >>> round(score_odometry(still, Trajectory(gt, timestamps=stamps)).ate, 6)  # std of 0..3 m
        0.894427
    """
    positions = estimate.poses[:, :3, 3]
    still = align in ("se3", "sim3") and bool(np.all(positions == positions[:1]))
    # a standing estimate has no direction to align; its best rigid fit moves it onto the centroid
    settings = dict(align="none" if still else align, max_difference=max_difference, kitti_metrics=False,
                    association="unique")  # fmt: skip
    frame = evaluate_sequence("estimate", ground_truth, estimate, EvaluationSettings(**settings))
    numbers = frame.headline()
    if still:
        spread = frame.gt_positions - frame.gt_positions.mean(axis=0)
        numbers["ate"] = float(np.sqrt(np.mean(np.sum(spread**2, axis=1))))
    rpe_t_s = rpe_r_s = math.nan
    pairs_s = 0
    if estimate.timestamps is not None and ground_truth.timestamps is not None:
        timed = evaluate_sequence(
            "estimate", ground_truth, estimate, EvaluationSettings(delta=seconds, delta_unit="s", **settings)
        )
        pairs_s = timed.rpe_translation.n
        if pairs_s:
            rpe_t_s = timed.rpe_translation.rmse / seconds
            rpe_r_s = timed.rpe_rotation.rmse / seconds
    return OdometryScores(
        ate=numbers["ate"],
        rpe_t=numbers["rpe_t"],
        rpe_r=numbers["rpe_r"],
        rpe_t_per_second=rpe_t_s,
        rpe_r_per_second=rpe_r_s,
        matched=frame.matching.num_matched,
        pairs_per_second=pairs_s,
    )
