"""Fixtures of the data tests: malformed copies of the real data, built under ``tmp_path``.

The image files of a copy are symbolic links to the shared data (never modified); the text files are
copied, so a test can break them.
"""

from __future__ import annotations

import shutil

import pytest

TUM_DESK = "real/tum_rgbd/rgbd_dataset_freiburg1_desk_9frames"
KITTI_01 = "real/kitti_odom_01_000000-000050"


def link_copy(source, target, folders=(), texts=()):
    """``target`` with one link per file of each folder in ``folders`` and copies of ``texts``."""
    target.mkdir(parents=True)
    for folder in folders:
        (target / folder).mkdir()
        for path in sorted((source / folder).iterdir()):
            (target / folder / path.name).symlink_to(path)
    for name in texts:
        shutil.copy(source / name, target / name)
    return target


@pytest.fixture
def tum_desk_copy(data_root, tmp_path):
    """A copy of the 9-frame TUM fr1/desk excerpt, named ``desk`` (so its camera must be given)."""
    source = data_root / TUM_DESK
    texts = [p.name for p in source.glob("*.txt")]
    return link_copy(source, tmp_path / "desk", ("rgb", "depth"), texts)


@pytest.fixture
def kitti_01_copy(data_root, tmp_path):
    """A copy of the KITTI 01 excerpt (frames 0-50, cameras 0 and 1), a single-sequence folder ``01``."""
    return link_copy(
        data_root / KITTI_01, tmp_path / "01", ("image_0", "image_1"), ("calib.txt", "poses.txt")
    )
