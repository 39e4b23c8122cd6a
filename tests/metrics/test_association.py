"""Timestamp association: the two rules (TUM ``associate.py``, evo's ``associate_trajectories``) by hand,
and evo's own matching on real TUM RGB-D timestamps when evo is installed."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from movo.metrics import (
    DEFAULT_MAX_DIFFERENCE,
    associate_timestamps,
    ate,
    match_trajectories,
    read_trajectory,
    rpe,
    write_trajectory,
)

TUM = ("real", "tum_rgbd")


def pairs(m) -> list[tuple[int, int]]:
    return list(zip(m.gt_index.tolist(), m.pred_index.tolist()))


def test_convention_evo_accepts_a_difference_equal_to_the_tolerance():
    # 0.5 and 0.25 are exact in binary: |1.5 - 1.0| == 0.5
    assert pairs(associate_timestamps([1.0], [1.5], 0.5, method="evo")) == [(0, 0)]
    assert pairs(associate_timestamps([1.0], [1.5], 0.5, method="unique")) == []


def test_convention_evo_pairs_one_estimate_with_two_ground_truth_rows():
    # the estimate is longer, so the ground truth drives: both its stamps are nearest to 1.002
    m = associate_timestamps([1.0, 1.004], [0.5, 1.002, 1.5], method="evo")
    assert pairs(m) == [(0, 1), (1, 1)]
    assert m.report().endswith("dropped 0 of 2 ground-truth and 2 of 3 estimated poses")
    assert pairs(associate_timestamps([1.0, 1.004], [0.5, 1.002, 1.5], method="unique")) == [(0, 1)]
    # the reverse: the estimate is shorter (or as long) and drives, a ground-truth row is used twice
    assert pairs(associate_timestamps([0.5, 1.002, 1.5], [1.0, 1.004], method="evo")) == [(1, 0), (1, 1)]


def test_convention_evo_takes_the_earlier_of_two_equidistant_stamps_and_the_offset():
    gt = [0.0, 1.0, 2.0, 3.0]
    assert pairs(associate_timestamps(gt, [0.5, 2.25], 0.5, method="evo")) == [(0, 0), (2, 1)]
    # the offset is added to the estimate: 0.75 + 0.25 = 1.0
    assert pairs(associate_timestamps(gt, [0.75, 2.75], 0.01, offset=0.25, method="evo")) == [(1, 0), (3, 1)]
    # stamps more than the tolerance past the last one are not paired with it
    assert pairs(associate_timestamps(gt, [3.25, 3.75], 0.5, method="evo")) == [(3, 0)]


def test_convention_evo_searches_unsorted_stamps_exhaustively():
    gt = [2.0, 0.0, 1.0, 1.0]  # not sorted: nearest by search, the first of equal rows
    assert pairs(associate_timestamps(gt, [0.99, 2.01, 5.0], 0.02, method="evo")) == [(2, 0), (0, 1)]


def test_convention_unique_takes_the_closest_candidates_first():
    # associate.py sorts all candidate pairs by their difference: 0.003 s before 0.012 s
    assert pairs(associate_timestamps([0.0, 0.015], [0.012], method="unique")) == [(1, 0)]
    # 1.01 ~ 1.009 (0.001 s) first; then 1.0 ~ 1.018 (0.018 s) is the only candidate left; sorted by row
    assert pairs(associate_timestamps([1.0, 1.01], [1.009, 1.018], method="unique")) == [(0, 1), (1, 0)]


def test_default_tolerances_and_bad_arguments():
    assert DEFAULT_MAX_DIFFERENCE == {"unique": 0.02, "evo": 0.01}
    assert pairs(associate_timestamps([1.0], [1.015])) == [(0, 0)]  # unique: 0.02 s
    assert pairs(associate_timestamps([1.0], [1.015], method="evo")) == []  # evo: 0.01 s
    assert "within 0.01 s (evo)" in associate_timestamps([1.0], [1.0], method="evo").rule
    with pytest.raises(ValueError, match="method must be one of"):
        associate_timestamps([1.0], [1.0], method="nearest")
    with pytest.raises(ValueError, match="max_difference must be >= 0"):
        associate_timestamps([1.0], [1.0], -1.0)


def stamps(data_root, sequence: str, name: str) -> np.ndarray:
    path = data_root.joinpath(*TUM, sequence, name)
    return np.loadtxt(path, usecols=0, comments="#", dtype=np.float64)


def evo_pairs(sync, trajectory, gt: np.ndarray, pred: np.ndarray, max_diff: float, offset: float):
    """evo's ``associate_trajectories`` on trajectories whose x coordinate is the row number."""

    def labelled(times):
        xyz = np.zeros((len(times), 3))
        xyz[:, 0] = np.arange(len(times))
        quaternion = np.tile([1.0, 0.0, 0.0, 0.0], (len(times), 1))
        return trajectory.PoseTrajectory3D(xyz, quaternion, times)

    try:
        ref, est = sync.associate_trajectories(
            labelled(gt), labelled(pred), max_diff=max_diff, offset_2=offset
        )
    except sync.SyncException:
        return []
    return list(
        zip(ref.positions_xyz[:, 0].astype(int).tolist(), est.positions_xyz[:, 0].astype(int).tolist())
    )


CASES = [
    ("rgbd_dataset_freiburg1_desk_9frames", "groundtruth.txt", "rgb.txt"),
    ("rgbd_dataset_freiburg1_desk_9frames", "rgb.txt", "groundtruth.txt"),
    ("rgbd_dataset_freiburg1_desk_9frames", "rgb.txt", "depth.txt"),
    ("rgbd_dataset_freiburg1_desk_9frames", "depth.txt", "rgb.txt"),
    ("rgbd_dataset_freiburg1_rpy_200frames", "groundtruth.txt", "rgb.txt"),
    ("rgbd_dataset_freiburg1_rpy_200frames", "rgb.txt", "depth.txt"),
]


@pytest.mark.parametrize(("sequence", "gt_file", "pred_file"), CASES)
def test_evo_association_equals_evo_on_real_tum_timestamps(data_root, sequence, gt_file, pred_file):
    sync = pytest.importorskip("evo.core.sync", reason="evo is not installed")
    from evo.core import trajectory

    gt, pred = stamps(data_root, sequence, gt_file), stamps(data_root, sequence, pred_file)
    differs = False
    for max_diff in (0.005, 0.01, 0.02):
        for offset in (0.0, 0.013, -0.02):
            expected = evo_pairs(sync, trajectory, gt, pred, max_diff, offset)
            m = associate_timestamps(gt, pred, max_diff, offset, method="evo")
            assert pairs(m) == expected, (max_diff, offset)
            differs |= sorted(expected) != pairs(associate_timestamps(gt, pred, max_diff, offset))
    if "depth.txt" in (gt_file, pred_file):
        assert differs  # rgb and depth at ~30 Hz: evo reuses stamps where TUM's rule does not
    # unsorted stamps of the longer side: evo's exhaustive search
    rng = np.random.default_rng(0)
    if len(gt) > len(pred):
        gt = gt[rng.permutation(len(gt))]
    else:
        pred = pred[rng.permutation(len(pred))]
    expected = evo_pairs(sync, trajectory, gt, pred, 0.01, 0.0)
    assert pairs(associate_timestamps(gt, pred, method="evo")) == expected


def test_ate_and_rpe_with_evo_association_equal_evo_ape_and_rpe(data_root, tmp_path):
    """A TUM pair of real ground truth (100 Hz) and a noisy estimate at the rgb stamps (30 Hz)."""
    pytest.importorskip("evo", reason="evo is not installed")
    from evo.core import metrics, sync
    from evo.main_ape import ape as evo_ape
    from evo.main_rpe import rpe as evo_rpe
    from evo.tools import file_interface

    folder = data_root.joinpath(*TUM, "rgbd_dataset_freiburg1_desk_9frames")
    groundtruth = read_trajectory(folder / "groundtruth.txt")
    times = stamps(data_root, "rgbd_dataset_freiburg1_desk_9frames", "rgb.txt")
    nearest = np.clip(np.searchsorted(groundtruth.timestamps, times), 0, len(groundtruth) - 1)
    poses = groundtruth.poses[nearest].copy()
    rng = np.random.default_rng(1)
    poses[:, :3, 3] = 0.9 * poses[:, :3, 3] + rng.normal(scale=0.01, size=(len(times), 3))
    write_trajectory(tmp_path / "est.txt", poses, format="tum", timestamps=times)
    estimate = read_trajectory(tmp_path / "est.txt")

    ref, est = sync.associate_trajectories(
        file_interface.read_tum_trajectory_file(folder / "groundtruth.txt"),
        file_interface.read_tum_trajectory_file(tmp_path / "est.txt"),
        max_diff=0.01,
    )
    m = match_trajectories(groundtruth, estimate, association="evo")
    assert m.num_matched == ref.num_poses and m.num_matched > 500
    np.testing.assert_array_equal(groundtruth.timestamps[m.gt_index], ref.timestamps)
    for align, flags in (("se3", dict(align=True)), ("sim3", dict(align=True, correct_scale=True))):
        # evo aligns the estimate in place: give it a copy
        expected = evo_ape(ref, copy.deepcopy(est), metrics.PoseRelation.translation_part, **flags).stats
        result = ate(groundtruth, estimate, align, association="evo")
        assert result.rmse == pytest.approx(expected["rmse"], rel=1e-9)
        assert result.translation.max == pytest.approx(expected["max"], rel=1e-9)
    for relation, part in ((metrics.PoseRelation.translation_part, "translation"),
                           (metrics.PoseRelation.rotation_angle_deg, "rotation")):  # fmt: skip
        expected = evo_rpe(ref, copy.deepcopy(est), relation, delta=1, delta_unit=metrics.Unit.frames).stats
        statistics = getattr(rpe(groundtruth, estimate, association="evo"), part)
        assert statistics.rmse == pytest.approx(expected["rmse"], rel=1e-9)
