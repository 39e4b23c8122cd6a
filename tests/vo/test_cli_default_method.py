"""``movo odometry`` without ``--method``: the recommended ``direct`` method, chosen by the depth source."""

from __future__ import annotations

import json

import numpy as np
import pytest

import movo
from movo.metrics import read_trajectory

from .test_cli import KITTI_SIZE, TUM_SIZE, _run


@pytest.mark.parametrize("kind", ["kitti", "tum"])
def test_without_method_runs_direct_by_depth_source(kind, kitti_seq, tum_seq, tmp_path, capsys):
    root, size = (kitti_seq, KITTI_SIZE) if kind == "kitti" else (tum_seq, TUM_SIZE)
    out = tmp_path / "out"
    assert _run("--dataset", kind, "--root", root, *size, "--out", out) == 0
    protocol = json.loads((out / "protocol.json").read_text())
    assert protocol["method"] == "direct"
    # keyframes for both; stereo depth (KITTI) with more Gauss-Newton steps
    settings = protocol["method_settings"]
    assert settings["keyframes"] is True
    assert settings["alignment"] == (
        {"levels": 4, "iterations": [10, 10, 6, 3], "brightness": False}
        if kind == "kitti"
        else {"brightness": True}
    )
    assert protocol["batch_size"] is None  # the poses do not depend on the batch
    events = json.loads((out / "speed.json").read_text())[root.name]["events"]
    assert events["keyframes"] >= 1 and events["constant_velocity_starts"] == 0
    # the library's recommended method on the same reader gives the same trajectory
    from movo.data import KittiOdometry, TumRgbd

    height, width = int(size[1]), int(size[2])
    if kind == "kitti":
        dataset = KittiOdometry(root, camera=0, depth="stereo", image_size=(height, width))
    else:
        dataset = TumRgbd(root, image_size=(height, width))
    library = movo.odometry(dataset)
    np.testing.assert_allclose(read_trajectory(out / f"{root.name}.txt").poses, library.poses, atol=1e-6)
    # naming it gives the same protocol: a rerun with --method direct is accepted (nothing to compute)
    assert _run("--dataset", kind, "--root", root, *size, "--method", "direct", "--out", out) == 0
    capsys.readouterr()
