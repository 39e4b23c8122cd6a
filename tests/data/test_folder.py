"""Frame folders (a user's own footage): round trip of synthetic frames, real TUM / KITTI frames, errors."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import torch

from movo.data import (
    FrameFolder,
    KittiOdometry,
    MissingGroundTruthError,
    SyntheticDataset,
    TumRgbd,
    validate_sample,
)
from movo.data.calib import read_folder_calib
from movo.metrics import write_trajectory

cv2 = pytest.importorskip("cv2")


def _numbers(*values) -> str:
    """Numbers as text that reads back to the same float64."""
    return " ".join(repr(float(v)) for v in values)


def _to_uint8(image: torch.Tensor) -> np.ndarray:
    return (image.permute(1, 2, 0).numpy() * 255.0).round().astype(np.uint8)


def _write_synthetic(folder, frames=4, depth="npy", times=True, poses=True, size=(24, 32), seed=0):
    """Frames of a synthetic sequence in the frame-folder layout; returns the dataset and the frames."""
    dataset = SyntheticDataset("indoor", sequence_length=frames, image_size=size, seed=seed)
    name = dataset.sequences[0]
    (folder / "images").mkdir(parents=True)
    (folder / "depth").mkdir()
    images, depths = [], []
    for t in range(frames):
        sample = dataset.make_sample(name, min(t, frames - 2), min(t, frames - 2) + 1)
        image, d = (
            (sample["image"], sample["depth"])
            if t < frames - 1
            else (sample["image_next"], sample["depth_next"])
        )
        images.append(_to_uint8(image))
        cv2.imwrite(str(folder / "images" / f"{t:06d}.png"), cv2.cvtColor(images[-1], cv2.COLOR_RGB2BGR))
        if depth == "npy":
            depths.append(d[0].numpy().astype(np.float32))
            np.save(folder / "depth" / f"{t:06d}.npy", depths[-1])
        else:  # 16-bit PNG, 5000 units per metre (TUM's scale)
            raw = np.round(d[0].numpy().astype(np.float64) * 5000.0).astype(np.uint16)
            cv2.imwrite(str(folder / "depth" / f"{t:06d}.png"), raw)
            depths.append((raw.astype(np.float64) / 5000.0).astype(np.float32))
    K = dataset.camera_matrix.double().numpy()
    calib = f"{_numbers(K[0, 0], K[1, 1], K[0, 2], K[1, 2])}\n"
    if depth != "npy":
        calib += "depth_scale 5000\n"
    (folder / "calib.txt").write_text(calib)
    if times:
        (folder / "times.txt").write_text("".join(f"{_numbers(t)}\n" for t in dataset.timestamps(name)))
    if poses:
        write_trajectory(folder / "poses.txt", dataset.trajectory(name))
    return dataset, name, np.stack(images), np.stack(depths)


@pytest.mark.parametrize("depth", ["npy", "png"])
def test_synthetic_frames_read_back_exactly(tmp_path, depth):
    dataset, name, images, depths = _write_synthetic(tmp_path / "walk", depth=depth)
    ds = FrameFolder(tmp_path / "walk")
    assert ds.sequences == ["walk"] and len(ds) == 3 and ds.depth_mode("walk") == "files"
    assert ds.has_ground_truth("walk")
    assert torch.equal(ds.camera_matrix("walk"), dataset.camera_matrix.float())
    np.testing.assert_array_equal(ds.timestamps("walk"), dataset.timestamps(name))
    for index in range(len(ds)):
        sample = ds[index]
        validate_sample(sample)
        expected = dataset.make_sample(name, index, index + 1)
        assert torch.equal(sample["image"], torch.from_numpy(images[index]).permute(2, 0, 1).float() / 255.0)
        assert torch.equal(sample["depth"][0], torch.from_numpy(depths[index]))
        assert torch.equal(sample["depth_next"][0], torch.from_numpy(depths[index + 1]))
        assert torch.equal(sample["T_rel"], expected["T_rel"]) and torch.equal(
            sample["pose"], expected["pose"]
        )
        assert sample["timestamp"].dtype == torch.float64
        assert sample["timestamp"].item() == dataset.timestamps(name)[index]
        assert torch.equal(sample["valid"], sample["depth"] > 0)
    np.testing.assert_array_equal(ds.trajectory("walk"), dataset.trajectory(name))


def test_folder_of_folders_without_times_or_poses(tmp_path):
    _write_synthetic(tmp_path / "b", times=False, poses=False, seed=1)
    _write_synthetic(tmp_path / "a", seed=2)
    (tmp_path / "notes").mkdir()  # not a frame folder: ignored
    ds = FrameFolder(tmp_path, depth=None, image_size=(12, 16))
    assert ds.sequences == ["a", "b"] and len(ds) == 6
    assert ds.has_ground_truth("a") and not ds.has_ground_truth("b")
    assert ds.timestamps("b") is None
    sample = ds.make_sample("b", 0, 2)
    assert sample["image"].shape == (3, 12, 16)
    assert not {"T_rel", "pose", "timestamp", "depth"} & set(sample)
    with pytest.raises(MissingGroundTruthError, match="'b'"):
        ds.trajectory("b")
    assert FrameFolder(tmp_path, sequences=["b"]).sequences == ["b"]
    with pytest.raises(FileNotFoundError, match=r"\['c'\]"):
        FrameFolder(tmp_path, sequences=["c"])


def test_tum_poses_are_associated_to_the_frame_times(tmp_path):
    dataset, name, _, _ = _write_synthetic(tmp_path / "walk", poses=False)
    times = dataset.timestamps(name)
    T = dataset.trajectory(name)
    # a 30 Hz mocap file offset by 4 ms, with one extra pose before the first frame
    stamps = np.concatenate([[times[0] - 0.5], times + 0.004])
    poses = np.concatenate([np.eye(4)[None], T])
    write_trajectory(tmp_path / "walk" / "poses.txt", poses, format="tum", timestamps=stamps)
    ds = FrameFolder(tmp_path / "walk")
    np.testing.assert_allclose(ds.trajectory("walk"), T, atol=1e-12)  # TUM quaternions: rounding only
    with pytest.raises(ValueError, match="no pose within 0.002 s, the first frame 0"):
        FrameFolder(tmp_path / "walk", max_time_difference=0.002)
    (tmp_path / "walk" / "times.txt").unlink()
    with pytest.raises(ValueError, match="poses.txt is a TUM file .*needs times.txt"):
        FrameFolder(tmp_path / "walk")


def test_distorted_frames_are_undistorted_once_per_sequence(tmp_path):
    _, _, images, depths = _write_synthetic(tmp_path / "walk")
    K = read_folder_calib(tmp_path / "walk" / "calib.txt").camera_matrix
    dist = np.array([0.1, -0.05, 0.001, 0.002, 0.0])
    (tmp_path / "walk" / "calib.txt").write_text(
        f"{_numbers(K[0, 0], K[1, 1], K[0, 2], K[1, 2])} " + _numbers(*dist[:4]) + "\n"
    )
    ds = FrameFolder(tmp_path / "walk")
    np.testing.assert_array_equal(ds.calibration("walk").distortion, dist)
    sample = ds[1]
    map_x, map_y = cv2.initUndistortRectifyMap(K, dist, None, K, (32, 24), cv2.CV_32FC1)
    expected = cv2.remap(images[1], map_x, map_y, cv2.INTER_LINEAR)  # onto the same K
    np.testing.assert_array_equal(_to_uint8(sample["image"]), expected)
    assert np.abs(expected.astype(float) - images[1]).mean() > 1.0  # the distortion is visible
    # cv2.undistort (fixed-point maps) agrees up to its rounding
    assert np.abs(cv2.undistort(images[1], K, dist).astype(float) - expected).mean() < 0.5
    nearest = cv2.remap(depths[1], map_x, map_y, cv2.INTER_NEAREST)
    np.testing.assert_array_equal(sample["depth"][0].numpy(), nearest)
    assert len(ds._maps) == 1
    torch.testing.assert_close(ds.camera_matrix("walk"), torch.from_numpy(K).float())


def test_errors_name_the_file_and_line(tmp_path, monkeypatch):
    folder = tmp_path / "walk"
    _write_synthetic(folder)
    calib = folder / "calib.txt"
    good = calib.read_text()

    def refuses(error, match, **kwargs):
        with pytest.raises(error, match=match):
            FrameFolder(folder, **kwargs)[0]

    calib.unlink()
    refuses(FileNotFoundError, "calib.txt")
    calib.write_text("500 500 16\n")
    refuses(ValueError, r"calib.txt:1: expected 'fx fy cx cy \[k1 k2 p1 p2 \[k3\]\]' .*got 3 values")
    calib.write_text("500 500 16 oops\n")
    refuses(ValueError, r"calib.txt:1: value 4 is not a number: 'oops'")
    calib.write_text("# my phone\n-500 500 16 12\n")
    refuses(ValueError, r"calib.txt:2: focal lengths must be at least 0.001 pixels, got fx=-500")
    calib.write_text(good + "\nfocal 3\n")
    refuses(ValueError, r"calib.txt:3: unknown setting 'focal'")
    calib.write_text(good + "baseline -0.1\n")
    refuses(ValueError, r"calib.txt:2: baseline must be positive")
    calib.write_text(good + "depth_scale 1000\ndepth_scale 5000\n")
    refuses(ValueError, r"calib.txt:3: depth_scale given twice")
    calib.write_text(good.strip() + " 0.1 0 0 0\n")
    monkeypatch.setattr("movo.data.folder.cv2", None)
    refuses(ImportError, r"calib.txt: distortion .*needs OpenCV")
    monkeypatch.undo()
    calib.write_text(good)

    times = folder / "times.txt"
    good_times = times.read_text()
    times.write_text(good_times + "0.9\n")
    refuses(ValueError, r"times.txt has 5 timestamps but .*images has 4 frames")
    times.write_text(good_times.replace("\n", "\nnow\n", 1))
    refuses(ValueError, r"times.txt:2: not a number: 'now'")
    times.write_text(good_times)

    poses = folder / "poses.txt"
    good_poses = poses.read_text()
    poses.write_text("".join(good_poses.splitlines(keepends=True)[:3]))
    refuses(ValueError, r"poses.txt has 3 poses .*but 4 frames")
    poses.write_text(good_poses.replace(" ", " x", 1))
    refuses(ValueError, r"poses.txt:1: not a number")
    poses.write_text(good_poses)

    depth = folder / "depth" / "000002.npy"
    np.save(depth, np.ones((12, 16), np.float32))
    with pytest.raises(
        ValueError, match=r"000002.npy: depth of shape \(12, 16\) for frame 2, its image is 32x24"
    ):
        FrameFolder(folder)[1]
    np.save(depth, np.ones((24, 32)))
    with pytest.raises(ValueError, match="000002.npy: depth .npy files hold float32 metres, got float64"):
        FrameFolder(folder)[2]
    depth.unlink()
    refuses(FileNotFoundError, r"depth file missing for frame 000002.png: .*depth/000002.png or .npy")
    refuses(FileNotFoundError, "depth='stereo' needs left/ and right/", depth="stereo")

    cv2.imwrite(str(folder / "images" / "000003.png"), np.zeros((24, 30, 3), np.uint8))
    ds = FrameFolder(folder, depth=None)
    ds[1]  # frames 1 and 2: fine
    with pytest.raises(
        ValueError, match=r"000003.png: frame 3 is 30x24 pixels, frame 0 \(000000.png\) is 32x24"
    ):
        ds[2]
    with pytest.raises(ValueError, match="depth must be"):
        FrameFolder(folder, depth="sensor")
    with pytest.raises(FileNotFoundError, match="no frame folder"):
        FrameFolder(folder / "images")


def test_calib_values_beyond_any_camera_and_a_byte_order_mark(tmp_path):
    folder = tmp_path / "walk"
    _write_synthetic(folder)
    calib = folder / "calib.txt"
    good = calib.read_text()
    fx, rest = good.split(" ", 1)
    for value, match in (
        ("1e300", r"value 1 is 1e300, beyond the 1e\+12"),
        ("1e-300", "focal lengths must be at least 0.001 pixels, got fx=1e-300"),
    ):
        calib.write_text(f"{value} {rest}")
        with pytest.raises(ValueError, match=f"calib.txt:1: {match}"):
            FrameFolder(folder)
    calib.write_text("\ufeff" + good, encoding="utf-8")  # saved by an editor that writes a BOM
    np.testing.assert_array_equal(
        FrameFolder(folder).native_camera_matrix("walk"),
        read_folder_calib(tmp_path / "walk" / "calib.txt").camera_matrix,
    )
    assert read_folder_calib(calib).camera_matrix[0, 0] == float(fx)


def test_messages_print_plain_numbers(tmp_path):
    folder = tmp_path / "walk"
    _write_synthetic(folder)
    times = (folder / "times.txt").read_text().split()
    write_trajectory(
        folder / "poses.txt", np.eye(4)[None].repeat(4, 0), "tum", timestamps=[50.0 + i for i in range(4)]
    )
    with pytest.raises(
        ValueError, match=rf"the first frame 0 at {float(times[0])!r} s \(times.txt\)"
    ) as error:
        FrameFolder(folder)
    assert "np.float64" not in str(error.value)


def test_stereo_needs_a_baseline(tmp_path):
    folder = tmp_path / "rig"
    _write_synthetic(folder, poses=False)
    (folder / "images").rename(folder / "left")
    (folder / "right").mkdir()
    for path in sorted((folder / "left").iterdir()):
        (folder / "right" / path.name).write_bytes(path.read_bytes())
    (folder / "right" / "000001.png").rename(folder / "right" / "000009.png")
    with pytest.raises(ValueError, match="left/ and right/ hold different file names"):
        FrameFolder(folder)
    (folder / "right" / "000009.png").rename(folder / "right" / "000001.png")
    import shutil

    shutil.rmtree(folder / "depth")
    assert FrameFolder(folder).depth_mode("rig") is None  # auto: no baseline, no depth
    with pytest.raises(ValueError, match=r"calib.txt: depth='stereo' needs a 'baseline B' line"):
        FrameFolder(folder, depth="stereo")
    with (folder / "calib.txt").open("a") as f:
        f.write("baseline 0.1\n")
    ds = FrameFolder(folder)
    assert ds.depth_mode("rig") == "stereo" and ds[0]["depth"].shape == (1, 24, 32)


def test_folder_datamodule_and_a_depth_module(tmp_path):
    from torch import nn

    from movo.data import TorchDepth
    from movo.lightning import FolderDataModule

    _write_synthetic(tmp_path / "a", poses=False)
    _write_synthetic(tmp_path / "b", seed=3)

    class Plane(nn.Module):
        def forward(self, image):
            return torch.full_like(image[:, :1], 2.0)

    ds = FrameFolder(tmp_path / "a", depth=TorchDepth(Plane()), flow="farneback")
    assert torch.all(ds[0]["depth"] == 2.0) and ds[0]["flow"].shape == (2, 24, 32)
    dm = FolderDataModule(
        root=tmp_path, train_sequences=["b"], predict_sequences=["a"], image_size=(16, 24), batch_size=2
    )
    dm.setup("fit")
    batch = next(iter(dm.train_dataloader()))
    assert batch["flow"].shape == (2, 2, 16, 24) and batch["T_rel"].shape == (2, 4, 4)
    dm.setup("predict")
    batch = next(iter(dm.predict_dataloader()))
    assert "T_rel" not in batch and batch["timestamp"].dtype == torch.float64
    with pytest.raises(ValueError, match="no flow files"):
        FolderDataModule(root=tmp_path, flow="files")


# -- real frames ---------------------------------------------------------------------------------------

TUM_DESK = "real/tum_rgbd/rgbd_dataset_freiburg1_desk_9frames"
KITTI_EXCERPT = "real/kitti_odom_01_000000-000050"


def _tum_folder(data_root, folder, times=True):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        tum = TumRgbd(data_root / TUM_DESK, image_size=(120, 160))
    name = tum.sequences[0]
    (folder / "images").mkdir(parents=True)
    (folder / "depth").mkdir()
    for rgb, depth in zip(tum._rgb[name], tum._depth_files[name]):
        (folder / "images" / rgb.name).symlink_to(rgb)
        (folder / "depth" / f"{rgb.stem}.png").symlink_to(depth)  # depth named after its rgb frame
    (folder / "calib.txt").write_text("517.3 516.5 318.6 255.3\ndepth_scale 5000\n")
    if times:
        (folder / "times.txt").write_text("".join(f"{_numbers(t)}\n" for t in tum.frame_timestamps[name]))
    return tum, name


def test_tum_rgbd_frames_as_a_folder(data_root, tmp_path):
    tum, name = _tum_folder(data_root, tmp_path / "desk")
    times = tum.frame_timestamps[name]
    write_trajectory(tmp_path / "desk" / "poses.txt", tum.trajectory(name), format="tum", timestamps=times)
    ds = FrameFolder(tmp_path / "desk", image_size=(120, 160))
    assert len(ds) == len(tum) == 8 and ds.depth_mode("desk") == "files"
    assert torch.equal(ds.camera_matrix("desk"), tum.camera_matrix(name))
    for index in (0, 5):
        a, b = tum[index], ds[index]
        for key in ("image", "image_next", "depth", "depth_next", "valid"):
            assert torch.equal(b[key], a[key]), key
        torch.testing.assert_close(b["T_rel"], a["T_rel"], atol=1e-6, rtol=0)
        assert b["timestamp"].item() == a["timestamp"].item() == times[index]
    # the same frames without times.txt and poses.txt
    _tum_folder(data_root, tmp_path / "plain", times=False)
    plain = FrameFolder(tmp_path / "plain", image_size=(120, 160))
    sample = plain[5]
    assert not {"timestamp", "T_rel", "pose"} & set(sample) and plain.timestamps("plain") is None
    assert torch.equal(sample["depth"], tum[5]["depth"])


def test_kitti_stereo_pair_as_a_folder(data_root, tmp_path):
    source = data_root / KITTI_EXCERPT
    size = (94, 310)
    kitti = KittiOdometry(source, "01", camera=0, depth="stereo", image_size=size, step=25)
    folder = tmp_path / "drive"
    folder.mkdir()
    (folder / "left").symlink_to(source / "image_0")
    (folder / "right").symlink_to(source / "image_1")
    (folder / "poses.txt").symlink_to(source / "poses.txt")
    K = kitti.native_camera_matrix("01")
    (folder / "calib.txt").write_text(
        f"{_numbers(K[0, 0], K[1, 1], K[0, 2], K[1, 2])}\nbaseline {_numbers(kitti.baseline('01'))}\n"
    )
    ds = FrameFolder(folder, image_size=size, step=25)
    assert ds.depth_mode("drive") == "stereo" and len(ds) == len(kitti) == 2
    assert torch.equal(ds.camera_matrix("drive"), kitti.camera_matrix("01"))
    for index in range(2):
        a, b = kitti[index], ds[index]
        for key in ("image", "image_next", "depth", "depth_next", "valid", "T_rel", "pose"):
            assert torch.equal(b[key], a[key]), key
        assert "timestamp" not in b
    (folder / "poses.txt").unlink()
    (folder / "poses.txt").write_text(
        "".join((source / "poses.txt").read_text().splitlines(keepends=True)[:50])
    )
    with pytest.raises(ValueError, match="poses.txt has 50 poses .*but 51 frames"):
        FrameFolder(folder)
