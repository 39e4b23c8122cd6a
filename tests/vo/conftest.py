"""Fixtures of the odometry tests: excerpts of the real KITTI / TUM frames linked into tmp_path (with or
without their ground truth) and a tiny checkpoint saved from a fresh VisualOdometryTask."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

KITTI = "real/kitti_odom_01_000000-000050"
TUM = "real/tum_rgbd/rgbd_dataset_freiburg1_desk_9frames"


def link_kitti(data_root: Path, target: Path, frames: int = 6, ground_truth: bool = True) -> Path:
    """A KITTI sequence folder of the first ``frames`` frames (files linked, not copied)."""
    source = data_root / KITTI
    target.mkdir(parents=True)
    for camera in ("image_0", "image_1"):
        (target / camera).mkdir()
        for frame in range(frames):
            name = f"{frame:06d}.png"
            os.symlink(source / camera / name, target / camera / name)
    os.symlink(source / "calib.txt", target / "calib.txt")
    if ground_truth:
        lines = (source / "poses.txt").read_text().splitlines()[:frames]
        (target / "poses.txt").write_text("\n".join(lines) + "\n")
    return target


def link_tum(data_root: Path, target: Path, ground_truth: bool = True) -> Path:
    """The TUM fr1/desk excerpt (9 frames) with its files linked; ``groundtruth.txt`` left out on request."""
    source = data_root / TUM
    target.mkdir(parents=True)
    for entry in source.iterdir():
        if entry.name == "groundtruth.txt" and not ground_truth:
            continue
        os.symlink(entry, target / entry.name)
    return target


def write_frame_folder(root, seed, times=True, poses=True, frames=6, name=None, depth_png=False):
    """Frames, exact depth and calib of a synthetic sequence in the frame-folder layout; returns the
    ground-truth poses. ``name(frame)`` gives the file stems (default six digits); ``depth_png`` writes
    16-bit PNG millimetres instead of float32 .npy metres."""
    import cv2
    import numpy as np

    from movo.data import SyntheticDataset
    from movo.metrics import write_trajectory

    name = name or (lambda frame: f"{frame:06d}")
    synthetic = SyntheticDataset("indoor", sequence_length=frames, image_size=(48, 64), seed=seed)
    sequence = synthetic.sequences[0]
    (root / "images").mkdir(parents=True)
    (root / "depth").mkdir()
    for frame in range(frames):
        view = synthetic.render(sequence, frame)
        rgb = (view.image.permute(1, 2, 0).numpy() * 255).round().astype(np.uint8)
        cv2.imwrite(str(root / "images" / f"{name(frame)}.png"), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
        depth = view.depth[0].numpy().astype(np.float32)
        if depth_png:
            cv2.imwrite(str(root / "depth" / f"{name(frame)}.png"), np.round(depth * 1000).astype(np.uint16))
        else:
            np.save(root / "depth" / f"{name(frame)}.npy", depth)
    fx, fy, cx, cy = synthetic.camera_matrix[[0, 1, 0, 1], [0, 1, 2, 2]].tolist()
    (root / "calib.txt").write_text(f"{fx} {fy} {cx} {cy}\n")
    if times:
        (root / "times.txt").write_text("".join(f"{100 + s}\n" for s in synthetic.timestamps(sequence)))
    if poses:
        write_trajectory(root / "poses.txt", synthetic.trajectory(sequence))
    return synthetic.trajectory(sequence)


@pytest.fixture
def kitti_seq(data_root, tmp_path) -> Path:
    return link_kitti(data_root, tmp_path / "kitti" / "01")


@pytest.fixture
def tum_seq(data_root, tmp_path) -> Path:
    return link_tum(data_root, tmp_path / "tum" / "rgbd_dataset_freiburg1_desk")


@pytest.fixture(scope="session")
def tiny_checkpoint(tmp_path_factory) -> Path:
    """A checkpoint of an untrained gated motion-map network at 24x80 (its weights do not matter here)."""
    import torch
    from lightning.pytorch import Trainer

    from movo.lightning.task import VisualOdometryTask

    torch.manual_seed(0)
    task = VisualOdometryTask(network="gated", input="motion_maps", input_size=(24, 80))
    trainer = Trainer(
        logger=False, enable_checkpointing=False, enable_progress_bar=False, enable_model_summary=False
    )
    trainer.strategy.connect(task)
    path = tmp_path_factory.mktemp("checkpoint") / "tiny.ckpt"
    trainer.save_checkpoint(path)
    return path
