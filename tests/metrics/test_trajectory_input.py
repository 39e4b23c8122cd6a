"""The metric functions take what ``read_trajectory`` returns and pair it themselves, as ``movo eval`` does:
the numbers equal those of hand-matched arrays and those the reference tools printed."""

from __future__ import annotations

import numpy as np
import pytest

from movo.metrics import (
    Trajectory,
    associate_timestamps,
    ate,
    kitti_errors,
    kitti_odom_eval,
    kitti_rmse,
    read_trajectory,
    rpe,
    write_trajectory,
)
from movo.metrics.evaluation import EvaluationSettings, evaluate_sequence

from ._reference import estimate, gt, reference_values


def tum_pair(data_root, tmp_path, seq: str = "09", extra: int = 3) -> tuple[Trajectory, Trajectory]:
    """kitti-odom-eval's example_1 as TUM files: ground truth at 10 Hz, the estimate's stamps jittered by up
    to 4 ms, plus ``extra`` estimated poses long before the ground truth starts (to be dropped)."""
    g, e = gt(data_root, seq), estimate(data_root, "example_1", seq)
    stamps = 1000.0 + 0.1 * np.arange(len(g))
    jitter = np.random.default_rng(0).uniform(-0.004, 0.004, len(g))
    write_trajectory(tmp_path / "gt.txt", g.poses, format="tum", timestamps=stamps)
    poses = np.concatenate([np.eye(4)[None].repeat(extra, 0), e.poses])
    times = np.concatenate([900.0 + np.arange(extra), stamps + jitter])
    write_trajectory(tmp_path / "est.txt", poses, format="tum", timestamps=times)
    return read_trajectory(tmp_path / "gt.txt"), read_trajectory(tmp_path / "est.txt")


def test_kitti_metrics_of_trajectories_equal_the_hand_matched_arrays(data_root):
    g, e = gt(data_root, "09"), estimate(data_root, "example_0", "09")  # 13 columns: frames 2..1590
    by_hand = kitti_errors(g.poses, e.poses, frames=e.frames)
    result = kitti_errors(g, e)
    for name in ("first_frame", "last_frame", "length", "t_err", "r_err"):
        np.testing.assert_array_equal(getattr(result, name), getattr(by_hand, name))
    assert result.matching.num_matched == 1589 and by_hand.matching is None
    assert "dropped 2 of 1591 ground-truth and 0 of 1589 estimated" in result.matching.report()
    rmse, rmse_by_hand = kitti_rmse(g, e), kitti_rmse(g.poses, e.poses, frames=e.frames)
    assert rmse.per_length == rmse_by_hand.per_length and rmse.matching.num_matched == 1589
    koe, koe_by_hand = (
        kitti_odom_eval(g, e, align="7dof"),
        kitti_odom_eval(g.poses, e.poses, frames=e.frames, align="7dof"),
    )
    for name in ("t_rel", "r_rel", "ate", "rpe_trans", "rpe_rot", "scale"):
        assert getattr(koe, name) == getattr(koe_by_hand, name), name
    matched = g.poses[e.frames]
    for align in ("none", "se3", "sim3"):
        np.testing.assert_array_equal(
            ate(g, e, align).translation_errors, ate(matched, e.poses, align).translation_errors
        )
    pairs = rpe(g, e, 10, "m", align="sim3")
    pairs_by_hand = rpe(matched, e.poses, 10, "m", align="sim3")
    np.testing.assert_array_equal(pairs.translation_errors, pairs_by_hand.translation_errors)
    np.testing.assert_array_equal(pairs.rotation_errors, pairs_by_hand.rotation_errors)


@pytest.mark.parametrize("association", ["unique", "evo"])
def test_tum_metrics_of_trajectories_equal_the_hand_matched_arrays(data_root, tmp_path, association):
    g, e = tum_pair(data_root, tmp_path)
    g, e = g.subset(np.arange(0, len(g), 2)), e.subset(np.arange(1, len(e)))  # 5 Hz against 10 Hz
    m = associate_timestamps(g.timestamps, e.timestamps, 0.06, method=association)
    gt_m, pred_m = g.poses[m.gt_index], e.poses[m.pred_index]
    result = ate(g, e, "sim3", max_difference=0.06, association=association)
    np.testing.assert_array_equal(result.translation_errors, ate(gt_m, pred_m, "sim3").translation_errors)
    np.testing.assert_array_equal(result.matching.pred_index, m.pred_index)
    pairs = rpe(g, e, 1, max_difference=0.06, association=association)
    np.testing.assert_array_equal(pairs.translation_errors, rpe(gt_m, pred_m, 1).translation_errors)
    # movo eval's own path (evaluate_sequence) gives the same numbers
    settings = EvaluationSettings(align="sim3", max_difference=0.06, association=association)
    assert evaluate_sequence("09", g, e, settings).ate.rmse == result.rmse


@pytest.mark.parametrize("seq", ["09", "10"])
def test_kitti_trajectories_give_the_reference_tools_numbers(data_root, seq):
    values = reference_values(data_root)
    g = gt(data_root, seq)
    # kitti-odom-eval's README: example_0 (13 columns, frames missing), --align 7dof
    ref = values["kitti_odom_eval"]["example_0"]["align=7dof"][seq]
    result = kitti_odom_eval(g, estimate(data_root, "example_0", seq), align="7dof")
    assert result.t_rel == pytest.approx(ref["t_rel_percent"], rel=1e-9)
    assert result.r_rel == pytest.approx(ref["r_rel_deg_per_100m"], rel=1e-9)
    assert result.ate == pytest.approx(ref["ate_rmse_m"], rel=1e-9)
    assert result.rpe_trans == pytest.approx(ref["rpe_trans_mean_m_1frame"], rel=1e-9)
    assert result.rpe_rot == pytest.approx(ref["rpe_rot_mean_deg_1frame"], rel=1e-9)
    # example_1: kitti-odom-eval without alignment, evo_ape -a -s, evo_rpe
    e = estimate(data_root, "example_1", seq)
    ref = values["kitti_odom_eval"]["example_1"]["align=none"][seq]
    segments = kitti_errors(g, e)
    assert segments.t_rel == pytest.approx(ref["t_rel_percent"], rel=1e-9)
    assert segments.r_rel == pytest.approx(ref["r_rel_deg_per_100m"], rel=1e-9)
    assert ate(g, e, "sim3").rmse == pytest.approx(values["evo"][f"ex1_{seq}_ape_sim3"]["rmse"], rel=1e-9)
    assert rpe(g, e).translation.rmse == pytest.approx(values["evo"][f"ex1_{seq}_rpe_t_1f"]["rmse"], rel=1e-9)


APE = {
    "ape_none": "none",
    "ape_origin": "origin",
    "ape_se3": "se3",
    "ape_sim3": "sim3",
    "ape_scaleonly": "scale",
}
RPE = {
    "rpe_t_1f": (dict(), "translation"),
    "rpe_r_1f": (dict(), "rotation"),
    "rpe_t_10m": (dict(delta=10, unit="m"), "translation"),
    "rpe_t_1f_sim3": (dict(align="sim3"), "translation"),
    "rpe_r_100m_all": (dict(delta=100, unit="m", all_pairs=True), "rotation"),
}


@pytest.mark.parametrize("association", ["unique", "evo"])
def test_tum_trajectories_give_evo_numbers(data_root, tmp_path, association):
    """evo's numbers for kitti-odom-eval's example_1 seq 09, through TUM files with jittered timestamps.

    Positions are written with 17 digits, so the ATE is evo's to 1e-9 (origin alignment uses the rotation,
    which a TUM file stores as a quaternion of the 7-digit matrix); RPE uses rotations: 1e-6."""
    values = reference_values(data_root)["evo"]
    g, e = tum_pair(data_root, tmp_path)
    for case, align in APE.items():
        result = ate(g, e, align, association=association)
        assert result.matching.num_matched == 1591 and result.matching.num_pred == 1594
        assert result.rmse == pytest.approx(values[f"ex1_09_{case}"]["rmse"], rel=1e-9), case
    for case, (kwargs, part) in RPE.items():
        statistics = getattr(rpe(g, e, association=association, **kwargs), part)
        assert statistics.n == values[f"ex1_09_{case}"]["n"]
        assert statistics.rmse == pytest.approx(values[f"ex1_09_{case}"]["rmse"], rel=1e-6), case


def test_trajectory_input_errors_are_clear(data_root, tmp_path):
    g, e0 = gt(data_root, "09"), estimate(data_root, "example_0", "09")
    with pytest.raises(TypeError, match="both be Trajectory objects .* got Trajectory and ndarray"):
        kitti_errors(g, e0.poses)
    with pytest.raises(TypeError, match="got ndarray and Trajectory"):
        ate(g.poses, e0)
    with pytest.raises(ValueError, match="frames= is for pose arrays"):
        kitti_errors(g, e0, frames=e0.frames)
    with pytest.raises(ValueError, match="must have every frame 0..N-1"):
        kitti_rmse(e0, e0)  # frames start at 2
    assert ate(e0, e0).rmse == 0.0  # ATE needs no frame 0
    tum_gt, tum_est = tum_pair(data_root, tmp_path)
    with pytest.raises(ValueError, match="KITTI segment metrics need frame ids"):
        kitti_odom_eval(tum_gt, tum_est)
    with pytest.raises(ValueError, match="one has frame ids, the other timestamps"):
        rpe(g, tum_est)
    far = tum_est.subset(np.arange(3))  # the 3 poses before the ground truth starts
    with pytest.raises(ValueError, match=r"0 poses matched .* at least 2 are needed"):
        ate(tum_gt, far)


def test_result_reprs_are_short_summaries(data_root):
    g, e = gt(data_root, "09"), estimate(data_root, "example_1", "09")
    settings = EvaluationSettings(align="sim3")
    objects = {
        "Trajectory(format='kitti', poses (1591, 4, 4), frames 0..1590": g,
        "KittiErrors(t_rel=2.60684 %, r_rel=0.287707 deg/100m, num_segments=958": kitti_errors(g, e),
        "KittiRMSE(rmse_t=2.95363 %, rmse_r=0.299324 deg/100m, 8 lengths": kitti_rmse(g, e),
        "KittiOdomEvalResult(t_rel=2.52754 %": kitti_odom_eval(g, e, align="7dof"),
        "AbsoluteTrajectoryError(rmse=10.7295 m": ate(g, e, "sim3"),
        "RelativePoseError(translation rmse=0.0747734 m": rpe(g, e),
        "Matching(1591 pairs of 1591 ground-truth and 1591 estimated poses, by equal frame ids)": ate(
            g, e
        ).matching,
        "SequenceResult('09', 1591 poses matched, t_rel=2.52754": evaluate_sequence("09", g, e, settings),
    }
    for start, value in objects.items():
        text = repr(value)
        assert text.startswith(start), text
        assert len(text) < 300 and "array(" not in text and "\n" not in text, text
    assert "(958,)" in repr(objects["KittiErrors(t_rel=2.60684 %, r_rel=0.287707 deg/100m, num_segments=958"])
