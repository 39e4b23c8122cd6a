"""RPE over a delta in seconds (TUM ``evaluate_rpe.py --fixed_delta --delta_unit s``): hand-worked pairs and
errors, a loop transcription of the TUM script's rule on the real fr1/rpy ground truth, and evo's all-pairs
frame RPE on evenly spaced stamps (where one second is a whole number of frames)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from movo.cli import main
from movo.metrics import read_trajectory, rpe, rpe_pairs, write_trajectory
from movo.metrics._se3 import quaternion_to_matrix

TUM_RPY = "real/tum_rgbd/rgbd_dataset_freiburg1_rpy_200frames"


def line_poses(z: np.ndarray) -> np.ndarray:
    poses = np.eye(4)[None].repeat(len(z), 0)
    poses[:, 2, 3] = z
    return poses


def test_pairs_by_time_hand_worked():
    poses = np.eye(4)[None].repeat(5, 0)
    # t + 1: 1.0 -> 0.9 (row 2), 1.4 -> 1.5 (row 3), 1.9 -> 2.0 (the last row: dropped), 2.5 and 3.0 -> the
    # last row (dropped: past the end)
    stamps = [0.0, 0.4, 0.9, 1.5, 2.0]
    np.testing.assert_array_equal(rpe_pairs(poses, 1.0, "s", timestamps=stamps), [[0, 2], [1, 3]])
    # all_pairs changes nothing: TUM's pairs start at every pose
    np.testing.assert_array_equal(
        rpe_pairs(poses, 1.0, "s", all_pairs=True, timestamps=stamps), [[0, 2], [1, 3]]
    )
    # equally near on both sides: the earlier (1.0 is 0.5 from 0.5 and from 1.5); 0.5 + 1 -> row 2;
    # 1.5 + 1 -> the last row, dropped
    four = np.eye(4)[None].repeat(4, 0)
    np.testing.assert_array_equal(
        rpe_pairs(four, 1.0, "s", timestamps=[0.0, 0.5, 1.5, 3.0]), [[0, 1], [1, 2]]
    )
    # a delta shorter than half a frame gap pairs a pose with itself, as the TUM script does
    np.testing.assert_array_equal(
        rpe_pairs(poses, 0.1, "s", timestamps=stamps), [[0, 0], [1, 1], [2, 2], [3, 3]]
    )


def test_rpe_in_seconds_hand_values():
    stamps = np.array([0.0, 0.4, 0.9, 1.5, 2.0])
    gt = line_poses(np.array([0.0, 1.0, 2.0, 3.0, 4.0]))
    pred = line_poses(np.array([0.0, 1.0, 2.5, 3.0, 4.0]))  # frame 2 is 0.5 m off
    result = rpe(gt, pred, delta=1.0, unit="s", timestamps=stamps)
    np.testing.assert_array_equal(result.pairs, [[0, 2], [1, 3]])
    # pair (0, 2): 2.5 m travelled against 2 -> 0.5; pair (1, 3): 2 against 2 -> 0
    np.testing.assert_allclose(result.translation_errors, [0.5, 0.0], atol=1e-15)
    assert result.translation.rmse == pytest.approx(np.sqrt(0.125))
    assert result.unit == "s"
    # a rotation error of 3 degrees about y at frame 3 shows in pair (1, 3) only
    turned = pred.copy()
    angle = np.deg2rad(3.0)
    turned[3, :3, :3] = [[np.cos(angle), 0, np.sin(angle)], [0, 1, 0], [-np.sin(angle), 0, np.cos(angle)]]
    np.testing.assert_allclose(
        rpe(gt, turned, 1.0, "s", timestamps=stamps).rotation_errors, [0.0, 3.0], atol=1e-12
    )


def test_rpe_in_seconds_argument_errors():
    poses = line_poses(np.arange(4.0))
    with pytest.raises(ValueError, match="pass their timestamps"):
        rpe_pairs(poses, 1.0, "s")
    with pytest.raises(ValueError, match="3 timestamps for 4 poses"):
        rpe_pairs(poses, 1.0, "s", timestamps=[0, 1, 2])
    with pytest.raises(ValueError, match="non-decreasing"):
        rpe_pairs(poses, 1.0, "s", timestamps=[0, 2, 1, 3])
    with pytest.raises(ValueError, match="timestamps are for unit='s'"):
        rpe_pairs(poses, 1, "frames", timestamps=[0, 1, 2, 3])
    with pytest.raises(ValueError, match="'frames', 'm' or 's'"):
        rpe_pairs(poses, 1.0, "h")


def test_rpe_in_seconds_of_trajectories_uses_the_matched_estimated_stamps(tmp_path):
    n = 40
    stamps = np.arange(n) / 10.0
    gt = line_poses(stamps * 2.0)
    pred = gt.copy()
    pred[:, 2, 3] *= 1.1
    write_trajectory(tmp_path / "gt.txt", gt, "tum", timestamps=stamps)
    write_trajectory(tmp_path / "est.txt", pred[3:], "tum", timestamps=stamps[3:] + 0.004)
    result = rpe(read_trajectory(tmp_path / "gt.txt"), read_trajectory(tmp_path / "est.txt"), 1.0, "s")
    # 37 matched poses (rows 0..36); from each, 10 rows later, except where that is the last row (i = 26)
    # or runs past it
    assert len(result.pairs) == 26 and result.pairs[[0, -1]].tolist() == [[0, 10], [25, 35]]
    np.testing.assert_allclose(result.translation_errors, 0.2, rtol=1e-9)  # 2 m/s, 10 % too fast
    with pytest.raises(ValueError, match="trajectories carry their own"):
        rpe(read_trajectory(tmp_path / "gt.txt"), read_trajectory(tmp_path / "est.txt"), 1.0, "s",
            timestamps=stamps)  # fmt: skip


def tum_script_rule(gt_stamps, gt_poses, est_stamps, est_poses, delta):
    """The pairing and errors of TUM's evaluate_rpe.py with --fixed_delta --delta_unit s, as a plain loop."""

    def closest(values, t):
        return min(range(len(values)), key=lambda k: abs(values[k] - t))

    gt_interval = np.median(np.diff(gt_stamps))
    translation, rotation = [], []
    for i in range(len(est_stamps)):
        j = closest(est_stamps, est_stamps[i] + delta)
        if j == len(est_stamps) - 1:
            continue
        a, b = closest(gt_stamps, est_stamps[i]), closest(gt_stamps, est_stamps[j])
        limit = 2 * gt_interval
        if abs(gt_stamps[a] - est_stamps[i]) > limit or abs(gt_stamps[b] - est_stamps[j]) > limit:
            continue
        est_rel = np.linalg.inv(est_poses[i]) @ est_poses[j]
        gt_rel = np.linalg.inv(gt_poses[a]) @ gt_poses[b]
        error = np.linalg.inv(gt_rel) @ est_rel
        translation.append(np.linalg.norm(error[:3, 3]))
        rotation.append(np.degrees(np.arccos(np.clip((np.trace(error[:3, :3]) - 1) / 2, -1, 1))))
    return np.array(translation), np.array(rotation)


def test_eval_delta_in_seconds_matches_the_tum_script_rule_on_fr1_rpy(data_root, tmp_path, capsys):
    folder = data_root / TUM_RPY
    gt = read_trajectory(folder / "groundtruth.txt")
    rgb = [float(line.split()[0]) for line in (folder / "rgb.txt").read_text().splitlines() if line[0] != "#"]
    rgb = np.array([t for t in rgb if gt.timestamps[0] < t < gt.timestamps[-1]][:200])
    # an estimate at the camera's stamps: the nearest mocap pose with a drifting random rotation and
    # translation error, so that every 1 s pair has its own error
    rng = np.random.default_rng(3)
    nearest = np.abs(gt.timestamps[None, :] - rgb[:, None]).argmin(axis=1)
    drift = np.eye(4)[None].repeat(len(rgb), 0)
    steps = np.eye(4)[None].repeat(len(rgb), 0)
    steps[:, :3, :3] = quaternion_to_matrix(np.c_[0.004 * rng.normal(size=(len(rgb), 3)), np.ones(len(rgb))])
    steps[:, :3, 3] = 0.003 * rng.normal(size=(len(rgb), 3))
    for k in range(1, len(rgb)):
        drift[k] = drift[k - 1] @ steps[k]
    estimate = gt.poses[nearest] @ drift
    write_trajectory(tmp_path / "est.txt", estimate, "tum", timestamps=rgb)
    code = main(["eval", "--gt", str(folder / "groundtruth.txt"), "--pred", str(tmp_path / "est.txt"),
                 "--delta", "1", "--delta-unit", "s", "--json", str(tmp_path / "m.json")])  # fmt: skip
    output = capsys.readouterr().out
    assert code == 0
    assert "TUM evaluate_rpe.py --fixed_delta" in output
    document = json.loads((tmp_path / "m.json").read_text())["sequences"]["est"]
    assert document["poses_matched"] == len(rgb)
    translation, rotation = tum_script_rule(gt.timestamps, gt.poses, rgb, estimate, 1.0)
    assert document["rpe_translation_m"]["n"] == len(translation) > 100
    assert document["rpe_translation_m"]["rmse"] == pytest.approx(np.sqrt(np.mean(translation**2)), rel=1e-9)
    assert document["rpe_rotation_deg"]["rmse"] == pytest.approx(np.sqrt(np.mean(rotation**2)), rel=1e-6)
    assert document["rpe_translation_m"]["max"] == pytest.approx(translation.max(), rel=1e-9)


def test_rpe_in_seconds_equals_evo_all_pairs_in_frames_on_even_stamps():
    """With a frame every 0.1 s, TUM's 1 s pairs are evo's all-pairs 10-frame pairs less the last one."""
    pytest.importorskip("evo", reason="evo is not installed (the bench extra)")
    from evo.core import metrics
    from evo.core.trajectory import PosePath3D

    rng = np.random.default_rng(5)
    n = 60
    gt = np.eye(4)[None].repeat(n, 0)
    gt[:, :3, :3] = quaternion_to_matrix(np.c_[0.2 * rng.normal(size=(n, 3)), np.ones(n)])
    gt[:, :3, 3] = np.cumsum(rng.normal(size=(n, 3)) * 0.05, axis=0)
    pred = gt.copy()
    noise = quaternion_to_matrix(np.c_[0.01 * rng.normal(size=(n, 3)), np.ones(n)])
    pred[:, :3, :3] = pred[:, :3, :3] @ noise
    pred[:, :3, 3] += rng.normal(size=(n, 3)) * 0.01
    ours = rpe(gt, pred, 1.0, "s", timestamps=np.arange(n) / 10.0)
    for relation, errors in (
        (metrics.PoseRelation.translation_part, ours.translation_errors),
        (metrics.PoseRelation.rotation_angle_deg, ours.rotation_errors),
    ):
        evo_rpe = metrics.RPE(relation, delta=10, delta_unit=metrics.Unit.frames, all_pairs=True)
        evo_rpe.process_data((PosePath3D(poses_se3=list(gt)), PosePath3D(poses_se3=list(pred))))
        np.testing.assert_allclose(errors, evo_rpe.error[:-1], rtol=1e-9, atol=1e-12)


def test_eval_delta_in_seconds_refuses_kitti_files(tmp_path, capsys):
    poses = line_poses(np.arange(5.0))
    write_trajectory(tmp_path / "gt.txt", poses)
    write_trajectory(tmp_path / "est.txt", poses)
    code = main(["eval", "--gt", str(tmp_path / "gt.txt"), "--pred", str(tmp_path / "est.txt"),
                 "--delta", "1", "--delta-unit", "s"])  # fmt: skip
    assert code == 2
    assert "delta in seconds needs timestamps" in capsys.readouterr().err
