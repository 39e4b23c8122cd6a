"""``movo eval`` through the real dispatcher: printed numbers, JSON, figures and user errors."""

from __future__ import annotations

import json
import re
import shutil

import numpy as np
import pytest

from movo.cli import main
from movo.metrics import read_trajectory, write_trajectory

from ._reference import reference_values, segment_table, trajectories


def kitti_dirs(data_root):
    root = trajectories(data_root) / "kitti-odom-eval"
    return root / "gt_poses", root / "result"


def table_row(output: str, name: str) -> list[str]:
    for line in output.splitlines():
        cells = line.split()
        if cells and cells[0] == name:
            return cells
    raise AssertionError(f"no row {name!r} in:\n{output}")


def test_eval_prints_kitti_odom_eval_reference_numbers(data_root, tmp_path, capsys):
    gt_dir, result = kitti_dirs(data_root)
    out_json = tmp_path / "out" / "metrics.json"
    args = ["--gt", str(gt_dir), "--pred", str(result / "example_0"), "--protocol", "kitti-odom-eval"]
    args += ["--align", "sim3", "--json", str(out_json), "--plot", str(tmp_path / "figures")]
    code = main(["eval", *args])
    output = capsys.readouterr().out
    assert code == 0
    # the protocol is printed with the numbers
    assert "protocol: kitti-odom-eval" in output and "alignment: 7dof" in output
    assert "segments of 100, 200, 300, 400, 500, 600, 700, 800 m starting every 10 frames" in output
    ref = reference_values(data_root)["kitti_odom_eval"]["example_0"]["align=7dof"]
    for seq in ("09", "10"):
        row = table_row(output, seq)
        # columns: seq matched segments t_rel r_rel RMSE_t RMSE_r ATE RPE_t RPE_r scale, 10 digits printed
        t_rel, r_rel, ate, rpe_t, rpe_r = (float(row[i]) for i in (3, 4, 7, 8, 9))
        expected = ref[seq]
        assert t_rel == pytest.approx(expected["t_rel_percent"], rel=1e-9)
        assert r_rel == pytest.approx(expected["r_rel_deg_per_100m"], rel=1e-9)
        assert ate == pytest.approx(expected["ate_rmse_m"], rel=1e-9)
        assert rpe_t == pytest.approx(expected["rpe_trans_mean_m_1frame"], rel=1e-9)
        assert rpe_r == pytest.approx(expected["rpe_rot_mean_deg_1frame"], rel=1e-9)
    assert "2.884112511" in table_row(output, "09")  # the README's 2.884112511 %
    document = json.loads(out_json.read_text())
    assert document["sequences"]["09"]["t_rel_percent"] == pytest.approx(
        ref["09"]["t_rel_percent"], rel=1e-12
    )
    assert document["sequences"]["10"]["ate_m"]["rmse"] == pytest.approx(ref["10"]["ate_rmse_m"], rel=1e-12)
    assert document["sequences"]["09"]["num_segments"] == 950
    assert "pooled" in document and document["settings"]["align"] == "sim3"
    figures = sorted(p.name for p in (tmp_path / "figures").iterdir())
    assert figures == [
        "errors_09.png",
        "errors_10.png",
        "errors_pooled.png",
        "trajectory_09.png",
        "trajectory_10.png",
    ]
    assert all((tmp_path / "figures" / f).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for f in figures)


def test_eval_default_protocol_prints_devkit_and_evo_numbers(data_root, capsys):
    gt_dir, result = kitti_dirs(data_root)
    assert main(["eval", "--gt", str(gt_dir), "--pred", str(result / "example_1"), "--align", "sim3"]) == 0
    output = capsys.readouterr().out
    values = reference_values(data_root)
    assert "ground truth without estimate (not evaluated): 00, 01" in output
    for seq in ("09", "10"):
        row = table_row(output, seq)
        assert row[2] == {"09": "958", "10": "464"}[seq]
        # Sim(3) scale then devkit segments = kitti-odom-eval --align 7dof t_rel (rigid part irrelevant)
        assert float(row[3]) == pytest.approx(
            values["kitti_odom_eval"]["example_1"]["align=7dof"][seq]["t_rel_percent"], rel=1e-8
        )
        assert float(row[7]) == pytest.approx(values["evo"][f"ex1_{seq}_ape_sim3"]["rmse"], rel=1e-9)
        assert float(row[8]) == pytest.approx(values["evo"][f"ex1_{seq}_rpe_t_1f_sim3"]["rmse"], rel=1e-9)
        assert float(row[9]) == pytest.approx(values["evo"][f"ex1_{seq}_rpe_r_1f"]["rmse"], rel=1e-9)
        assert float(row[10]) == pytest.approx(
            values["evo"][f"ex1_{seq}_ape_sim3"]["alignment_scale"], rel=1e-9
        )
    assert "1591 poses matched by equal frame ids" in output


def test_eval_without_alignment_matches_the_devkit_pooled_segment_count(data_root, capsys):
    gt_dir, result = kitti_dirs(data_root)
    args = [
        "--gt",
        str(gt_dir),
        "--pred",
        str(result / "example_1"),
        "--sequences",
        "09",
        "10",
        "--per-length",
    ]
    assert main(["eval", *args]) == 0
    captured = capsys.readouterr()
    assert "0/2 [" in captured.err  # the progress bar, on stderr, for several sequences
    output = captured.out
    assert any(line.split()[:2] == ["seq", "100m"] for line in output.splitlines()), output
    per_length = [line.split() for line in output.splitlines() if line.split()[:1] == ["09"]][-1]
    t_100 = float(per_length[1].split("/")[0])
    reference = segment_table(data_root, "kitti-odom-eval", "09")
    assert t_100 == pytest.approx(np.mean(reference[reference[:, 3] == 100, 2]) * 100, rel=1e-9)
    pooled = table_row(output, "pooled")
    ref = reference_values(data_root)["kitti_devkit_cpp"]["example_1 (09,10)"]["pooled_all_segments"]
    assert pooled[2] == "1422" == str(ref["num_segments"])
    assert float(pooled[3]) == pytest.approx(ref["t_rel_percent"], rel=5e-7)  # devkit is float32


def test_eval_single_files_and_tum(tmp_path, capsys):
    rng = np.random.default_rng(0)
    n = 200
    gt = np.eye(4)[None].repeat(n, 0)
    gt[:, :3, 3] = np.cumsum(rng.normal(size=(n, 3)) * 0.1, axis=0)
    pred = gt.copy()
    pred[:, :3, 3] += rng.normal(size=(n, 3)) * 0.01
    stamps = 100.0 + np.arange(n) * 0.1
    write_trajectory(tmp_path / "gt.txt", gt, format="tum", timestamps=stamps)
    write_trajectory(tmp_path / "est.txt", pred[5:], format="tum", timestamps=stamps[5:] + 0.005)
    args = ["--gt", str(tmp_path / "gt.txt"), "--pred", str(tmp_path / "est.txt"), "--align", "se3"]
    args += ["--json", str(tmp_path / "m.json"), "--plot", str(tmp_path / "fig")]
    code = main(["eval", *args])
    output = capsys.readouterr().out
    assert code == 0
    assert "195 poses matched by timestamps within 0.02 s; dropped 5 of 200 ground-truth" in output
    row = table_row(output, "est")
    assert row[3] == "n/a"  # no KITTI segments for TUM files
    document = json.loads((tmp_path / "m.json").read_text())
    assert "t_rel_percent" not in document["sequences"]["est"]
    assert document["sequences"]["est"]["ate_m"]["n"] == 195
    assert 0.005 < document["sequences"]["est"]["ate_m"]["rmse"] < 0.03
    assert [p.name for p in (tmp_path / "fig").iterdir()] == ["trajectory_est.png"]


@pytest.mark.parametrize(
    ("setup", "message"),
    [
        ("missing_gt", r"no ground truth for sequence\(s\) 11: expected .*11\.txt"),
        ("no_such_path", r"--pred: no such file or folder"),
        ("empty_folder", r"--pred: no trajectory files"),
        ("bad_file", r"sequence 09: .*09\.txt:6: expected 12 numbers like line 1, got 5"),
        ("unknown_sequence", r"--sequences: no estimate for 42"),
        ("scale_lsq_movo", r"align must be one of"),
        ("no_overlap", r"sequence 09: 0 poses matched .* at least 2 are needed"),
        ("gt_with_gaps", r"sequence 09: the ground truth .* must have every frame"),
        ("fixed_protocol", r"protocol kitti-odom-eval has fixed lengths"),
    ],
)
def test_eval_user_errors_are_clear(tmp_path, capsys, setup, message):
    gt_dir = tmp_path / "gt"
    pred_dir = tmp_path / "pred"
    gt_dir.mkdir()
    pred_dir.mkdir()
    poses = np.eye(4)[None].repeat(5, 0)
    write_trajectory(gt_dir / "09.txt", poses)
    write_trajectory(pred_dir / "09.txt", poses)
    extra: list[str] = []
    if setup == "missing_gt":
        write_trajectory(pred_dir / "11.txt", poses)
    elif setup == "no_such_path":
        shutil.rmtree(pred_dir)
    elif setup == "empty_folder":
        (pred_dir / "09.txt").unlink()
    elif setup == "bad_file":
        with open(pred_dir / "09.txt", "a") as stream:
            stream.write("1 2 3 4 5\n")
    elif setup == "unknown_sequence":
        extra = ["--sequences", "42"]
    elif setup == "scale_lsq_movo":
        extra = ["--align", "scale_lsq"]
    elif setup == "no_overlap":
        write_trajectory(pred_dir / "09.txt", poses, frames=np.arange(10, 15))
    elif setup == "fixed_protocol":
        extra = ["--protocol", "kitti-odom-eval", "--delta", "10", "--delta-unit", "m"]
    elif setup == "gt_with_gaps":
        write_trajectory(gt_dir / "09.txt", poses, frames=[0, 1, 2, 4, 5])
    code = main(["eval", "--gt", str(gt_dir), "--pred", str(pred_dir), *extra])
    captured = capsys.readouterr()
    assert code == 2
    assert re.search(message, captured.err), captured.err
    assert captured.err.startswith("movo eval: error: ")


def test_eval_orthonormalize_changes_r_rel_slightly(data_root, capsys):
    gt_dir, result = kitti_dirs(data_root)
    args = ["eval", "--gt", str(gt_dir), "--pred", str(result / "example_1"), "--sequences", "09"]
    assert main(args) == 0
    raw = float(table_row(capsys.readouterr().out, "09")[4])
    assert main([*args, "--orthonormalize"]) == 0
    fixed = float(table_row(capsys.readouterr().out, "09")[4])
    ref = reference_values(data_root)["samsung_odometry_evaluate"]["orthonormalised_rotations"]["ex1_09"]
    assert fixed == pytest.approx(ref["RPE_r"], rel=1e-9)  # the authors' code on orthonormalised files
    assert 1e-7 < abs(fixed / raw - 1) < 1e-4


def test_eval_help_and_bad_option(capsys):
    with pytest.raises(SystemExit) as info:
        main(["eval", "--help"])
    assert info.value.code == 0
    assert "--protocol" in capsys.readouterr().out
    with pytest.raises(SystemExit) as info:
        main(["eval", "--gt", "a", "--pred", "b", "--align", "7dof"])
    assert info.value.code == 2


def test_eval_accepts_a_repeated_timestamp_and_names_its_line(data_root, tmp_path, capsys):
    # the official fr2/desk ground truth repeats a timestamp; here one line of fr1/desk's is repeated with
    # the camera 1 m further along x
    folder = data_root / "real" / "tum_rgbd" / "rgbd_dataset_freiburg1_desk_9frames"
    lines = (folder / "groundtruth.txt").read_text().splitlines()
    assert lines[303].startswith("1305031452.7995 ")  # file line 304: the 301st pose
    fields = lines[303].split()
    fields[1] = repr(float(fields[1]) + 1.0)
    lines.insert(304, " ".join(fields))  # file line 305
    (tmp_path / "gt.txt").write_text("\n".join(lines) + "\n")
    original = read_trajectory(folder / "groundtruth.txt")
    subset = original.subset(np.arange(0, len(original), 3))  # includes the 301st pose
    write_trajectory(tmp_path / "est.txt", subset.poses, format="tum", timestamps=subset.timestamps)
    args = ["eval", "--gt", str(tmp_path / "gt.txt"), "--pred", str(tmp_path / "est.txt")]
    args += ["--json", str(tmp_path / "m.json")]
    assert main(args) == 0
    captured = capsys.readouterr()
    assert "movo eval: warning: " in captured.err
    assert "(line 305: not later than the line before)" in captured.err
    assert "779 poses matched by timestamps within 0.02 s; dropped 1557 of 2336 ground-truth" in captured.out
    # each row once, closest first, ties to the earlier row: the estimate is the first of the two rows
    assert float(table_row(captured.out, "est")[7]) == 0.0
    assert json.loads((tmp_path / "m.json").read_text())["file_warnings"][0].startswith(str(tmp_path))
    # evo's rule takes the later of two equal stamps, the shifted pose: 1 m error in 1 of 779 pairs
    assert main([*args, "--association", "evo"]) == 0
    output = capsys.readouterr().out
    assert "nearest timestamps within 0.01 s (evo)" in output
    assert "association: equal frame ids (KITTI) or nearest timestamp within 0.01 s (<=)" in output
    assert float(table_row(output, "est")[7]) == pytest.approx(1 / np.sqrt(779), rel=1e-9)
