"""The metric dictionary of one chained trajectory: what training logs and experiment tables report."""

from __future__ import annotations

import math

import numpy as np

from movo.metrics.errors import ate, rpe
from movo.metrics.kitti import kitti_errors, kitti_rmse

__all__ = ["sequence_metrics"]


def sequence_metrics(gt: np.ndarray, pred: np.ndarray, rpe_delta: int = 1) -> dict[str, float]:
    """KITTI t_rel / r_rel and their RMSE variant, RPE and ATE of one predicted trajectory.

    **Convention:** ``t_rel`` (%) and ``r_rel`` (deg / 100 m): the KITTI devkit over 100..800 m
    sub-sequences (:func:`movo.metrics.kitti_errors`); ``t_rel_rmse`` / ``r_rel_rmse``: the paper
    authors' RMSE variant (:func:`movo.metrics.kitti_rmse`); both NaN when the trajectory is shorter than
    100 m (indoor scenes). ``rpe_t`` (m) / ``rpe_r`` (deg): RMSE of the relative pose error over
    ``rpe_delta`` poses, no alignment (evo's ``evo_rpe``); ``ate`` (m): RMSE of the position error after an
    SE(3) Umeyama alignment, ``ate_sim3`` after Sim(3) (monocular scale), ``ate_none`` with no alignment
    (both trajectories start at the identity); an alignment of a degenerate (straight-line) ground truth
    gives NaN.

    Args:
        gt: (N, 4, 4) ground-truth ``T_w_c``.
        pred: (N, 4, 4) predicted ``T_w_c``, same frames.
        rpe_delta: pose step of the RPE.

    Returns:
        Metric name -> value (float, possibly NaN).

    Example:
        >>> gt = np.eye(4)[None].repeat(3, 0); gt[:, 2, 3] = [0.0, 1.0, 2.0]  # 1 m per frame along z
        >>> pred = gt.copy(); pred[:, 2, 3] *= 2.0  # twice as far
        >>> values = sequence_metrics(gt, pred)
        >>> values["rpe_t"], round(values["ate_none"] ** 2, 12)  # every step 1 m too long; errors 0, 1, 2 m
        (1.0, 1.666666666667)
        >>> values["ate"]  # a straight line has no unique SE(3) alignment
        nan
    """
    kitti = kitti_errors(gt, pred)
    rmse = kitti_rmse(gt, pred)
    values = {
        "t_rel": kitti.t_rel,
        "r_rel": kitti.r_rel,
        "t_rel_rmse": rmse.rmse_t,
        "r_rel_rmse": rmse.rmse_r,
        "rpe_t": math.nan,
        "rpe_r": math.nan,
    }
    if len(gt) > rpe_delta:
        relative = rpe(gt, pred, delta=rpe_delta, unit="frames")
        values["rpe_t"], values["rpe_r"] = relative.translation.rmse, relative.rotation.rmse
    for align, name in (("se3", "ate"), ("sim3", "ate_sim3"), ("none", "ate_none")):
        try:
            values[name] = ate(gt, pred, align=align).translation.rmse
        except ValueError:  # a straight-line ground truth has no unique alignment
            values[name] = math.nan
    return {name: float(value) for name, value in values.items()}
