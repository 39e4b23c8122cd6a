"""``movo experiment real``: a table's runs on the real KITTI 01 and TUM fr1/desk excerpts."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from movo.cli import main as movo_main
from movo.experiments import PackedDataset, load_table
from movo.metrics import read_trajectory

pytest.importorskip("cv2")  # DIS flow and StereoSGBM

TABLES = Path(__file__).resolve().parents[2] / "examples" / "experiments"
KITTI = "real/kitti_odom_01_000000-000050"
TUM = "real/tum_rgbd/rgbd_dataset_freiburg1_desk_9frames"


def _rotation_deg(T: np.ndarray) -> np.ndarray:
    cos = np.clip((np.trace(T[..., :3, :3], axis1=-2, axis2=-1) - 1) / 2, -1, 1)
    return np.degrees(np.arccos(cos))


def _run(name: str, out: Path, size: str, only: list[str], dataset: str, root: Path) -> list[str]:
    common = [
        str(TABLES / f"{name}.yaml"),
        "--smoke",
        "--set",
        f"benchmark.image_size={size}",
        "--out",
        str(out),
    ]
    assert movo_main(["experiment", "run", *common, "--no-table", "--only", *only]) == 0
    args = ["experiment", "real", *common, "--dataset", dataset, "--root", str(root)]
    assert movo_main(args) == 0
    return args


def _gt_poses(path: Path) -> np.ndarray:
    rows = np.loadtxt(path).reshape(-1, 3, 4)
    poses = np.tile(np.eye(4), (len(rows), 1, 1))
    poses[:, :3] = rows
    return poses


@pytest.fixture(scope="module")
def kitti_out(tmp_path_factory, data_root):
    out = tmp_path_factory.mktemp("real") / "outdoor"
    args = _run(
        "outdoor", out, "[96,320]", ["gated_flow_disparity", "least_squares"], "kitti", data_root / KITTI
    )
    return out, args


def test_real_kitti_pairs_trajectories_and_table(kitti_out, data_root, capsys):
    out, args = kitti_out
    table = load_table(TABLES / "outdoor.yaml", profile="smoke", overrides=["benchmark.image_size=[96,320]"])
    data = PackedDataset(out / "real_kitti" / "data", "test")
    assert len(data) == 50 and data[0]["image"].shape == (3, 96, 320)
    metadata = json.loads((out / "real_kitti" / "data" / "metadata.json").read_text())
    (info,) = metadata["sequences"].values()
    # The estimated flow agrees with the rigid flow of the stereo depth and the GT pose (the bound of the
    # real-data geometry check): the pairs, their depth, K and T_rel are consistent after the resize.
    assert info["flow_vs_rigid_epe_median_px"] < 3.0
    assert 0.5 < info["depth_measured_fraction"] < 1.0
    gt_world = _gt_poses(data_root / KITTI / "poses.txt")
    expected = np.linalg.inv(gt_world[0]) @ gt_world
    for run in table.runs(["gated_flow_disparity", "least_squares"]):
        folder = run.folder(out) / "real_kitti"
        metrics = json.loads((folder / "metrics.json").read_text())
        (sequence,) = metrics["test"]["sequences"]
        gt = read_trajectory(
            folder / "trajectories" / "ground_truth" / f"{sequence}.txt", format="kitti"
        ).poses
        pred = read_trajectory(folder / "trajectories" / f"{sequence}.txt", format="kitti").poses
        np.testing.assert_allclose(gt, expected, atol=2e-3)  # chained from float32 relative poses
        assert pred.shape == gt.shape
        assert np.isfinite(metrics["test"]["mean"]["rpe_r"])
    ls = json.loads((out / "least_squares" / "seed0" / "real_kitti" / "metrics.json").read_text())
    # The classical solver on real DIS flow and SGBM depth gets the rotation: its RPE_r is far below the
    # mean rotation per pair (what a zero-motion answer scores; an inverted motion scores twice that).
    rotation = _rotation_deg(np.linalg.inv(gt_world[:-1]) @ gt_world[1:]).mean()
    assert ls["test"]["mean"]["rpe_r"] < 0.5 * rotation
    markdown = (out / "real_kitti" / "table.md").read_text()
    assert "RPE_r (deg)" in markdown and "t_rel (%)" not in markdown  # 52 m: no 100 m segment
    mean_table, per_seed_table = markdown.split("Per seed:")
    assert mean_table.count("| 1 |") == 2  # the two evaluated rows, one seed each
    labels = [table.configuration(name).label for name in ("gated_flow_disparity", "least_squares")]
    assert [row.split(" | ")[:2] for row in per_seed_table.strip().splitlines()[2:]] == [
        [f"| {label}", "0"] for label in labels
    ]
    assert "data version: render version" in mean_table
    assert [p.name for p in (out / "real_kitti" / "plots").glob("*.png")] == [f"{sequence}.png"]
    capsys.readouterr()
    assert movo_main(args) == 0  # evaluated runs are skipped
    assert capsys.readouterr().out.count("evaluated already, skipped") == 2


def test_real_tum_pairs_every_second_frame(tmp_path, data_root):
    out = tmp_path / "indoor"
    _run("indoor", out, "[90,160]", ["least_squares"], "tum", data_root / TUM)
    data = PackedDataset(out / "real_tum" / "data", "test")
    assert [(f, g) for _, f, g in data.pairs] == [(0, 2), (2, 4), (4, 6), (6, 8)]  # the table's stride 2
    assert data[0]["image"].shape == (3, 90, 160)
    metrics = json.loads((out / "least_squares" / "seed0" / "real_tum" / "metrics.json").read_text())
    gt = read_trajectory(
        out
        / "least_squares"
        / "seed0"
        / "real_tum"
        / "trajectories"
        / "ground_truth"
        / f"{data.sequences[0]}.txt",
        format="kitti",
    ).poses
    rotation = _rotation_deg(np.linalg.inv(gt[:-1]) @ gt[1:]).mean()
    assert rotation > 1.0  # fr1/desk turns by degrees per pair
    assert metrics["test"]["mean"]["rpe_r"] < 0.5 * rotation


def test_real_errors_name_the_problem(tmp_path, data_root, capsys):
    def real(root):
        args = ["experiment", "real", str(TABLES / "indoor.yaml"), "--smoke", "--out", str(tmp_path)]
        return movo_main([*args, "--dataset", "tum", "--root", str(root)])

    with pytest.raises(SystemExit) as error:
        real(data_root / TUM)
    assert error.value.code == 2
    assert "no table output folder" in capsys.readouterr().err
    (tmp_path / "table.yaml").write_text("{}\n")
    missing = tmp_path / "nowhere"
    with pytest.raises(SystemExit):
        real(missing)
    assert str(missing) in capsys.readouterr().err


def test_per_sequence_script_prints_the_runs_values(kitti_out, capsys):
    import importlib.util

    out, _ = kitti_out
    script = TABLES / "per_sequence.py"
    spec = importlib.util.spec_from_file_location("per_sequence", script)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    capsys.readouterr()
    argv = [str(TABLES / "outdoor.yaml"), "--profile", "smoke", "--out", str(out), "--metric", "rpe_r"]
    module.main([*argv, "--real", "kitti"])
    printed = capsys.readouterr().out
    ls = json.loads((out / "least_squares" / "seed0" / "real_kitti" / "metrics.json").read_text())
    (value,) = [v["rpe_r"] for v in ls["test"]["sequences"].values()]
    row = next(line for line in printed.splitlines() if line.startswith("| Least squares"))
    assert f"{value:.3g}" in row
    assert "| path length (m) | 51.8 |" in printed
