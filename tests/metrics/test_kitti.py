"""KITTI devkit segment errors and the paper's RMSE variant: hand-worked cases and the reference tools."""

from __future__ import annotations

import numpy as np
import pytest

from movo.metrics import (
    KITTI_LENGTHS,
    kitti_errors,
    kitti_odom_eval,
    kitti_rmse,
    kitti_segments,
    pool_kitti_errors,
    trajectory_distances,
)
from movo.metrics._se3 import nearest_rotation, quaternion_to_matrix
from tests.helpers import rot_y

from ._reference import estimate, gt, reference_values, segment_table

#: float32 machine epsilon: the devkit computes per-segment errors in single precision.
FLOAT32_EPS = float(np.finfo(np.float32).eps)


def straight(n: int, step: float = 1.0) -> np.ndarray:
    poses = np.eye(4)[None].repeat(n, 0)
    poses[:, 2, 3] = step * np.arange(n)
    return poses


def test_convention_segments_start_every_10_frames_and_end_past_the_length():
    # 1 m per frame: dist[i] = i, so a 100 m segment from frame f ends at f + 101 (dist must EXCEED 100)
    first, last, length = kitti_segments(straight(251), lengths=[100, 200])
    np.testing.assert_array_equal(first, [0, 0, 10, 10, 20, 20, 30, 30, 40, 40, 50, 60, 70, 80, 90, 100,
                                          110, 120, 130, 140])  # fmt: skip
    np.testing.assert_array_equal(last[:4], [101, 201, 111, 211])
    # last start for 100 m: f + 101 <= 250 -> f <= 149 -> 140; for 200 m: f + 201 <= 250 -> f <= 49 -> 40
    assert first[length == 100].max() == 140 and first[length == 200].max() == 40
    np.testing.assert_array_equal(length[:2], [100.0, 200.0])


def test_convention_no_end_frame_means_no_segment():
    first, _, _ = kitti_segments(straight(101), lengths=[100])  # dist reaches exactly 100: not beyond
    assert first.size == 0
    first, _, _ = kitti_segments(straight(102), lengths=[100])
    np.testing.assert_array_equal(first, [0])


def test_trajectory_distances_hand_values():
    poses = np.eye(4)[None].repeat(4, 0)
    poses[:, :3, 3] = [[0, 0, 0], [3, 4, 0], [3, 4, 12], [3, 4, 12]]
    np.testing.assert_array_equal(trajectory_distances(poses), [0, 5, 17, 17])


def test_convention_translation_error_is_relative_drift():
    gt_poses = straight(301)
    pred = straight(301, step=1.02)  # 2 % too long
    e = kitti_errors(gt_poses, pred, lengths=[100])
    # segment of 101 frames of 1 m each: |101 * 1.02 - 101| / 100
    np.testing.assert_allclose(e.t_err, 101 * 0.02 / 100, rtol=1e-12)
    assert e.r_rel == 0.0
    np.testing.assert_allclose(e.speed, 100 / (0.1 * 102))


def test_convention_rotation_error_is_angle_per_metre():
    gt_poses = straight(301)
    pred = gt_poses.copy()
    # a yaw of 0.001 rad per frame in the estimate only; translations equal
    for i in range(301):
        pred[i, :3, :3] = rot_y(0.001 * i)
    e = kitti_errors(gt_poses, pred, lengths=[100])
    np.testing.assert_allclose(e.r_err, 0.001 * 101 / 100, rtol=1e-9)
    np.testing.assert_allclose(e.r_rel, 0.101 / 100 * 180 / np.pi * 100, rtol=1e-9)
    # E = inv(dP) dG: |t_E| = |t_dG - t_dP| with t_dG = D (101 m along z) and t_dP = R_y(-0.001 f) D,
    # so |t_E| = 2 sin(0.001 f / 2) * 101 for the segment starting at frame f
    np.testing.assert_allclose(e.t_err, 2 * np.sin(0.0005 * e.first_frame) * 101 / 100, rtol=1e-9, atol=1e-15)


def test_segment_errors_are_invariant_to_rigid_motion_of_either_trajectory():
    rng = np.random.default_rng(0)
    gt_poses = straight(400)
    gt_poses[:, 0, 3] = np.cumsum(rng.normal(0, 0.1, 400))
    gt_poses[:, :3, :3] = [rot_y(a) for a in np.cumsum(rng.normal(0, 0.01, 400))]
    pred = gt_poses.copy()
    pred[:, :3, 3] += rng.normal(0, 0.05, (400, 3))
    pred[:, :3, :3] = [rot_y(a) @ r for a, r in zip(rng.normal(0, 0.002, 400), pred[:, :3, :3], strict=True)]
    moved = np.eye(4)
    moved[:3, :3] = quaternion_to_matrix(np.array([0.1, 0.2, 0.3, 0.9]))
    moved[:3, 3] = [5, -3, 2]
    a = kitti_errors(gt_poses, pred)
    b = kitti_errors(moved @ gt_poses, pred)
    c = kitti_errors(gt_poses, moved @ pred)
    assert a.num_segments > 0 and np.all(a.r_err > 0) and np.all(a.t_err > 0)
    for moved_errors in (b, c):
        np.testing.assert_allclose(moved_errors.t_err, a.t_err, rtol=1e-9)
        np.testing.assert_allclose(moved_errors.r_err, a.r_err, rtol=1e-7)


def test_partial_estimates_skip_segments_without_both_ends():
    gt_poses = straight(301)
    pred = straight(301, step=1.02)
    keep = np.r_[0:150, 200:301]
    e = kitti_errors(gt_poses, pred[keep], frames=keep, lengths=[100])
    full = kitti_errors(gt_poses, pred, lengths=[100])
    ends_present = np.isin(full.first_frame, keep) & np.isin(full.last_frame, keep)
    np.testing.assert_array_equal(e.first_frame, full.first_frame[ends_present])
    with pytest.raises(ValueError, match="pass frames="):
        kitti_errors(gt_poses, pred[keep])
    with pytest.raises(ValueError, match="frames must lie in"):
        kitti_errors(gt_poses, pred[:2], frames=[0, 400])


def test_per_length_and_pooling():
    gt_poses = straight(301)
    e = kitti_errors(gt_poses, straight(301, 1.01), lengths=[100, 200])
    per_length = e.per_length()
    assert set(per_length) == {100.0, 200.0}
    assert per_length[100.0][2] == 20 and per_length[200.0][2] == 10
    np.testing.assert_allclose(per_length[200.0][0], 201 * 0.01 / 200 * 100)
    pooled = pool_kitti_errors({"a": e, "b": e})
    assert pooled.num_segments == 2 * e.num_segments
    assert pooled.t_rel == pytest.approx(e.t_rel)
    assert list(pooled.sequence[:1]) == ["a"]


def test_torch_inputs():
    torch = pytest.importorskip("torch")
    gt_poses = straight(301)
    e = kitti_errors(torch.from_numpy(gt_poses), torch.from_numpy(straight(301, 1.02)), lengths=[100])
    np.testing.assert_allclose(e.t_err, 101 * 0.02 / 100, rtol=1e-12)


def test_rmse_variant_hand_values():
    # every segment of length L from every start frame has the same error when the drift is uniform
    gt_poses = straight(301)
    r = kitti_rmse(gt_poses, straight(301, 1.02), lengths=[100, 200])
    np.testing.assert_allclose(r.per_length[100.0][0], 101 * 0.02 / 100 * 100, rtol=1e-12)
    np.testing.assert_allclose(r.per_length[200.0][0], 201 * 0.02 / 200 * 100, rtol=1e-12)
    assert r.per_length[100.0][2] == 301 - 101  # step 1: starts 0..199
    np.testing.assert_allclose(r.rmse_t, (2.02 + 2.01) / 2, rtol=1e-12)
    assert r.rmse_r == 0.0


# --- the reference tools ---------------------------------------------------------------------------


@pytest.mark.parametrize("seq", ["09", "10"])
def test_example_1_segments_match_kitti_odom_eval(data_root, seq):
    e = kitti_errors(gt(data_root, seq).poses, estimate(data_root, "example_1", seq).poses)
    reference = segment_table(data_root, "kitti-odom-eval", seq)
    assert e.num_segments == {"09": 958, "10": 464}[seq] == len(reference)
    table = e.as_table()
    np.testing.assert_array_equal(table[:, [0, 3]], reference[:, [0, 3]])  # same (first frame, length)
    np.testing.assert_allclose(table[:, 2], reference[:, 2], rtol=1e-9, atol=0)  # t_err
    np.testing.assert_allclose(table[:, 4], reference[:, 4], rtol=1e-12, atol=0)  # speed
    # r_err: kitti-odom-eval first moves both trajectories to frame 0 (not the devkit, nor kitti_errors);
    # that changes the poses by rounding only, which the clamped arccos amplifies by 1 / angle: the
    # observed worst case is 4e-10, within 1e-9.
    np.testing.assert_allclose(table[:, 1], reference[:, 1], rtol=1e-9, atol=0)
    # with that move, as kitti_odom_eval does, t_err, length and speed agree to the last bits; r_err
    # agrees to the last bits on some CPUs only: numpy's SIMD code paths differ between machines, and the
    # arccos near 0 amplifies their last-bit differences (up to 1.7e-10 relative seen on an AMD EPYC)
    moved = kitti_odom_eval(gt(data_root, seq).poses, estimate(data_root, "example_1", seq).poses).segments
    moved_table = moved.as_table()
    np.testing.assert_allclose(moved_table[:, [0, 2, 3, 4]], reference[:, [0, 2, 3, 4]], rtol=1e-13, atol=0)
    np.testing.assert_allclose(moved_table[:, 1], reference[:, 1], rtol=1e-9, atol=0)


@pytest.mark.parametrize("seq", ["09", "10"])
def test_example_1_segments_match_the_devkit_to_float32(data_root, seq):
    e = kitti_errors(gt(data_root, seq).poses, estimate(data_root, "example_1", seq).poses)
    devkit = segment_table(data_root, "kitti-devkit", seq)
    np.testing.assert_array_equal(e.first_frame, devkit[:, 0])
    np.testing.assert_array_equal(e.length, devkit[:, 3])
    # the devkit's speed column is printed with 6 decimals: it gives back the same end frames
    np.testing.assert_array_equal(
        np.round(devkit[:, 3] / (0.1 * devkit[:, 4])), e.last_frame - e.first_frame + 1
    )
    # translation: a float32 sqrt of float32 squares, divided by a float32 length: a few float32 ulps
    np.testing.assert_allclose(e.t_err, devkit[:, 2], rtol=4 * FLOAT32_EPS, atol=0)
    # rotation: the devkit rounds d = (tr - 1) / 2 to float32 before acos, so the angle itself can be off
    # by 5 % at small angles; what float32 preserves is cos(angle) = d, to a few float32 ulps of 1.
    angle_devkit = devkit[:, 1] * devkit[:, 3]
    angle = e.r_err * e.length
    np.testing.assert_allclose(np.cos(angle_devkit), np.cos(angle), rtol=0, atol=2 * FLOAT32_EPS)


def test_example_1_pooled_matches_the_devkit_stats(data_root):
    ref = reference_values(data_root)["kitti_devkit_cpp"]["example_1 (09,10)"]
    errors = {
        seq: kitti_errors(gt(data_root, seq).poses, estimate(data_root, "example_1", seq).poses)
        for seq in ("09", "10")
    }
    pooled = pool_kitti_errors(errors)
    assert pooled.num_segments == ref["pooled_all_segments"]["num_segments"] == 1422

    def r_rel_bound(e):
        # float32 keeps cos(angle) to ~2 eps (see above), so each angle is within 2 eps / sin(angle):
        # the bound of the mean, in deg/100 m
        angle = e.r_err * e.length
        return float(np.mean(2 * FLOAT32_EPS / np.sin(angle) / e.length)) * 180 / np.pi * 100

    for seq in ("09", "10"):
        assert errors[seq].num_segments == ref[seq]["num_segments"]
        assert errors[seq].t_rel == pytest.approx(ref[seq]["t_rel_percent"], rel=4 * FLOAT32_EPS)
        assert abs(errors[seq].r_rel - ref[seq]["r_rel_deg_per_100m"]) < r_rel_bound(errors[seq])
    assert pooled.t_rel == pytest.approx(ref["pooled_all_segments"]["t_rel_percent"], rel=4 * FLOAT32_EPS)
    assert abs(pooled.r_rel - ref["pooled_all_segments"]["r_rel_deg_per_100m"]) < r_rel_bound(pooled)


@pytest.mark.parametrize("seq", ["09", "10"])
def test_example_1_no_alignment_matches_kitti_odom_eval_t_rel_r_rel(data_root, seq):
    ref = reference_values(data_root)["kitti_odom_eval"]["example_1"]["align=none"][seq]
    e = kitti_errors(gt(data_root, seq).poses, estimate(data_root, "example_1", seq).poses)
    assert e.t_rel == pytest.approx(ref["t_rel_percent"], rel=1e-9)
    assert e.r_rel == pytest.approx(ref["r_rel_deg_per_100m"], rel=1e-9)


@pytest.mark.parametrize("seq", ["09", "10"])
def test_rmse_variant_matches_the_authors_code(data_root, seq):
    ref = reference_values(data_root)["samsung_odometry_evaluate"]
    g, p = gt(data_root, seq).poses, estimate(data_root, "example_1", seq).poses
    r = kitti_rmse(g, p)
    raw = ref["raw_rotations"][f"ex1_{seq}"]
    assert r.rmse_t == pytest.approx(raw["RMSE_t"], rel=1e-9)
    assert r.rmse_r == pytest.approx(raw["RMSE_r"], rel=1e-9)
    assert set(r.per_length) == set(KITTI_LENGTHS)
    # the authors' "orthonormalised" run: rotations replaced by the nearest rotation matrix
    g2, p2 = g.copy(), p.copy()
    g2[:, :3, :3] = nearest_rotation(g[:, :3, :3])
    p2[:, :3, :3] = nearest_rotation(p[:, :3, :3])
    orth = ref["orthonormalised_rotations"][f"ex1_{seq}"]
    r2 = kitti_rmse(g2, p2)
    assert r2.rmse_t == pytest.approx(orth["RMSE_t"], rel=1e-9)
    assert r2.rmse_r == pytest.approx(orth["RMSE_r"], rel=1e-9)
    # with orthonormal rotations the devkit's t_rel / r_rel equal the authors' RPE_t / RPE_r
    e2 = kitti_errors(g2, p2)
    assert e2.num_segments == orth["RPE_divider"]
    assert e2.t_rel == pytest.approx(orth["RPE_t"], rel=1e-9)
    assert e2.r_rel == pytest.approx(orth["RPE_r"], rel=1e-9)


def test_convention_raw_kitti_rotations_make_r_rel_uncertain_at_1e_5(data_root):
    """On 7-digit rotations, r_rel depends on inverse and angle formula by ~1e-5 relative (documented)."""
    g, p = gt(data_root, "09").poses, estimate(data_root, "example_1", "09").poses
    raw = kitti_errors(g, p).r_rel
    g2 = g.copy()
    g2[:, :3, :3] = nearest_rotation(g[:, :3, :3])
    orthonormal = kitti_errors(g2, p).r_rel
    assert 1e-7 < abs(raw / orthonormal - 1) < 1e-4
