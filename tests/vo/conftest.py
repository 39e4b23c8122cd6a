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
