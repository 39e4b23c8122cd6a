"""``movo odometry --rerun FILE.rrd``: the recording, read back from the file, holds what the run saw and
estimated (frames, depth, flow, the seven motion maps, cameras, trajectories, ground truth)."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
import torch

from movo.geometry import MOTION_MAP_CHANNELS, motion_maps
from movo.metrics import read_trajectory
from movo.testing import assert_docstring_examples
from movo.vo.cli import main
from movo.vo.rerun_log import flow_to_rgb

from .conftest import write_frame_folder as _write_frame_folder

rerun = pytest.importorskip("rerun", reason="the rerun extra (pip install -e '.[rerun]')")
cv2 = pytest.importorskip("cv2")


def _read(path) -> dict[str, dict[int | None, dict[str, object]]]:
    """entity -> frame (None: static) -> component column -> value, from an .rrd file."""
    from rerun.chunk import RrdReader

    entities: dict[str, dict[int | None, dict[str, object]]] = {}
    for chunk in RrdReader(str(path)).store().stream():
        batch = chunk.to_record_batch()
        # only the frame index and the components: the log-time column is nanoseconds, which pyarrow
        # turns into Python objects only with pandas installed
        table = {
            name: batch.column(name).to_pylist()
            for name in batch.schema.names
            if name == "frame" or ":" in name
        }
        frames = table.get("frame", [None] * chunk.num_rows)
        for row, frame in enumerate(frames):
            components = entities.setdefault(chunk.entity_path, {}).setdefault(frame, {})
            for column, values in table.items():
                if ":" in column and values[row] is not None:
                    components[column] = values[row]
    return entities


def _tensor(components, shape) -> np.ndarray:
    (data,) = components["Tensor:data"]
    assert list(data["shape"]) == list(shape)
    return np.asarray(data["buffer"], dtype=np.float32).reshape(shape)  # float32 values, read as floats


def test_recording_of_a_frame_folder_with_ground_truth(tmp_path):
    root = tmp_path / "walk"
    truth = _write_frame_folder(root, seed=1)  # 6 frames of 48 x 64, exact depth, poses.txt
    out, rrd = tmp_path / "out", tmp_path / "run.rrd"
    code = main(
        ["--dataset", "folder", "--root", str(root), "--method", "least_squares", "--batch-size", "2"]
        + ["--out", str(out), "--no-progress", "--rerun", str(rrd)]
    )
    assert code == 0
    entities = _read(rrd)
    maps = [f"walk/motion_maps/{name.replace('|', '_')}" for name in MOTION_MAP_CHANNELS]
    expected = [
        "walk/world",
        "walk/world/camera",
        "walk/world/camera/image",
        "walk/world/camera/image/depth",
        "walk/world/trajectory/estimate",
        "walk/world/trajectory/ground_truth",
        "walk/flow",
        "walk/flow/uv",
        *maps,
    ]
    assert set(expected) <= {e.lstrip("/") for e in entities}
    entities = {e.lstrip("/"): v for e, v in entities.items()}
    # Images of the 5 pairs at frames 0..4; a camera at every frame 0..5.
    assert sorted(entities["walk/flow/uv"]) == [0, 1, 2, 3, 4]
    assert sorted(entities["walk/world/camera"]) == [0, 1, 2, 3, 4, 5]

    # The cameras are the trajectory the run wrote, and the estimate's line ends at the last one.
    estimate = read_trajectory(out / "walk.txt").poses
    for frame, components in entities["walk/world/camera"].items():
        np.testing.assert_allclose(
            components["Transform3D:translation"][0], estimate[frame, :3, 3], atol=1e-5
        )
        mat = np.asarray(components["Transform3D:mat3x3"][0]).reshape(3, 3).T  # stored column-major
        np.testing.assert_allclose(mat, estimate[frame, :3, :3], atol=1e-5)
    (strip,) = entities["walk/world/trajectory/estimate"][5]["LineStrips3D:strips"]
    np.testing.assert_allclose(np.asarray(strip), estimate[:, :3, 3], atol=1e-5)
    # Ground truth in its first camera's frame (poses.txt of the folder).
    (strip,) = entities["walk/world/trajectory/ground_truth"][5]["LineStrips3D:strips"]
    relative = np.linalg.inv(truth[0]) @ truth
    np.testing.assert_allclose(np.asarray(strip), relative[:, :3, 3], atol=1e-5)

    # Frame 2: the image is the PNG, the depth the .npy file, the maps those of the recorded flow and depth.
    image = entities["walk/world/camera/image"][2]
    rgb = cv2.cvtColor(cv2.imread(str(root / "images" / "000002.png")), cv2.COLOR_BGR2RGB)
    np.testing.assert_array_equal(
        np.frombuffer(bytes(image["Image:buffer"][0]), np.uint8).reshape(48, 64, 3), rgb
    )
    depth_file = np.load(root / "depth" / "000002.npy")
    depth = np.frombuffer(
        bytes(entities["walk/world/camera/image/depth"][2]["DepthImage:buffer"][0]), np.float32
    )
    np.testing.assert_array_equal(depth.reshape(48, 64), depth_file)
    K = np.asarray(image["Pinhole:image_from_camera"][0]).reshape(3, 3).T
    flow = _tensor(entities["walk/flow/uv"][2], (48, 64, 2)).transpose(2, 0, 1)
    expected_maps = motion_maps(
        torch.from_numpy(flow.copy())[None],
        torch.from_numpy(depth_file)[None, None],
        torch.from_numpy(K).float()[None],
    )[0]
    valid = np.isfinite(flow).all(axis=0) & (depth_file > 0)
    for name, expected_map in zip(maps, expected_maps.numpy(), strict=True):
        recorded = _tensor(entities[name][2], (48, 64))
        np.testing.assert_allclose(recorded[valid], expected_map[valid], rtol=1e-5, atol=1e-6)
    colours = np.frombuffer(bytes(entities["walk/flow"][2]["Image:buffer"][0]), np.uint8).reshape(48, 64, 3)
    np.testing.assert_array_equal(colours, flow_to_rgb(flow))


def test_every_and_no_ground_truth(tmp_path, capsys):
    root = tmp_path / "drive"
    _write_frame_folder(root, seed=2, times=False, poses=False)
    rrd = tmp_path / "run.rrd"
    args = ["--dataset", "folder", "--root", str(root), "--method", "least_squares", "--no-progress"]
    assert main([*args, "--out", str(tmp_path / "out"), "--rerun", str(rrd), "--rerun-every", "2"]) == 0
    entities = {e.lstrip("/"): v for e, v in _read(rrd).items()}
    assert sorted(entities["drive/flow/uv"]) == [0, 2, 4]
    assert sorted(entities["drive/world/camera"]) == [0, 1, 2, 3, 4, 5]
    assert not any("ground_truth" in e for e in entities)
    assert main([*args, "--out", str(tmp_path / "o2"), "--rerun", str(rrd), "--rerun-every", "0"]) == 2
    assert "--rerun: every must be a positive whole number" in capsys.readouterr().err


def test_rerun_is_not_imported_without_the_option(tmp_path):
    root = tmp_path / "drive"
    _write_frame_folder(root, seed=2, times=False, poses=False)
    code = (
        "import sys\nfrom movo.vo.cli import main\n"
        f"main(['--dataset', 'folder', '--root', {str(root)!r}, '--method', 'least_squares', '--out', "
        f"{str(tmp_path / 'out')!r}, '--no-progress'])\nprint('rerun' in sys.modules)"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert result.stdout.strip().endswith("False")


def test_flow_colours():
    assert_docstring_examples("movo.vo.rerun_log")
    flow = np.zeros((2, 1, 4))
    flow[:, 0, 0] = (-1.0, 0.0)  # left: hue 1/2, cyan
    flow[:, 0, 1] = (0.0, -2.0)  # up, at full magnitude: hue 3/4, violet
    flow[:, 0, 2] = np.nan
    assert flow_to_rgb(flow).tolist() == [[[0, 128, 128], [128, 0, 255], [0, 0, 0], [0, 0, 0]]]
    with pytest.raises(ValueError, match="flow must be"):
        flow_to_rgb(np.zeros((3, 2, 2)))


def test_a_resumed_sequence_starts_from_the_poses_done(tmp_path):
    from movo.vo import RerunRecording

    step = np.eye(4)
    step[:3, 3] = (0.0, 0.0, 1.0)  # 1 m forward per pair
    batch = {
        "image": torch.rand(1, 3, 4, 6),
        "flow": torch.zeros(1, 2, 4, 6),
        "camera_matrix": torch.tensor([[[5.0, 0, 2.5], [0, 5.0, 1.5], [0, 0, 1]]]),
        "frame": torch.tensor([2]),
    }
    with RerunRecording(tmp_path / "r.rrd") as recording:
        recording.sequence("s", done=np.stack([step, step]))(batch, step[None])
    entities = {e.lstrip("/"): v for e, v in _read(tmp_path / "r.rrd").items()}
    # cameras at frame 2 (after the 2 pairs done) and 3; the path includes the 2 pairs done
    assert sorted(entities["s/world/camera"]) == [2, 3]
    np.testing.assert_allclose(entities["s/world/camera"][3]["Transform3D:translation"][0], [0, 0, 3])
    (strip,) = entities["s/world/trajectory/estimate"][3]["LineStrips3D:strips"]
    np.testing.assert_allclose(np.asarray(strip), [[0, 0, 0], [0, 0, 1], [0, 0, 2], [0, 0, 3]])
    assert "s/motion_maps/t_x" not in entities and "s/world/camera/image/depth" not in entities  # no depth
    assert sorted(entities["s/flow/uv"]) == [2]
