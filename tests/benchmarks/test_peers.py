"""benchmarks/bench_peers.py: every peer's pose convention on real pairs against ground truth, and the
benchmark's own wiring (frames, references, scoring, method lookup).

A peer whose pose came out inverted (the pose of camera t in camera t+1 instead of movo's T_rel, the pose
of camera t+1 in camera t) would only look bad in the table; here it fails: its T_rel must be much closer to
the ground truth than its inverse is.
"""

from __future__ import annotations

import importlib.util
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from movo.metrics._se3 import rotation_angle

BENCHMARK = Path(__file__).resolve().parents[2] / "benchmarks" / "bench_peers.py"
TUM = "real/tum_rgbd"
DESK = "rgbd_dataset_freiburg1_desk_9frames"
RPY = "rgbd_dataset_freiburg1_rpy_200frames"
KITTI = "real/kitti_odom_01_000000-000050"


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("bench_peers", BENCHMARK)
    module = importlib.util.module_from_spec(spec)
    sys.modules["bench_peers"] = module  # dataclasses look their module up by name
    spec.loader.exec_module(module)
    return module


class _Pair:
    """Frames ``first`` and ``second`` of a reader's sequence as a two-frame sequence."""

    def __init__(self, dataset, first: int, second: int) -> None:
        self.dataset, self.frames = dataset, (first, second)

    def output_size(self, sequence):
        return self.dataset.output_size(sequence)

    def camera_matrix(self, sequence):
        return self.dataset.camera_matrix(sequence)

    def image(self, sequence, frame):
        return self.dataset.image(sequence, self.frames[frame])

    def load_depth(self, sequence, frame):
        return self.dataset.load_depth(sequence, self.frames[frame])


def _reader(bench, kind, root, sequence=None, size=None):
    dataset = bench.build_dataset(kind, root, sequence, size)
    return dataset, dataset.sequences[0]


def _errors(T: np.ndarray, truth: np.ndarray) -> tuple[float, float]:
    """Rotation (deg) and translation (m) of inv(truth) @ T."""
    error = np.linalg.inv(truth) @ T
    return float(np.degrees(rotation_angle(error[None, :3, :3]))[0]), float(np.linalg.norm(error[:3, 3]))


# (reader, root, sequence, frames): a hand-held pair that turns 1.5 deg and moves 14 mm (fr1/desk 2-3), a
# fast rotation of 4 deg (fr1/rpy 130-131), and a car driving 1 m forward (KITTI 01 0-1)
PAIRS = {
    "desk": ("tum", TUM, DESK, (2, 3)),
    "rpy": ("tum", TUM, RPY, (130, 131)),
    "kitti": ("kitti", KITTI, None, (0, 1)),
}
# the peers whose convention is checked on each pair: every RGB-D tool where depth is a Kinect's; on the
# stereo pair the ORB baseline (OpenCV's RGB odometry stays near the identity there, 2.4 deg off a 2.5 deg
# turn: a pair it does not find tells no direction)
CHECKS = [
    (peer, pair)
    for pair in ("desk", "rpy")
    for peer in ("opencv_rgb", "opencv_depth", "opencv_rgb_depth", "open3d_color", "open3d_hybrid", "orb_pnp")
] + [("orb_pnp", "kitti")]


@pytest.mark.parametrize(("peer", "pair"), CHECKS)
def test_peer_convention_against_ground_truth(bench, data_root, peer, pair):
    why = bench.peer_available(peer)
    if why is not None:
        pytest.skip(why)
    kind, root, sequence, (first, second) = PAIRS[pair]
    dataset, name = _reader(bench, kind, data_root / root, sequence)
    truth = dataset.relative_pose(name, first, second).numpy()
    frames = bench.Frames(_Pair(dataset, first, second), name, 2, kind)
    poses, failed = bench.PEERS[peer].run(frames)
    assert poses.shape == (1, 4, 4) and not failed[0], f"{peer} failed on {pair} {first}-{second}"
    rotation, translation = _errors(poses[0], truth)
    rotation_inverse, translation_inverse = _errors(np.linalg.inv(poses[0]), truth)
    truth_angle = float(np.degrees(rotation_angle(truth[None, :3, :3]))[0])
    # the inverse errs by about twice the motion; a right convention by a fraction of it
    assert rotation < 0.5 * rotation_inverse, (rotation, rotation_inverse, truth_angle)
    assert rotation < 0.5 * truth_angle, (rotation, truth_angle)
    if pair != "rpy":  # rpy's pairs barely translate (1-5 mm): the translation tells no direction there
        assert translation < 0.5 * translation_inverse, (translation, translation_inverse)


def test_scores_of_the_true_poses_are_zero_against_the_interpolated_ground_truth(bench, data_root):
    dataset, name = _reader(bench, "tum", data_root / TUM, RPY)
    subset = bench.FirstFrames(dataset, name, 60)
    references = bench.ground_truths("tum", data_root / TUM, subset, name)
    assert set(references) == {"nearest", "interpolated"}
    poses = subset.trajectory(name)
    assert len(poses) == 60
    T_rel = np.linalg.inv(poses[:-1]) @ poses[1:]
    scored = bench.score(T_rel, subset.timestamps(name), references)
    interpolated, nearest = scored["interpolated"], scored["nearest"]
    assert interpolated["ate"] < 1e-9 and interpolated["rpe_t"] < 1e-9 and interpolated["rpe_r"] < 1e-6
    assert interpolated["matched"] == nearest["matched"] == 60
    # 60 frames are 2 s: the 1 s pairs start at the first ~30 frames
    assert 25 <= nearest["pairs_per_second"] <= 32
    # the nearest mocap stamp is up to 5 ms off the frame's: small errors, not zero
    assert 0 < nearest["rpe_t"] < 2e-3 and 0 < nearest["ate"] < 2e-3


def test_kitti_references_are_frame_ids(bench, data_root):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        dataset, name = _reader(bench, "kitti", data_root / KITTI)
    references = bench.ground_truths("kitti", data_root / KITTI, bench.FirstFrames(dataset, name, 5), name)
    assert list(references) == ["frames"] and references["frames"].frames.tolist() == [0, 1, 2, 3, 4]


def test_movo_methods_resolve_by_name_factory_and_build_method(bench):
    from movo.vo import LeastSquaresMethod

    assert isinstance(bench.resolve_movo_method("least_squares"), LeastSquaresMethod)
    assert isinstance(bench.resolve_movo_method("movo.vo:LeastSquaresMethod"), LeastSquaresMethod)
    with pytest.raises(ValueError, match="method must be one of"):
        bench.resolve_movo_method("no_such_method")


def test_movo_rows_count_non_finite_poses_as_failed(bench):
    from movo.data import SyntheticDataset

    dataset = SyntheticDataset("indoor", num_sequences=1, sequence_length=4, image_size=(48, 64), seed=1)

    def broken(batch):
        import torch

        out = torch.eye(4, dtype=torch.float64).repeat(len(batch["image"]), 1, 1)
        out[0, 0, 3] = float("nan")
        return out

    broken.needs_depth = True
    T_rel, failed = bench.movo_odometry(dataset, broken)
    assert failed.tolist() == [True, False, False] and np.array_equal(T_rel[0], np.eye(4))
