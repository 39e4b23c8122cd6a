"""Dataset readers: KITTI odometry layout, TUM RGB-D, DISCOMAN; sample schema and errors naming files."""

from __future__ import annotations

import json
import shutil
import warnings

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from movo.data import Discoman, KittiOdometry, TumRgbd, validate_sample
from movo.data.discoman import DISCOMAN_TO_MOVO_CAMERA
from movo.data.kitti import read_kitti_calib
from movo.data.tum import interpolate_poses, read_tum_list
from movo.metrics import associate_timestamps

cv2 = pytest.importorskip("cv2")

K = np.array([[50.0, 0.0, 19.5], [0.0, 48.0, 11.5], [0.0, 0.0, 1.0]])
T_C2_C0 = np.array([0.06, 0.001, -0.002])  # cam0 point X is X + t in cam 2


def _pose(yaw: float, position) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("y", yaw).as_matrix()
    T[:3, 3] = position
    return T


POSES = np.stack([_pose(0.02 * i, (0.1 * i, -0.01 * i, 1.0 * i)) for i in range(4)])


def _write_kitti(root, name="00", frames=4, labels=True, h=24, w=40):
    seq = root / "sequences" / name
    rng = np.random.default_rng(0)
    for cam in (0, 1, 2):
        (seq / f"image_{cam}").mkdir(parents=True, exist_ok=True)
        for i in range(frames):
            shape = (h, w) if cam < 2 else (h, w, 3)
            cv2.imwrite(
                str(seq / f"image_{cam}" / f"{i:06d}.png"), rng.integers(0, 255, shape, dtype=np.uint8)
            )
    P = {}
    P[0] = np.hstack([K, np.zeros((3, 1))])
    P[1] = np.hstack([K, (K @ np.array([-0.5, 0.0, 0.0]))[:, None]])
    P[2] = np.hstack([K, (K @ T_C2_C0)[:, None]])
    P[3] = np.hstack([K, (K @ np.array([-0.47, 0.0, 0.0]))[:, None]])
    lines = [(f"P{i}: " if labels else "") + " ".join(f"{x:.12e}" for x in P[i].ravel()) for i in range(4)]
    (seq / "calib.txt").write_text("\n".join(lines) + "\n")
    (seq / "times.txt").write_text("\n".join(f"{0.1 * i:.6e}" for i in range(frames)) + "\n")
    (root / "poses").mkdir(exist_ok=True)
    np.savetxt(root / "poses" / f"{name}.txt", POSES[:frames, :3].reshape(frames, 12))
    (seq / "depth_2").mkdir()
    (seq / "flow_2").mkdir()
    for i in range(frames):
        np.save(seq / "depth_2" / f"{i:06d}.npy", np.full((h, w), 5.0 + i, np.float32))
        flow = np.stack([np.full((h, w), 1.0 * i), np.full((h, w), -2.0)]).astype(np.float32)
        flow[:, 0, 0] = np.nan
        np.save(seq / "flow_2" / f"{i:06d}.npy", flow)
    return seq


def test_kitti_layout_yields_the_sample_schema(tmp_path):
    _write_kitti(tmp_path)
    ds = KittiOdometry(tmp_path, camera=2, depth="files", flow="files")
    assert ds.sequences == ["00"] and len(ds) == 3 and ds.pairs[1] == ("00", 1, 2)
    for sample in ds:
        validate_sample(sample)
    sample = ds[1]
    assert sample["frame"] == 1 and sample["image"].shape == (3, 24, 40)
    assert torch.all(sample["depth"] == 6.0) and torch.all(sample["depth_next"] == 7.0)
    assert not sample["valid"][0, 0, 0] and sample["valid"].sum() == 24 * 40 - 1
    assert sample["flow"][0, 0, 0] == 0 and sample["flow"][0, 1, 1] == 1.0 and sample["flow"][1, 1, 1] == -2.0
    np.testing.assert_allclose(ds.timestamps("00"), [0.0, 0.1, 0.2, 0.3])


def test_convention_kitti_other_camera_is_conjugated(tmp_path):
    _write_kitti(tmp_path)
    ds = KittiOdometry(tmp_path, camera=2, depth=None)
    # By hand: T_w_c2 = T_w_c0 · T_c0_c2 with T_c0_c2 = translation by −t (rotation-free rectified rig).
    expected = POSES.copy()
    expected[:, :3, 3] = POSES[:, :3, 3] - np.einsum("nij,j->ni", POSES[:, :3, :3], T_C2_C0)
    np.testing.assert_allclose(ds.trajectory("00"), expected, atol=1e-9)
    T_rel0 = np.linalg.inv(POSES[0]) @ POSES[1]
    S = np.eye(4)
    S[:3, 3] = T_C2_C0
    np.testing.assert_allclose(ds[0]["T_rel"].numpy(), S @ T_rel0 @ np.linalg.inv(S), atol=1e-6)
    assert "depth" not in ds[0] and "flow" not in ds[0] and "valid" not in ds[0]
    gray = KittiOdometry(tmp_path, camera=0, depth=None)[0]["image"]
    assert torch.equal(gray[0], gray[1]) and torch.equal(gray[1], gray[2])
    np.testing.assert_allclose(KittiOdometry(tmp_path, camera=0, depth=None).trajectory("00"), POSES)


def test_convention_kitti_resize_updates_the_intrinsics(tmp_path):
    _write_kitti(tmp_path)
    ds = KittiOdometry(tmp_path, camera=2, depth="files", flow="files", image_size=(12, 10))
    sample = ds[0]
    sx, sy = 10 / 40, 12 / 24
    expected = [[50.0 * sx, 0, (19.5 + 0.5) * sx - 0.5], [0, 48.0 * sy, (11.5 + 0.5) * sy - 0.5], [0, 0, 1]]
    np.testing.assert_allclose(sample["camera_matrix"].numpy(), expected, rtol=1e-6)
    assert sample["image"].shape == (3, 12, 10) and sample["depth"].shape == (1, 12, 10)
    assert torch.allclose(sample["flow"][1][sample["valid"][0]], torch.tensor(-2.0 * sy))


def test_convention_kitti_camera_uses_its_own_projection_matrix_and_partner(tmp_path):
    seq = _write_kitti(tmp_path)
    # Stereo partners 0-1 and 2-3: baselines from the x offsets of the P matrices (0, -0.5, 0.06, -0.47 m;
    # the layout has no image_3 folder, so camera 3 itself is not built).
    for camera, baseline in ((0, 0.5), (1, 0.5), (2, 0.53)):
        assert KittiOdometry(tmp_path, camera=camera, depth=None).baseline("00") == pytest.approx(baseline)
    # A colour camera with intrinsics of its own (KITTI raw rigs): camera 2's K is read from P2, not P0.
    K2 = np.array([[52.0, 0.0, 20.5], [0.0, 51.0, 12.0], [0.0, 0.0, 1.0]])
    lines = (seq / "calib.txt").read_text().splitlines()
    lines[2] = "P2: " + " ".join(f"{x:.12e}" for x in np.hstack([K2, (K2 @ T_C2_C0)[:, None]]).ravel())
    (seq / "calib.txt").write_text("\n".join(lines) + "\n")
    ds = KittiOdometry(tmp_path, camera=2, depth=None)
    np.testing.assert_allclose(ds[0]["camera_matrix"].numpy(), K2, rtol=1e-6)
    assert ds.baseline("00") == pytest.approx(0.53, rel=1e-9)


def test_kitti_calib_with_and_without_labels(tmp_path):
    labelled = read_kitti_calib(_write_kitti(tmp_path / "a", labels=True) / "calib.txt")
    plain = read_kitti_calib(_write_kitti(tmp_path / "b", labels=False) / "calib.txt")
    assert sorted(plain) == ["P0", "P1", "P2", "P3"]
    for key in labelled:
        np.testing.assert_allclose(labelled[key], plain[key])
    bad = tmp_path / "bad.txt"
    bad.write_text("P0: 1 2 3\n")
    with pytest.raises(ValueError, match=r"bad.txt:1.*12 numbers"):
        read_kitti_calib(bad)


def test_kitti_errors_name_the_files(tmp_path):
    seq = _write_kitti(tmp_path)
    (seq / "image_2" / "000003.png").unlink()
    with pytest.raises(ValueError, match=r"3 images in .*image_2 but 4 poses in .*00.txt"):
        KittiOdometry(tmp_path, camera=2)
    with pytest.raises(FileNotFoundError, match="image_3"):
        KittiOdometry(tmp_path, camera=3)
    with pytest.raises(FileNotFoundError, match=r"sequences/08"):
        KittiOdometry(tmp_path, sequences=["08"])
    with pytest.raises(ValueError, match="camera"):
        KittiOdometry(tmp_path, camera=4)
    with pytest.raises(ValueError, match="stride=1"):
        KittiOdometry(tmp_path, camera=0, flow="files", stride=2)
    ds = KittiOdometry(tmp_path, camera=0, depth=None)
    (seq / "image_0" / "000001.png").write_bytes(b"broken")
    with pytest.raises(OSError, match="000001.png"):
        ds[0]


def test_kitti_default_split_is_the_papers(tmp_path):
    for name in ("00", "03"):
        _write_kitti(tmp_path, name=name)
    with pytest.raises(FileNotFoundError, match="sequences/01"):
        KittiOdometry(tmp_path, sequences="train", camera=0)  # train = 00, 01, 02, 08
    ds = KittiOdometry(tmp_path, sequences="val", camera=0, split={"val": ["03"]}, depth=None)
    assert ds.sequences == ["03"]
    assert KittiOdometry(tmp_path, camera=0, depth=None).sequences == ["00", "03"]


def test_kitti_real_excerpt(data_root):
    root = data_root / "real/kitti_odom_01_000000-000050"
    ds = KittiOdometry(root, "01", camera=0, depth=None, stride=2, step=2)
    assert len(ds) == 25 and ds.pairs[-1] == ("01", 48, 50)
    np.testing.assert_allclose(ds.baseline("01"), 386.1448 / 718.856, rtol=1e-9)
    sample = ds[0]
    assert sample["image"].shape == (3, 376, 1241)
    np.testing.assert_allclose(sample["camera_matrix"].numpy()[0], [718.856, 0.0, 607.1928], rtol=1e-6)
    poses = np.loadtxt(root / "poses.txt").reshape(-1, 3, 4)
    T0, T2 = np.eye(4), np.eye(4)
    T0[:3], T2[:3] = poses[0], poses[2]
    np.testing.assert_allclose(sample["T_rel"].numpy(), np.linalg.inv(T0) @ T2, atol=1e-6)
    assert sample["pose"][2] > 1.9  # two frames of ~1 m forward driving: +t_z


def test_kitti_right_camera_stereo_depth(data_root):
    # Camera 1 as the reference: depth from the mirrored pair. Its rigid flow must match the DIS flow
    # like camera 0's does (tests/data/test_real_geometry.py).
    from movo.data import OpenCVDISFlow
    from movo.geometry import rigid_flow

    ds = KittiOdometry(data_root / "real/kitti_odom_01_000000-000050", "01", camera=1, image_size=(188, 620))
    assert ds.depth_mode("01") == "stereo"
    sample = ds[10]
    flow = OpenCVDISFlow()(sample["image"], sample["image_next"])
    rigid, valid = rigid_flow(sample["depth"][None], sample["T_rel"][None], sample["camera_matrix"][None])
    mask = valid[0, 0] & (sample["depth"][0] > 0)
    assert mask.float().mean() > 0.5
    assert float((rigid[0] - flow).norm(dim=0)[mask].median()) < 3.0


def test_tum_associate_is_greedy_by_smallest_difference():
    # Nearest-per-rgb would give rgb 0 -> depth 0 (0.009 s); TUM's greedy rule gives depth 0 to rgb 1
    # (0.001 s) first, and rgb 0 has nothing left within 0.02 s.
    # (the readers pair rgb with depth and poses with times.txt by movo.metrics.associate_timestamps)
    assert associate_timestamps([0.0, 0.010], [0.009]).pairs() == [(1, 0)]
    assert associate_timestamps([0.0, 0.5], [0.03, 0.51]).pairs() == [(1, 1)]  # 0.03 is outside 0.02 s
    assert associate_timestamps([0.0], [0.015], max_difference=0.01).pairs() == []


def test_tum_interpolation_by_hand():
    stamps = np.array([0.0, 1.0, 3.0])
    q = Rotation.from_rotvec([[0.0, 0.0, a] for a in (0.0, 0.4, 0.8)]).as_quat()  # x, y, z, w
    rows = np.column_stack([[0.0, 1.0, 3.0], np.zeros(3), np.zeros(3), q[:, 3], q[:, :3]])
    T, known = interpolate_poses(stamps, rows, np.array([0.25, 2.0, 3.5, -1.0]), max_gap=5.0)
    assert known.tolist() == [True, True, False, False]
    np.testing.assert_allclose(T[0, 0, 3], 0.25)
    np.testing.assert_allclose(Rotation.from_matrix(T[0, :3, :3]).as_euler("xyz")[2], 0.1, atol=1e-12)
    np.testing.assert_allclose(Rotation.from_matrix(T[1, :3, :3]).as_euler("xyz")[2], 0.6, atol=1e-12)
    _, known = interpolate_poses(stamps, rows, np.array([2.0]), max_gap=1.5)
    assert not known[0]  # inside a 2 s ground-truth gap


def test_tum_real_excerpt(data_root):
    folder = data_root / "real/tum_rgbd/rgbd_dataset_freiburg1_desk_9frames"
    with pytest.warns(UserWarning, match="left out"):
        TumRgbd(folder, camera="freiburg1", max_difference=0.012)  # depth lags rgb by 9-15 ms
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ds = TumRgbd(folder)
    name = "rgbd_dataset_freiburg1_desk_9frames"
    assert ds.sequences == [name] and len(ds) == 8
    rgb = sorted(p.stem for p in (folder / "rgb").glob("*.png"))
    np.testing.assert_allclose(ds.frame_timestamps[name], [float(s) for s in rgb])
    # depth k pairs with rgb k (SOURCES.md); value / 5000 metres
    depth_files = sorted((folder / "depth").glob("*.png"))
    raw = cv2.imread(str(depth_files[3]), cv2.IMREAD_UNCHANGED)
    np.testing.assert_allclose(ds[3]["depth"][0].numpy(), raw / 5000.0, rtol=1e-6)
    np.testing.assert_allclose(
        ds.camera_matrix(name).numpy(), [[517.3, 0, 318.6], [0, 516.5, 255.3], [0, 0, 1]]
    )
    # ground truth at the first rgb time, by hand from groundtruth.txt (linear position)
    gt = np.loadtxt(folder / "groundtruth.txt")
    t0 = ds.frame_timestamps[name][0]
    position = [np.interp(t0, gt[:, 0], gt[:, k]) for k in (1, 2, 3)]
    np.testing.assert_allclose(ds.trajectory(name)[0, :3, 3], position, atol=1e-9)
    i = np.searchsorted(gt[:, 0], t0)
    R_near = Rotation.from_quat(gt[i, 4:8]).as_matrix()  # file order x, y, z, w
    angle = Rotation.from_matrix(ds.trajectory(name)[0, :3, :3] @ R_near.T).magnitude()
    assert angle < 0.01  # within 10 ms of mocap motion of the nearer sample
    for sample in ds:
        validate_sample(sample)


def test_tum_camera_and_undistort(data_root, tmp_path):
    folder = data_root / "real/tum_rgbd/rgbd_dataset_freiburg1_desk_9frames"
    copy = tmp_path / "desk"
    shutil.copytree(folder, copy)
    with pytest.raises(ValueError, match="camera"):
        TumRgbd(copy)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        plain = TumRgbd(copy, camera="freiburg1", depth=None)
        undistorted = TumRgbd(copy, camera="freiburg1", depth=None, undistort=True)
    a, b = plain[0]["image"], undistorted[0]["image"]
    assert a.shape == b.shape and (a - b).abs().mean() > 0.01
    assert not undistorted.distortion("desk").any() and plain.distortion("desk")[0] == 0.2624
    (copy / "rgb" / sorted(p.name for p in (copy / "rgb").iterdir())[0]).write_bytes(b"broken")
    with pytest.raises(OSError, match="png"):
        plain[0]


def _discoman_copy(data_root, tmp_path):
    copy = tmp_path / "000001"
    shutil.copytree(data_root / "real/discoman_sample_000001", copy)
    return copy


DISCOMAN_K = [[460.0, 0.0, 319.5], [0.0, 460.0, 179.5], [0.0, 0.0, 1.0]]


def test_discoman_real_sample(data_root):
    root = data_root / "real/discoman_sample_000001"
    ds = Discoman(root, DISCOMAN_K)
    assert ds.sequences == ["."] and len(ds) == 4
    assert ds.frame_ids(".") == ["000000", "000005", "000010", "000015", "000020"]
    frames = json.loads((root / "0_traj.json").read_text())["trajectory"]["frames"]
    for k, index in enumerate(range(0, 21, 5)):
        state = frames[index]["state"]["global"]
        w, x, y, z = state["orientation"]
        T = np.eye(4)
        T[:3, :3] = Rotation.from_quat([x, y, z, w]).as_matrix()  # scipy: scalar last
        T[:3, 3] = state["position"]
        T[:3, :3] = T[:3, :3] @ np.diag([-1.0, -1.0, 1.0])  # body x left, y up -> camera x right, y down
        np.testing.assert_allclose(ds.trajectory(".")[k], T, atol=1e-6)
    np.testing.assert_array_equal(DISCOMAN_TO_MOVO_CAMERA, np.diag([-1.0, -1.0, 1.0, 1.0]))
    sample = ds[0]
    validate_sample(sample)
    raw = cv2.imread(str(root / "000005_depth.png"), cv2.IMREAD_UNCHANGED)
    np.testing.assert_allclose(sample["depth_next"][0].numpy(), raw / 1000.0, rtol=1e-6)
    assert sample["pose"][2] > 0  # the robot drives forward (+z of movo's camera)
    assert len(Discoman(root, DISCOMAN_K, **{"stride": 2, "step": 2})) == 2


def test_convention_discoman_camera_frame(data_root):
    """The body-axes reading (x left, y up, z forward) is the one the images agree with.

    The intrinsics are not published; fx = fy = 460 px fits best (scan 400-520 px), and at every focal
    length of the scan the chosen convention beats the OpenGL reading (x right, y up, looking along −z)
    and a left-handed reading (x right, y up, z forward) by a wide margin.
    """
    from movo.data import OpenCVDISFlow
    from movo.geometry import rigid_flow

    root = data_root / "real/discoman_sample_000001"
    gl = torch.diag(torch.tensor([-1.0, 1.0, -1.0, 1.0]))  # movo(b) -> movo(OpenGL body) axes
    estimator = OpenCVDISFlow()
    for fx in (400.0, 460.0, 520.0):
        K = [[fx, 0.0, 319.5], [0.0, fx, 179.5], [0.0, 0.0, 1.0]]
        sample = Discoman(root, K).make_sample(".", 0, 4)
        flow = estimator(sample["image"], sample["image_next"])
        T = sample["T_rel"]
        y_flip = torch.diag(torch.tensor([1.0, -1.0, 1.0, 1.0]))
        errors = {}
        T_left_handed = (
            y_flip
            @ (
                torch.diag(torch.tensor([-1.0, -1.0, 1.0, 1.0]))
                @ T
                @ torch.diag(torch.tensor([-1.0, -1.0, 1.0, 1.0]))
            )
            @ y_flip
        )
        for name, T_try in (("movo", T), ("opengl", gl @ T @ gl), ("left_handed", T_left_handed)):
            rigid, valid = rigid_flow(sample["depth"][None], T_try[None], sample["camera_matrix"][None])
            errors[name] = float((rigid[0] - flow).norm(dim=0)[valid[0, 0]].median())
        print(fx, errors)
        assert errors["movo"] < errors["opengl"] and 5 * errors["movo"] < errors["left_handed"]
        if fx == 460.0:
            assert errors["movo"] < 0.5 and errors["opengl"] > 2 * errors["movo"]


def test_discoman_errors_name_the_files(data_root, tmp_path):
    copy = _discoman_copy(data_root, tmp_path)
    with pytest.raises(ValueError, match="camera_matrix"):
        Discoman(copy, np.eye(2))
    (copy / "000010_raycast.jpg").unlink()
    with pytest.raises(FileNotFoundError, match="000010_raycast.jpg"):
        Discoman(copy, DISCOMAN_K)
    with pytest.raises(ValueError, match="flow"):
        Discoman(copy, DISCOMAN_K, flow="files")
    (copy / "0_traj.json").write_text('{"trajectory": {}}')
    with pytest.raises(ValueError, match="0_traj.json"):
        Discoman(copy, DISCOMAN_K)
    with pytest.raises(FileNotFoundError, match="0_traj.json"):
        Discoman(tmp_path / "000001" / "..", DISCOMAN_K, sequences=["elsewhere"])


def test_kitti_bad_arguments_name_the_argument(tmp_path):
    seq = _write_kitti(tmp_path)
    for size in ((24.5, 40), (24, 0), (24,), "24x40"):
        with pytest.raises(ValueError, match=r"image_size must be \(H, W\) with ints >= 1"):
            KittiOdometry(tmp_path, camera=2, image_size=size)
    assert KittiOdometry(tmp_path, camera=2, image_size=[12.0, 20]).image_size == (12, 20)
    with pytest.raises(ValueError, match=r"depth must be 'auto', 'stereo', 'files', None or a depth source"):
        KittiOdometry(tmp_path, camera=2, depth="sensor")
    np.save(seq / "depth_2" / "000001.npy", np.ones((12, 40), np.float32))
    ds = KittiOdometry(tmp_path, camera=2, depth="files")
    with pytest.raises(
        ValueError, match=r"depth_2/000001.npy: depth of shape \(12, 40\) for frame 1, its image is 40x24"
    ):
        ds[0]


def test_kitti_depth_files_unknown_values_are_zero(tmp_path):
    seq = _write_kitti(tmp_path)
    depth = np.full((24, 40), 5.0, np.float32)
    depth[0, :4] = [np.nan, np.inf, -np.inf, -2.0]
    np.save(seq / "depth_2" / "000000.npy", depth)
    sample = KittiOdometry(tmp_path, camera=2, depth="files")[0]
    assert sample["depth"][0, 0, :5].tolist() == [0.0, 0.0, 0.0, 0.0, 5.0]
    assert not sample["valid"][0, 0, :4].any() and sample["valid"][0, 1].all()


def test_readers_accept_a_depth_module(tmp_path):
    from torch import nn

    from movo.data import TorchDepth

    class Plane(nn.Module):
        def forward(self, image):
            return torch.full_like(image[:, :1], 3.0)

    _write_kitti(tmp_path)
    ds = KittiOdometry(tmp_path, camera=2, depth=TorchDepth(Plane()), flow="files")
    sample = ds[0]
    assert sample["depth"].shape == (1, 24, 40) and torch.all(sample["depth_next"] == 3.0)
    assert sample["valid"].sum() == 24 * 40 - 1  # the NaN flow pixel


# -- sequences without ground truth -----------------------------------------------------------------------


def _link(source, target, leave_out=()):
    """A folder of symlinks to ``source``'s entries, without ``leave_out`` (the ground-truth files)."""
    target.mkdir(parents=True)
    for entry in sorted(source.iterdir()):
        if entry.name not in leave_out:
            (target / entry.name).symlink_to(entry)
    return target


KITTI_EXCERPT = "real/kitti_odom_01_000000-000050"


def _assert_same_frames(with_gt, without_gt, sequence, index):
    a, b = with_gt[index], without_gt[index]
    for key in ("image", "image_next", "depth", "depth_next", "camera_matrix", "valid"):
        if key in a or key in b:
            torch.testing.assert_close(b[key], a[key], rtol=0, atol=0, msg=key)
    assert "T_rel" in a and "pose" in a
    assert "T_rel" not in b and "pose" not in b
    assert b["frame"] == a["frame"] and b["sequence"] == sequence
    return a, b


def test_kitti_without_poses_reads_the_same_frames(data_root, tmp_path):
    from movo.data import MissingGroundTruthError

    source = data_root / KITTI_EXCERPT
    times = 0.1036 * np.arange(51) + 0.25
    # the test-sequence layout: sequences/11/ with no poses/ folder at all
    folder = _link(source, tmp_path / "sequences" / "11", leave_out=("poses.txt",))
    (folder / "times.txt").write_text("".join(f"{t:.6e}\n" for t in times))
    size = (94, 310)
    with_gt = KittiOdometry(source, "01", camera=0, image_size=size, step=10)
    without_gt = KittiOdometry(tmp_path, sequences=["11"], camera=0, image_size=size, step=10)
    assert KittiOdometry(tmp_path, camera=0, depth=None).sequences == ["11"]  # None: every folder
    assert with_gt.has_ground_truth("01") and not without_gt.has_ground_truth("11")
    assert without_gt.depth_mode("11") == "stereo" and len(without_gt) == len(with_gt) == 5
    for index in (0, 3):
        _, sample = _assert_same_frames(with_gt, without_gt, "11", index)
        validate_sample(sample)
        assert sample["timestamp"].dtype == torch.float64 and sample["timestamp"].ndim == 0
        assert sample["timestamp"].item() == float(f"{times[10 * index]:.6e}")
    np.testing.assert_array_equal(without_gt.timestamps("11"), np.loadtxt(folder / "times.txt"))
    assert with_gt.timestamps("01") is None and "timestamp" not in with_gt[0]
    with pytest.raises(MissingGroundTruthError, match="'11'"):
        without_gt.trajectory("11")
    with pytest.raises(ValueError, match="no ground-truth"):  # a ValueError subclass
        without_gt.relative_pose("11", 0, 1)
    # a single sequence folder without poses.txt
    single = KittiOdometry(folder, camera=0, depth=None, image_size=size)
    assert single.sequences == ["11"] and not single.has_ground_truth("11")
    assert "T_rel" not in single[0]


def test_kitti_times_file_errors_name_the_line(tmp_path):
    seq = _write_kitti(tmp_path)
    (seq / "times.txt").write_text("0.0\n0.1\nzero\n0.3\n")
    with pytest.raises(ValueError, match=r"times.txt:3: not a number"):
        KittiOdometry(tmp_path, camera=2, depth=None)
    (seq / "times.txt").write_text("0.0\n0.1\n0.1\n0.3\n")
    with pytest.raises(ValueError, match=r"times.txt:3: .*must increase"):
        KittiOdometry(tmp_path, camera=2, depth=None)
    (seq / "times.txt").write_text("0.0\n0.1\n0.2\n")
    with pytest.raises(ValueError, match="3 timestamps .*times.txt but 4 images"):
        KittiOdometry(tmp_path, camera=2, depth=None)


def test_tum_without_groundtruth_reads_the_same_frames(data_root, tmp_path):
    from movo.data import MissingGroundTruthError

    for name, index in (
        ("rgbd_dataset_freiburg1_desk_9frames", 2),
        ("rgbd_dataset_freiburg1_rpy_200frames", 150),
    ):
        source = data_root / "real/tum_rgbd" / name
        copy = _link(source, tmp_path / name, leave_out=("groundtruth.txt",))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            with_gt = TumRgbd(source, image_size=(120, 160))
            without_gt = TumRgbd(copy, image_size=(120, 160))
        assert not without_gt.has_ground_truth(name) and with_gt.has_ground_truth(name)
        # without ground truth every associated rgb frame is kept; with it, those inside the mocap span
        kept = np.isin(without_gt.frame_timestamps[name], with_gt.frame_timestamps[name])
        np.testing.assert_array_equal(without_gt.frame_timestamps[name][kept], with_gt.frame_timestamps[name])
        offset = int(np.argmax(kept))
        listed = {round(t, 6) for t, _ in read_tum_list(source / "rgb.txt")}
        assert {round(t, 6) for t in without_gt.timestamps(name)} <= listed
        a = with_gt[index]
        b = without_gt[index + offset]
        for key in ("image", "image_next", "depth", "depth_next", "camera_matrix", "valid"):
            torch.testing.assert_close(b[key], a[key], rtol=0, atol=0, msg=key)
        assert "T_rel" not in b and "pose" not in b and "T_rel" in a
        assert b["timestamp"].dtype == torch.float64
        assert b["timestamp"].item() == a["timestamp"].item() == with_gt.frame_timestamps[name][index]
        rgb_file = with_gt._rgb[name][index]
        assert a["timestamp"].item() == float(rgb_file.stem)  # rgb/<timestamp>.png
        validate_sample(b)
        with pytest.raises(MissingGroundTruthError, match=name):
            without_gt.trajectory(name)


def test_discoman_without_trajectory_reads_the_same_frames(data_root, tmp_path):
    from movo.data import MissingGroundTruthError

    source = data_root / "real/discoman_sample_000001"
    copy = _link(source, tmp_path / "000001", leave_out=("0_traj.json", "camera_gt.csv"))
    with_gt = Discoman(source, DISCOMAN_K)
    without_gt = Discoman(tmp_path, DISCOMAN_K)
    assert without_gt.sequences == ["000001"]
    assert without_gt.frame_ids("000001") == with_gt.frame_ids(".")
    assert not without_gt.has_ground_truth("000001") and with_gt.has_ground_truth(".")
    for index in range(len(with_gt)):
        a, b = with_gt[index], without_gt[index]
        for key in ("image", "image_next", "depth", "depth_next", "camera_matrix", "valid"):
            torch.testing.assert_close(b[key], a[key], rtol=0, atol=0, msg=key)
        assert "T_rel" not in b and "pose" not in b and "timestamp" not in b
    # with the JSON, frame k is entry 5k at delta_time seconds per entry
    delta = json.loads((source / "0_traj.json").read_text())["trajectory"]["delta_time"]
    np.testing.assert_allclose(with_gt.timestamps("."), [5 * k * delta for k in range(5)], rtol=1e-15)
    assert with_gt[2]["timestamp"].item() == 10 * delta
    assert without_gt.timestamps("000001") is None
    with pytest.raises(MissingGroundTruthError, match="000001"):
        without_gt.trajectory("000001")
    (copy / "000010_depth.png").unlink()
    with pytest.raises(FileNotFoundError, match="000010_depth.png"):
        Discoman(tmp_path, DISCOMAN_K)


def test_readers_take_flow_estimators_by_name(tmp_path):
    from movo.data import OpenCVDISFlow

    _write_kitti(tmp_path)
    ds = KittiOdometry(tmp_path, camera=2, depth="files", flow="dis")
    assert isinstance(ds.flow_estimator, OpenCVDISFlow)
    sample = ds[1]
    expected = OpenCVDISFlow()(sample["image"], sample["image_next"])
    torch.testing.assert_close(sample["flow"], torch.where(torch.isfinite(expected), expected, 0.0))
    with pytest.raises(ValueError, match="flow='raft'.*dis"):
        KittiOdometry(tmp_path, camera=2, flow="raft")
    with pytest.raises(TypeError, match="flow"):
        KittiOdometry(tmp_path, camera=2, flow=3)


def test_tum_and_discoman_take_flow_names(data_root):
    folder = data_root / "real/tum_rgbd/rgbd_dataset_freiburg1_desk_9frames"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ds = TumRgbd(folder, image_size=(60, 80), flow="farneback")
        assert ds[0]["flow"].shape == (2, 60, 80)
        with pytest.raises(ValueError, match="flow='files'"):
            TumRgbd(folder, flow="files")
    ds = Discoman(data_root / "real/discoman_sample_000001", DISCOMAN_K, image_size=(45, 80), flow="dis")
    assert ds[0]["flow"].shape == (2, 45, 80)


def test_default_collate_batches_samples_without_ground_truth(tmp_path):
    from torch.utils.data import DataLoader

    seq = _write_kitti(tmp_path)
    (tmp_path / "poses" / "00.txt").unlink()
    ds = KittiOdometry(tmp_path, camera=2, depth="files", flow="files")
    batch = next(iter(DataLoader(ds, batch_size=3)))
    validate_sample(batch, batched=True)
    assert "T_rel" not in batch and "pose" not in batch
    assert batch["timestamp"].dtype == torch.float64 and batch["timestamp"].shape == (3,)
    np.testing.assert_array_equal(batch["timestamp"].numpy(), np.loadtxt(seq / "times.txt")[:3])
    assert batch["sequence"] == ["00"] * 3 and batch["frame"].tolist() == [0, 1, 2]


# -- bad data is refused, naming the file (and line) ------------------------------------------------------


def _replace_line(path, number, text):
    lines = path.read_text().splitlines()
    lines[number - 1] = text
    path.write_text("\n".join(lines) + "\n")


def test_kitti_poses_with_nan_or_non_rigid_rows_are_refused(kitti_01_copy, tmp_path):
    poses = kitti_01_copy / "poses.txt"
    good = poses.read_text()
    values = good.splitlines()[6].split()
    values[3] = "nan"  # tx of frame 6
    _replace_line(poses, 7, " ".join(values))
    with pytest.raises(ValueError, match=r"poses\.txt:7: non-finite value"):
        KittiOdometry(kitti_01_copy, "01", camera=0, depth=None)
    # A rotation scaled by 1.01 is no rotation: T_rel would stretch the scene.
    row = np.array(good.splitlines()[9].split(), dtype=np.float64).reshape(3, 4)
    row[:, :3] *= 1.01
    poses.write_text(good)
    _replace_line(poses, 10, " ".join(f"{v:.12e}" for v in row.ravel()))
    with pytest.raises(ValueError, match=r"poses\.txt:10: rotation is not orthonormal"):
        KittiOdometry(kitti_01_copy, "01", camera=0, depth=None)
    # The multi-sequence layout reads poses/NN.txt the same way.
    _write_kitti(tmp_path / "kitti")
    _replace_line(tmp_path / "kitti" / "poses" / "00.txt", 2, " ".join(["0"] * 12))  # R = 0
    with pytest.raises(ValueError, match=r"00\.txt:2: rotation is not orthonormal"):
        KittiOdometry(tmp_path / "kitti", camera=0, depth=None)


def test_tum_ground_truth_with_nan_or_a_zero_quaternion_is_refused(tum_desk_copy):
    gt = tum_desk_copy / "groundtruth.txt"
    good = gt.read_text()
    t0 = min(float(p.stem) for p in (tum_desk_copy / "rgb").iterdir())
    # The first mocap line after frame 0: frame 0's pose is interpolated from it.
    number = next(
        n
        for n, line in enumerate(good.splitlines(), start=1)
        if not line.startswith("#") and float(line.split()[0]) >= t0
    )
    fields = good.splitlines()[number - 1].split()
    _replace_line(gt, number, " ".join([fields[0], "nan", *fields[2:]]))
    with pytest.raises(ValueError, match=rf"groundtruth\.txt:{number}: non-finite value"):
        TumRgbd(tum_desk_copy, camera="freiburg1")
    gt.write_text(good)
    _replace_line(gt, number, " ".join([*fields[:4], "0", "0", "0", "0"]))
    with pytest.raises(ValueError, match=rf"groundtruth\.txt:{number}: quaternion norm 0 is \(near\) zero"):
        TumRgbd(tum_desk_copy, camera="freiburg1")


def test_discoman_poses_that_are_not_numbers_or_not_rotations_are_refused(data_root, tmp_path):
    copy = _discoman_copy(data_root, tmp_path)
    good = json.loads((copy / "0_traj.json").read_text())
    data = json.loads(json.dumps(good))
    state = data["trajectory"]["frames"][5]["state"]["global"]
    state["orientation"] = [1.05 * q for q in state["orientation"]]  # norm 1.05: not a rotation
    (copy / "0_traj.json").write_text(json.dumps(data))
    with pytest.raises(ValueError, match=r"0_traj\.json: frame 5 \(id 000005\): .*not a unit quaternion"):
        Discoman(copy, DISCOMAN_K)
    data = json.loads(json.dumps(good))
    data["trajectory"]["frames"][10]["state"]["global"]["position"][1] = "0.5 m"
    (copy / "0_traj.json").write_text(json.dumps(data))
    with pytest.raises(ValueError, match=r"0_traj\.json: frame 10: orientation/position are not numbers"):
        Discoman(copy, DISCOMAN_K)


def test_kitti_frames_of_mixed_sizes_are_refused(tmp_path):
    # Frame 2 at 30x50 in a 24x40 sequence would be resized with the 24x40 intrinsics.
    seq = _write_kitti(tmp_path)
    cv2.imwrite(str(seq / "image_2" / "000002.png"), np.zeros((30, 50, 3), np.uint8))
    with pytest.raises(
        ValueError, match=r"image_2/000002\.png: frame of 50x30 pixels, but .*000000\.png is 40x24"
    ):
        KittiOdometry(tmp_path, camera=2, depth=None)
    # The stereo partner must have the size of the chosen camera's frames.
    for i in range(4):
        cv2.imwrite(str(seq / "image_1" / f"{i:06d}.png"), np.zeros((12, 20), np.uint8))
    with pytest.raises(ValueError, match=r"image_1: stereo partner frames of 20x12 pixels, but .*40x24"):
        KittiOdometry(tmp_path, camera=0, depth="stereo")
    assert KittiOdometry(tmp_path, camera=0, depth=None).native_size("00") == (24, 40)


def test_kitti_calib_missing_its_first_line_is_refused(kitti_01_copy):
    # The excerpt's calib.txt is unlabelled (P0, P1): without line 1, P1 (t = -fx * 0.54 m) reads as P0.
    calib = kitti_01_copy / "calib.txt"
    calib.write_text(calib.read_text().splitlines()[1] + "\n")
    with pytest.raises(ValueError, match=r"calib\.txt:1: P0 must be K \[I \| 0\].*-386\.1448.*first line"):
        KittiOdometry(kitti_01_copy, "01", camera=0, depth=None)


def test_kitti_calib_values_are_checked(tmp_path):
    good = np.hstack([K, np.zeros((3, 1))]).ravel()
    calib = tmp_path / "calib.txt"
    for P0, message in (
        (np.zeros(12), r"calib\.txt:1: P0 is not a rectified projection"),  # singular
        (good * np.r_[-1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1], r"calib\.txt:1: P0 is not a rectified"),  # fx < 0
        (np.r_[good[:8], 0.3, good[9:]], r"calib\.txt:1: P0 is not a rectified"),  # K[2, 0] != 0
        (np.r_[good[:2], np.nan, good[3:]], r"calib\.txt:1: P0 has non-finite values"),
    ):
        calib.write_text(" ".join(map(str, P0)) + "\n" + " ".join(map(str, good)) + "\n")
        with pytest.raises(ValueError, match=message):
            read_kitti_calib(calib)
    calib.write_text(f"P0: {' '.join(map(str, good))}\nP2: {' '.join(map(str, np.zeros(12)))}\n")
    with pytest.raises(ValueError, match=r"calib\.txt:2: P2 is not a rectified projection"):
        read_kitti_calib(calib)


def test_kitti_times_with_text_are_refused(tmp_path):
    seq = _write_kitti(tmp_path)
    _replace_line(seq / "times.txt", 2, "1.036224e-01s")
    with pytest.raises(ValueError, match=r"times\.txt:2: not a number"):
        KittiOdometry(tmp_path, camera=0, depth=None)


# -- integer sequence names (YAML's unquoted 00, 02) ------------------------------------------------------


def test_convention_integer_sequence_names_are_kittis_two_digit_names(tmp_path, tum_desk_copy, data_root):
    from movo.data import sequence_name

    assert [sequence_name(n) for n in (0, 2, 10, "08", "rgbd_dataset_freiburg1_desk")] == [
        "00",
        "02",
        "10",
        "08",
        "rgbd_dataset_freiburg1_desk",
    ]
    with pytest.raises(TypeError, match="1.5"):
        sequence_name(1.5)
    with pytest.raises(ValueError, match="-1"):
        sequence_name(-1)
    _write_kitti(tmp_path / "kitti", name="00")
    _write_kitti(tmp_path / "kitti", name="02")
    ds = KittiOdometry(tmp_path / "kitti", sequences=[0, 2], camera=0, depth=None, split={"val": [2]})
    assert ds.sequences == ["00", "02"]
    assert KittiOdometry(
        tmp_path / "kitti", sequences="val", camera=0, depth=None, split={"val": [2]}
    ).sequences == ["02"]
    tum_root = tmp_path / "tum"
    tum_root.mkdir()
    tum_desk_copy.rename(tum_root / "01")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert TumRgbd(tum_root, sequences=[1], camera="freiburg1").sequences == ["01"]
    discoman_root = tmp_path / "discoman"
    shutil.copytree(data_root / "real/discoman_sample_000001", discoman_root / "03")
    assert Discoman(discoman_root, DISCOMAN_K, sequences=[3]).sequences == ["03"]
    with pytest.raises(FileNotFoundError, match=r"\['04'\].*quote the names"):
        Discoman(discoman_root, DISCOMAN_K, sequences=[4])


def test_tum_ground_truth_with_a_repeated_timestamp_is_read_with_a_warning(tum_desk_copy):
    # The official fr2/desk groundtruth.txt repeats a timestamp; evo and the TUM tools read it.
    reference = TumRgbd(tum_desk_copy, camera="freiburg1")
    gt = tum_desk_copy / "groundtruth.txt"
    lines = gt.read_text().splitlines()
    number = next(n for n, line in enumerate(lines, start=1) if not line.startswith("#"))
    lines.insert(number, lines[number - 1])  # the first pose line, twice
    gt.write_text("\n".join(lines) + "\n")
    with pytest.warns(UserWarning, match=rf"groundtruth\.txt.*line {number + 1}"):
        repeated = TumRgbd(tum_desk_copy, camera="freiburg1")
    assert len(repeated) == len(reference)
    np.testing.assert_array_equal(repeated.trajectory(repeated.sequences[0]), reference.trajectory("desk"))
