"""Trajectory files: KITTI 12/13 columns, TUM, bad files, association."""

from __future__ import annotations

import numpy as np
import pytest

from movo.metrics import (
    TrajectoryFileError,
    TrajectoryFileWarning,
    associate_timestamps,
    match_frames,
    match_trajectories,
    read_trajectory,
    write_trajectory,
)
from movo.metrics._se3 import quaternion_to_matrix

from ._reference import estimate, gt


def random_poses(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    poses = np.zeros((n, 4, 4))
    poses[:, :3, :3] = quaternion_to_matrix(rng.normal(size=(n, 4)))
    poses[:, :3, 3] = rng.normal(size=(n, 3)) * 10
    poses[:, 3, 3] = 1
    return poses


def test_convention_kitti_line_is_row_major_top_3x4(tmp_path):
    path = tmp_path / "00.txt"
    path.write_text("1 0 0 1.5 0 1 0 -2 0 0 1 3\n0 -1 0 0 1 0 0 0 0 0 1 7\n")
    trajectory = read_trajectory(path)
    assert trajectory.format == "kitti" and trajectory.timestamps is None
    np.testing.assert_array_equal(trajectory.frames, [0, 1])
    np.testing.assert_array_equal(trajectory.poses[0, :3, 3], [1.5, -2, 3])
    np.testing.assert_array_equal(trajectory.poses[1, :3, :3], [[0, -1, 0], [1, 0, 0], [0, 0, 1]])
    np.testing.assert_array_equal(trajectory.poses[:, 3], [[0, 0, 0, 1]] * 2)


def test_convention_kitti_13_columns_gives_frame_ids(tmp_path):
    path = tmp_path / "09.txt"
    path.write_text("2 1 0 0 0 0 1 0 0 0 0 1 0\n5 1 0 0 1 0 1 0 0 0 0 1 0\n")
    trajectory = read_trajectory(path)
    np.testing.assert_array_equal(trajectory.frames, [2, 5])
    assert trajectory.poses[1, 0, 3] == 1.0


def test_convention_tum_line_order_and_quaternion_scalar_last(tmp_path):
    path = tmp_path / "traj.txt"
    s = np.sqrt(0.5)
    path.write_text(
        f"# timestamp tx ty tz qx qy qz qw\n1305031102.175304 1 2 3 0 0 {s} {s}\n1305031102.2 0 0 0 0 0 0 1\n"
    )
    trajectory = read_trajectory(path)
    assert trajectory.format == "tum" and trajectory.frames is None
    np.testing.assert_array_equal(trajectory.timestamps, [1305031102.175304, 1305031102.2])
    np.testing.assert_allclose(trajectory.poses[0, :3, :3], [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-15)
    np.testing.assert_array_equal(trajectory.poses[0, :3, 3], [1, 2, 3])
    # quaternions off unit norm by less than 1e-3 are normalised silently (more: see the warning test)
    path.write_text("1 0 0 0 0 0 0 1.0000001\n")
    np.testing.assert_allclose(read_trajectory(path).poses[0], np.eye(4), atol=1e-15)


def test_kitti_round_trip_is_exact(tmp_path):
    poses = random_poses(30)
    path = write_trajectory(tmp_path / "sub" / "pred.txt", poses)
    np.testing.assert_array_equal(read_trajectory(path).poses, poses)
    path = write_trajectory(tmp_path / "pred13.txt", poses, frames=np.arange(30) * 2)
    back = read_trajectory(path)
    np.testing.assert_array_equal(back.poses, poses)
    np.testing.assert_array_equal(back.frames, np.arange(30) * 2)
    assert not list(tmp_path.glob("**/.*.tmp")), "temporary files left behind"


def test_tum_round_trip(tmp_path):
    poses = random_poses(30, seed=1)
    timestamps = 1000.0 + np.arange(30) / 30
    path = write_trajectory(tmp_path / "pred.tum", poses, format="tum", timestamps=timestamps)
    back = read_trajectory(path)
    np.testing.assert_array_equal(back.timestamps, timestamps)
    np.testing.assert_allclose(back.poses, poses, atol=1e-14)
    with pytest.raises(ValueError, match="timestamps are required"):
        write_trajectory(tmp_path / "x.tum", poses, format="tum")


def test_write_accepts_torch(tmp_path):
    torch = pytest.importorskip("torch")
    path = write_trajectory(tmp_path / "t.txt", torch.eye(4)[None].repeat(3, 1, 1))
    np.testing.assert_array_equal(read_trajectory(path).poses, np.eye(4)[None].repeat(3, 0))


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("", r"empty trajectory file"),
        ("# only a comment\n\n", r"empty trajectory file"),
        ("1 0 0 0 0 1 0 0 0 0 1\n", r":1: expected 12 or 13 .* got 11"),
        ("1 0 0 0 0 1 0 0 0 0 1 0\n1 0 0 0 0 1 0 0 0 0 1\n", r":2: expected 12 numbers like line 1, got 11"),
        ("1 0 0 0 0 1 0 0 0 0 1 0\n1 0 0 0 0 1 0 x 0 0 1 0\n", r":2: not a number"),
        ("1 0 0 0 0 1 0 0 0 0 1 0\n1 0 0 nan 0 1 0 0 0 0 1 0\n", r":2: non-finite"),
        ("1 0 0 0 0 1 0 0 0 0 1 inf\n", r":1: non-finite"),
        ("1 0 0 0 0 1 0 0 0 0 1 0\n1.1 0 0 0 0 1 0 0 0 0 1 0\n", r":2: rotation is not orthonormal"),
        ("1 0 0 0 0 1 0 0 0 0 -1 0\n", r":1: rotation is not orthonormal .*det = -1"),
        (
            "3 1 0 0 0 0 1 0 0 0 0 1 0\n3 1 0 0 0 0 1 0 0 0 0 1 0\n",
            r":2: frame ids must be strictly increasing",
        ),
        ("2.5 1 0 0 0 0 1 0 0 0 0 1 0\n", r":1: frame id 2.5 is not an integer"),
        ("1 0 0 0 0 0 0 0\n", r":1: quaternion norm 0 is \(near\) zero"),
        ("1 0 0 0 0 0 0 1\n2 0 0 0 1e-9 0 0 0\n", r":2: quaternion norm 1e-09 is \(near\) zero"),
        ("1 0 0 0 0 0 0 1\n2 0 0 0 0 0 nan 1\n", r":2: non-finite"),
        ("1e20 1 0 0 0 0 1 0 0 0 0 1 0\n", r":1: frame id 1e\+20 is out of range"),
        ("0 1 0 0 0 0 1 0 0 0 0 1 0\n1e20 1 0 0 0 0 1 0 0 0 0 1 0\n", r":2: frame id 1e\+20 is out of"),
        ("-1e20 1 0 0 0 0 1 0 0 0 0 1 0\n5 1 0 0 0 0 1 0 0 0 0 1 0\n", r":1: frame id -1e\+20 is out of"),
    ],
)
def test_bad_files_name_file_and_line(tmp_path, text, message):
    path = tmp_path / "bad.txt"
    path.write_text(text)
    with pytest.raises(TrajectoryFileError, match=message) as info:
        read_trajectory(path)
    assert str(path) in str(info.value)


@pytest.mark.parametrize(
    ("data", "message"),
    [
        (b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR", r":3: NUL byte: a binary file"),
        (np.arange(12.0).tobytes(), r":1: NUL byte: a binary file"),
        (
            "1 0 0 0 0 1 0 0 0 0 1 0\n# cam\u00e9ra gauche\n1 0 0 0 0 1 0 0 0 0 1 1\n".encode("latin-1"),
            r":2: not UTF-8 text \(byte 0xe9\)",
        ),
        (b"\xff\xd8\xff\xe0 JFIF", r":1: not UTF-8 text \(byte 0xff\)"),
    ],
    ids=["png", "float64-array", "latin-1-comment", "jpeg"],
)
def test_binary_and_latin1_files_name_file_and_line(tmp_path, data, message):
    path = tmp_path / "bad.txt"
    path.write_bytes(data)
    with pytest.raises(TrajectoryFileError, match=message) as info:
        read_trajectory(path)
    assert str(path) in str(info.value)


def test_utf8_byte_order_mark_is_skipped(tmp_path):
    # what Windows editors write; evo skips it too
    path = tmp_path / "bom.txt"
    path.write_bytes(b"\xef\xbb\xbf1 0 0 0 0 1 0 0 0 0 1 0\n1 0 0 0 0 1 0 0 0 0 1 2.5\n")
    kitti = read_trajectory(path)
    np.testing.assert_array_equal(kitti.frames, [0, 1])
    assert kitti.positions[1, 2] == 2.5
    path.write_bytes(b"\xef\xbb\xbf# timestamp tx ty tz qx qy qz qw\n10.5 1 2 3 0 0 0 1\n")
    tum = read_trajectory(path)
    assert tum.format == "tum" and tum.timestamps.tolist() == [10.5]
    np.testing.assert_array_equal(tum.poses[0, :3, 3], [1, 2, 3])


def test_quaternions_off_unit_length_are_normalised_with_one_warning(tmp_path):
    path = tmp_path / "q.txt"
    s = np.sqrt(0.5)
    # line 2: twice a unit quaternion; line 3 within 1e-3 of unit (silent); line 4: rotation of 90 deg
    # about z at norm 3
    path.write_text(
        f"# t x y z qx qy qz qw\n1 0 0 0 0 0 0 2\n2 0 0 0 0 0 0 1.0009\n3 0 0 0 0 0 {3 * s} {3 * s}\n"
    )
    with pytest.warns(TrajectoryFileWarning) as record:
        trajectory = read_trajectory(path)
    assert len(record) == 1
    text = str(record[0].message)
    assert str(path) in text and "on line 2 and 4" in text and "norms 2 to 3" in text, text
    np.testing.assert_allclose(trajectory.poses[0], np.eye(4), atol=1e-15)
    np.testing.assert_allclose(trajectory.poses[1], np.eye(4), atol=1e-15)
    np.testing.assert_allclose(trajectory.poses[2, :3, :3], [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-15)


def test_repeated_and_decreasing_timestamps_are_kept_and_ordered_with_one_warning(tmp_path):
    path = tmp_path / "groundtruth.txt"
    # x is the line's own label; line 4 repeats 2.0, line 5 goes back to 1.5
    lines = ["# timestamp tx ty tz qx qy qz qw"]
    lines += [f"{t} {x} 0 0 0 0 0 1" for t, x in [(1.0, 2), (2.0, 3), (2.0, 4), (1.5, 5), (3.0, 6)]]
    path.write_text("\n".join(lines) + "\n")
    with pytest.warns(TrajectoryFileWarning) as record:
        trajectory = read_trajectory(path)
    assert len(record) == 1
    text = str(record[0].message)
    assert str(path) in text and "line 4 and 5" in text and "all rows are kept" in text, text
    np.testing.assert_array_equal(trajectory.timestamps, [1.0, 1.5, 2.0, 2.0, 3.0])
    np.testing.assert_array_equal(trajectory.positions[:, 0], [2, 5, 3, 4, 6])  # stable: 3 before 4


def test_convention_association_uses_each_row_once_with_repeated_timestamps():
    gt = [1.0, 2.0, 2.0, 3.0]  # as read from a file with a repeated timestamp
    pred = [1.0, 2.0, 2.001, 3.0]
    m = associate_timestamps(gt, pred)
    assert m.gt_index.tolist() == [0, 1, 2, 3] and m.pred_index.tolist() == [0, 1, 2, 3]
    # evo's rule pairs both estimates at 2.0 / 2.001 with the later of the two equal rows
    m = associate_timestamps(gt, pred, method="evo")
    assert m.gt_index.tolist() == [0, 2, 2, 3] and m.pred_index.tolist() == [0, 1, 2, 3]
    assert "dropped 1 of 4 ground-truth and 0 of 4 estimated" in m.report()


def test_missing_file_and_format_mismatch(tmp_path):
    with pytest.raises(TrajectoryFileError, match="cannot read"):
        read_trajectory(tmp_path / "nope.txt")
    path = tmp_path / "k.txt"
    path.write_text("1 0 0 0 0 1 0 0 0 0 1 0\n")
    with pytest.raises(TrajectoryFileError, match="TUM lines have 8 numbers"):
        read_trajectory(path, format="tum")
    with pytest.raises(ValueError, match="format must be"):
        read_trajectory(path, format="euroc")


def test_convention_seven_digit_kitti_rotations_are_accepted_and_optionally_orthonormalised(data_root):
    raw = gt(data_root, "09").poses
    rotation = raw[:, :3, :3]
    deviation = np.abs(np.swapaxes(rotation, 1, 2) @ rotation - np.eye(3)).max()
    assert 1e-8 < deviation < 1e-6  # the 7 printed digits
    path = data_root / "trajectories" / "kitti-odom-eval" / "gt_poses" / "09.txt"
    fixed = read_trajectory(path, orthonormalize=True).poses
    r = fixed[:, :3, :3]
    assert np.abs(np.swapaxes(r, 1, 2) @ r - np.eye(3)).max() < 1e-14
    assert np.abs(fixed - raw).max() < 1e-6
    np.testing.assert_array_equal(fixed[:, :3, 3], raw[:, :3, 3])


def test_reference_files_read(data_root):
    lengths = {"00": 4541, "01": 1101, "02": 4661, "03": 801, "04": 271, "05": 2761, "06": 1101, "07": 1101,
               "08": 4071, "09": 1591, "10": 1201}  # fmt: skip
    for seq, n in lengths.items():
        assert len(gt(data_root, seq)) == n
    ex0 = estimate(data_root, "example_0", "09")
    assert len(ex0) == 1589 and ex0.frames[0] == 2 and ex0.frames[-1] == 1590
    ex0 = estimate(data_root, "example_0", "10")
    assert len(ex0) == 1197 and ex0.frames[0] == 4 and ex0.frames[-1] == 1200
    assert len(estimate(data_root, "example_1", "10")) == 1201


def test_convention_match_frames_reports_dropped():
    m = match_frames([0, 1, 2, 3, 4], [2, 3, 4, 7])
    np.testing.assert_array_equal(m.gt_index, [2, 3, 4])
    np.testing.assert_array_equal(m.pred_index, [0, 1, 2])
    assert m.report() == (
        "3 poses matched by equal frame ids; dropped 2 of 5 ground-truth and 1 of 4 estimated poses"
    )


def test_convention_association_takes_closest_pairs_first():
    # TUM associate.py: all candidates within max_difference, taken by increasing difference, each once.
    # candidates: (gt 1.0, pred 1.005) d=0.005, (1.016, 1.005) d=0.011, (1.0, 0.985) d=0.015. The first is
    # taken; the other two reuse a taken timestamp, so nothing else is paired.
    m = associate_timestamps([1.0, 1.016, 2.0], [0.985, 1.005, 3.0], max_difference=0.02)
    np.testing.assert_array_equal(m.gt_index, [0])
    np.testing.assert_array_equal(m.pred_index, [1])
    m = associate_timestamps([1.0, 2.0], [1.5, 2.0199])
    np.testing.assert_array_equal(m.gt_index, [1])
    np.testing.assert_array_equal(m.pred_index, [1])
    assert "timestamps within 0.02 s" in m.report()
    m = associate_timestamps([1.0, 2.0], [0.9, 1.9], offset=0.1)
    np.testing.assert_array_equal(m.pred_index, [0, 1])


def test_association_matches_brute_force_greedy():
    rng = np.random.default_rng(0)
    a = np.sort(rng.uniform(0, 10, 300))
    b = np.sort(rng.uniform(0, 10, 280))
    candidates = sorted(
        (abs(x - y), i, j) for i, x in enumerate(a) for j, y in enumerate(b) if abs(x - y) < 0.02
    )
    used_a, used_b, pairs = set(), set(), []
    for _, i, j in candidates:
        if i not in used_a and j not in used_b:
            used_a.add(i)
            used_b.add(j)
            pairs.append((i, j))
    pairs.sort()
    m = associate_timestamps(a, b)
    assert list(zip(m.gt_index.tolist(), m.pred_index.tolist())) == pairs


def test_match_trajectories_refuses_mixed_kinds(tmp_path):
    kitti = tmp_path / "k.txt"
    kitti.write_text("1 0 0 0 0 1 0 0 0 0 1 0\n")
    tum = tmp_path / "t.txt"
    tum.write_text("0 0 0 0 0 0 0 1\n")
    with pytest.raises(ValueError, match="one has frame ids, the other timestamps"):
        match_trajectories(read_trajectory(kitti), read_trajectory(tum))


def test_real_tum_files_read_and_associate_like_tum_associate_py(data_root):
    folder = data_root / "real" / "tum_rgbd" / "rgbd_dataset_freiburg1_desk_9frames"
    groundtruth = read_trajectory(folder / "groundtruth.txt")
    assert groundtruth.format == "tum" and len(groundtruth) == 2335
    assert groundtruth.timestamps[0] == 1305031449.7996
    np.testing.assert_array_equal(groundtruth.positions[0], [1.2334, -0.0113, 1.6941])
    rgb = np.loadtxt(folder / "rgb.txt", usecols=0, comments="#")
    depth = np.loadtxt(folder / "depth.txt", usecols=0, comments="#")
    m = associate_timestamps(rgb, depth)
    # associate.txt, shipped with the data (output of TUM's associate.py), lists the first two pairs
    shipped = [line.split() for line in (folder / "associate.txt").read_text().splitlines() if line.strip()]
    assert len(shipped) == 2
    for k, row in enumerate(shipped):
        assert rgb[m.gt_index[k]] == float(row[0])
        assert depth[m.pred_index[k]] == float(row[2])
