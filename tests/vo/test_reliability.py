"""``movo odometry`` and ``movo.odometry`` on damaged or unusual input: never a silent wrong trajectory, never
a traceback. Each test feeds one such input and checks the result against what a correct run gives (the
same input undamaged, the frames' own times, the uninterrupted run) or the exact refusal."""

from __future__ import annotations

import errno
import json
import os
import shlex
import shutil

import numpy as np
import pytest
import torch

import movo
from movo.metrics import read_trajectory
from movo.metrics.cli import main as eval_main
from movo.vo.cli import main

from .conftest import link_tum, write_frame_folder

TUM_SIZE = ["--image-size", "48", "64"]
LEAST_SQUARES = ["--method", "least_squares", "--no-progress"]


def _run(*args) -> int:
    return main([*map(str, args), "--no-progress"])


def _folder_args(root, out):
    return ["--dataset", "folder", "--root", str(root), *LEAST_SQUARES, "--out", str(out)]


def _tum_copy(data_root, target, ground_truth=True):
    """The fr1/desk excerpt with its lists copied (editable) and its images linked."""
    root = link_tum(data_root, target, ground_truth=ground_truth)
    for name in ("rgb", "depth"):
        (root / name).unlink()
        (root / name).mkdir()
        for path in (data_root / "real/tum_rgbd/rgbd_dataset_freiburg1_desk_9frames" / name).iterdir():
            os.symlink(path, root / name / path.name)
    return root


# -- wrong results with exit code 0 ------------------------------------------------------------------
def test_tum_frame_left_out_is_reported_and_leaves_a_gap(data_root, tmp_path, capsys):
    root = _tum_copy(data_root, tmp_path / "rgbd_dataset_freiburg1_desk")
    depth = sorted((root / "depth").iterdir())
    rgb = sorted((root / "rgb").iterdir())
    depth[4].unlink()  # frame 4's depth: its rgb frame has no depth within 0.02 s
    rgb[6].unlink()  # and frame 6's image
    out = tmp_path / "out"
    assert _run("--dataset", "tum", "--root", root, *LEAST_SQUARES, *TUM_SIZE, "--out", out) == 0
    error = capsys.readouterr().err
    assert "1 rgb frames listed in rgb.txt have no depth frame" in error
    assert "1 rgb frames listed in rgb.txt have no file" in error
    left_out = sorted([float(rgb[4].stem), float(rgb[6].stem)])
    protocol = json.loads((out / "protocol.json").read_text())
    assert protocol["sequences"][root.name]["left_out"] == left_out
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["frames"][root.name]["left_out"] == left_out
    estimate = read_trajectory(out / f"{root.name}.txt")  # the times show the gaps
    kept = [float(p.stem) for i, p in enumerate(rgb) if i not in (4, 6)]
    np.testing.assert_array_equal(estimate.timestamps, kept)


def _drop_ground_truth_around(path, time, half_width):
    lines = path.read_text().splitlines()
    kept = [
        line
        for line in lines
        if line.startswith("#") or not line.strip() or abs(float(line.split()[0]) - time) > half_width
    ]
    path.write_text("\n".join(kept) + "\n")


def test_tum_frames_without_ground_truth_are_estimated_and_left_out_of_the_metrics(
    data_root, tmp_path, capsys
):
    root = _tum_copy(data_root, tmp_path / "rgbd_dataset_freiburg1_desk")
    gt = root / "groundtruth.txt"
    gt.unlink()
    shutil.copy(data_root / "real/tum_rgbd/rgbd_dataset_freiburg1_desk_9frames/groundtruth.txt", gt)
    stamps = sorted(float(p.stem) for p in (root / "rgb").iterdir())
    _drop_ground_truth_around(gt, stamps[4], 0.06)  # a 0.12 s mocap dropout around frame 4
    inside = [t for t in stamps if abs(t - stamps[4]) < 0.06]  # frames 3-5, at 30 Hz
    out = tmp_path / "out"
    assert _run("--dataset", "tum", "--root", root, *LEAST_SQUARES, *TUM_SIZE, "--out", out) == 0
    assert f"{len(inside)} of 9 frames have no ground-truth pose" in capsys.readouterr().err
    estimate = read_trajectory(out / f"{root.name}.txt")
    np.testing.assert_array_equal(estimate.timestamps, stamps)  # every frame estimated
    # the same poses as with the full ground truth: the ground truth decided nothing
    full = tmp_path / "full"
    whole = link_tum(data_root, tmp_path / "w" / "rgbd_dataset_freiburg1_desk")
    assert _run("--dataset", "tum", "--root", whole, *LEAST_SQUARES, *TUM_SIZE, "--out", full) == 0
    np.testing.assert_array_equal(estimate.poses, read_trajectory(full / f"{root.name}.txt").poses)
    ground_truth = read_trajectory(out / "ground_truth" / f"{root.name}.txt")
    assert len(ground_truth) == 9 - len(inside) and not set(inside) & set(ground_truth.timestamps)
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["frames"][root.name]["estimated_without_ground_truth"] == len(inside)
    from movo.data import TumRgbd

    with pytest.warns(UserWarning, match="no ground-truth pose"):
        reader = TumRgbd(root)
    assert reader.num_frames(root.name) == 9
    unknown = [i for i, t in enumerate(stamps) if t in inside]
    assert reader.pairs and all(t not in unknown and u not in unknown for _, t, u in reader.pairs)


def test_all_zero_depth_is_an_error_naming_the_pair(tmp_path, capsys):
    import cv2

    for with_poses in (False, True):
        root = tmp_path / f"walk{with_poses}"
        write_frame_folder(root, seed=1, poses=with_poses, depth_png=True)
        for path in (root / "depth").iterdir():
            cv2.imwrite(str(path), np.zeros((48, 64), np.uint16))
        assert main(_folder_args(root, tmp_path / f"out{with_poses}")) == 2
        error = capsys.readouterr().err
        assert f"sequence {root.name}, pair 0 -> 1: 0 of 3072 pixels have valid flow and depth" in error
        assert not (tmp_path / f"out{with_poses}" / f"{root.name}.txt").exists()


def test_resume_after_editing_calib_txt_is_refused(tmp_path, capsys):
    root = tmp_path / "walk"
    write_frame_folder(root, seed=1)
    out = tmp_path / "out"
    assert main(_folder_args(root, out)) == 0
    (out / "walk.txt").unlink()  # as if it had been killed before the end
    calib = (root / "calib.txt").read_text().split()
    (root / "calib.txt").write_text(" ".join([str(float(calib[0]) * 1.1), *calib[1:]]) + "\n")
    capsys.readouterr()
    assert main(_folder_args(root, out)) == 2
    assert "another protocol (differs in sequences)" in capsys.readouterr().err
    (root / "calib.txt").write_text(" ".join(calib) + "\n")  # the same numbers again: accepted
    assert main(_folder_args(root, out)) == 0


def test_resume_of_a_network_with_another_batch_size_is_refused(tum_seq, tiny_checkpoint, tmp_path, capsys):
    args = ["--dataset", "tum", "--root", tum_seq, "--method", "checkpoint", "--checkpoint", tiny_checkpoint]
    out = tmp_path / "out"
    assert _run(*args, "--batch-size", "3", "--out", out) == 0
    capsys.readouterr()
    assert _run(*args, "--batch-size", "2", "--out", out) == 2
    assert "differs in batch_size" in capsys.readouterr().err


def test_frames_are_sorted_naturally(tmp_path):
    truth = write_frame_folder(tmp_path / "a" / "walk", seed=3, frames=9, name=lambda f: str(f + 8))
    write_frame_folder(tmp_path / "b" / "walk", seed=3, frames=9, name=lambda f: f"{f + 8:06d}")
    from movo.data import FrameFolder

    files = FrameFolder(tmp_path / "a" / "walk").frame_files("walk")
    assert [p.stem for p in files] == [str(f) for f in range(8, 17)]
    assert main(_folder_args(tmp_path / "a" / "walk", tmp_path / "oa")) == 0
    assert main(_folder_args(tmp_path / "b" / "walk", tmp_path / "ob")) == 0
    unpadded = read_trajectory(tmp_path / "oa" / "walk.txt")
    np.testing.assert_array_equal(unpadded.poses, read_trajectory(tmp_path / "ob" / "walk.txt").poses)
    metrics = json.loads((tmp_path / "oa" / "metrics.json").read_text())["sequences"]["walk"]
    assert metrics["ate_m"]["rmse"] < 0.02 and len(truth) == 9


def test_two_images_of_one_frame_are_refused(tmp_path, capsys):
    root = tmp_path / "walk"
    write_frame_folder(root, seed=1, times=False)
    shutil.copy(root / "images" / "000004.png", root / "images" / "000004.jpg")
    assert main(_folder_args(root, tmp_path / "out")) == 2
    assert "two images of frame '000004' (000004.jpg and 000004.png)" in capsys.readouterr().err


@pytest.mark.parametrize(
    "result, message",
    [
        (lambda b: torch.full((b, 4, 4), float("nan")), "sequence 00, pair 0 -> 1: method"),
        (lambda b: 2 * torch.eye(4).expand(b, 4, 4), "not a rigid motion"),
        (lambda b: torch.eye(4).expand(b + 1, 4, 4), "returned shape (3, 4, 4) for a batch of 2 pairs"),
    ],
)
def test_a_method_returning_no_rigid_motion_is_refused(result, message):
    from movo.data import SyntheticDataset
    from movo.vo.pipeline import PairError

    dataset = SyntheticDataset("indoor", sequence_length=3, image_size=(24, 32))
    with pytest.raises(PairError, match=message.replace("(", r"\(").replace(")", r"\)")):
        movo.odometry(dataset, lambda batch: result(len(batch["flow"])), flow=None, batch_size=2)


# -- tracebacks that are messages now ------------------------------------------------------------------
def test_image_size_below_the_flow_estimators_minimum(tum_seq, tmp_path, capsys):
    args = ["--dataset", "tum", "--root", tum_seq, *LEAST_SQUARES, "--out", tmp_path / "o"]
    assert _run(*args, "--image-size", "7", "5") == 2
    assert "7x5 pixels is too small for flow 'dis', which needs at least 16" in capsys.readouterr().err
    assert _run(*args, "--image-size", "12", "40") == 2  # a size at which OpenCV's DIS crashes the process
    assert "12x40 pixels is too small" in capsys.readouterr().err


def test_metrics_that_cannot_be_computed_are_a_note(tmp_path, capsys):
    root = tmp_path / "short"
    write_frame_folder(root, seed=1, frames=2)
    out = tmp_path / "out"
    for _ in range(2):  # the rerun finds the trajectory written and skips it: still no traceback
        assert main(_folder_args(root, out)) == 0
        assert "no metrics:" in capsys.readouterr().err
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["sequences"] == {} and metrics["skipped"]["short"].startswith("no metrics")
    assert metrics["command"] is None and len(read_trajectory(out / "short.txt")) == 2


def test_out_that_is_a_file(tmp_path, capsys):
    root = tmp_path / "walk"
    write_frame_folder(root, seed=1)
    (tmp_path / "file").write_text("x")
    assert main(_folder_args(root, tmp_path / "file")) == 2
    assert "exists and is not a folder" in capsys.readouterr().err
    assert main(_folder_args(root, tmp_path / "file" / "under")) == 2
    assert "a part of the path is a file" in capsys.readouterr().err
    assert (tmp_path / "file").read_text() == "x"


def test_full_disk_names_the_path_and_leaves_no_partial_file(tmp_path, capsys, monkeypatch):
    root = tmp_path / "walk"
    write_frame_folder(root, seed=1)
    out = tmp_path / "out"

    def full(path, *args, **kwargs):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))

    monkeypatch.setattr("movo.vo.outputs.write_trajectory", full)
    assert main(_folder_args(root, out)) == 2
    assert f"{out / 'walk.txt'}: No space left on device" in capsys.readouterr().err
    assert not (out / "walk.txt").exists() and not [p for p in out.iterdir() if p.name.startswith(".walk")]


def test_damaged_partial_state(tmp_path, capsys):
    root = tmp_path / "walk"
    write_frame_folder(root, seed=1)
    out = tmp_path / "out"
    args = [*_folder_args(root, out), "--batch-size", "2", "--save-every", "2"]
    assert main(args) == 0
    (out / "walk.txt").unlink()  # as if killed while writing the partial state of the first 4 pairs
    partial = out / ".partial" / "walk.npy"
    partial.parent.mkdir(exist_ok=True)
    np.save(partial, np.tile(np.eye(4), (4, 1, 1)))
    partial.write_bytes(partial.read_bytes()[:-40])  # truncated
    assert main(args) == 2
    error = capsys.readouterr().err
    assert f"{partial}: the partial state of sequence walk is damaged" in error and "remove it" in error
    partial.unlink()
    assert main(args) == 0


# -- misleading messages ------------------------------------------------------------------------------
def test_metrics_command_works_when_a_sequence_has_no_ground_truth(tmp_path, capsys):
    root = tmp_path / "footage"
    write_frame_folder(root / "seqA", seed=1)
    write_frame_folder(root / "seqB", seed=2, poses=False)
    out = tmp_path / "out"
    assert main(_folder_args(root, out)) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    command = shlex.split(metrics["command"])
    capsys.readouterr()
    assert command[:2] == ["movo", "eval"]
    assert eval_main([*command[2:], "--json", str(tmp_path / "eval.json")]) == 0
    assert json.loads((tmp_path / "eval.json").read_text())["sequences"] == metrics["sequences"]


def test_folder_intrinsics_replace_calib_txt(tmp_path):
    root = tmp_path / "walk"
    write_frame_folder(root, seed=1)
    out = tmp_path / "with_calib"
    assert main(_folder_args(root, out)) == 0
    fx, fy, cx, cy = (root / "calib.txt").read_text().split()
    (root / "calib.txt").unlink()
    args = [*_folder_args(root, tmp_path / "with_option"), "--intrinsics", fx, fy, cx, cy]
    assert main(args) == 0
    np.testing.assert_array_equal(
        read_trajectory(out / "walk.txt").poses, read_trajectory(tmp_path / "with_option" / "walk.txt").poses
    )


def test_exception_odometry_arguments_are_checked_first(tmp_path):
    from movo.data import SyntheticDataset

    with pytest.raises(TypeError, match=r"dataset must be a frame source .* got the str '/some/folder'"):
        movo.odometry("/some/folder")
    dataset = SyntheticDataset("indoor", sequence_length=3, image_size=(24, 32))
    with pytest.raises(TypeError, match="method must be one of .* got 3"):
        movo.odometry(dataset, method=3)


def test_prior_of_another_checkpoint_or_size(tum_seq, tiny_checkpoint, tmp_path, capsys):
    import hashlib

    from movo.vo import PriorCalibration

    def prior(checkpoint_sha256, size):
        source = {"checkpoint": "other.ckpt", "checkpoint_sha256": checkpoint_sha256, "image_size": size}
        return PriorCalibration(sigma=[0.01] * 6, weight=0.0, source=source).save(tmp_path / "prior.json")

    args = ["--dataset", "tum", "--root", tum_seq, "--method", "hybrid", "--checkpoint", tiny_checkpoint]
    args += ["--prior", tmp_path / "prior.json", *TUM_SIZE]
    prior("0" * 64, [48, 64])
    assert _run(*args, "--out", tmp_path / "a") == 2
    assert "the prior was calibrated for checkpoint other.ckpt" in capsys.readouterr().err
    prior(hashlib.sha256(tiny_checkpoint.read_bytes()).hexdigest(), [240, 320])
    assert _run(*args, "--out", tmp_path / "b") == 0
    assert "calibrated at 240x320 but the pairs are 48x64" in capsys.readouterr().err


# -- smaller ---------------------------------------------------------------------------------------------
def test_a_killed_runs_temporary_files_are_removed(tmp_path):
    root = tmp_path / "walk"
    write_frame_folder(root, seed=1)
    out = tmp_path / "out"
    assert main(_folder_args(root, out)) == 0
    (out / "walk.txt").unlink()
    (out / ".walk.0123abcd.png").write_bytes(b"")  # what a kill -9 during the figure leaves
    (out / ".partial").mkdir()
    assert main(_folder_args(root, out)) == 0
    assert sorted(p.name for p in out.iterdir() if p.name.startswith(".")) == []


def test_tum_camera_default_given_on_a_rerun(tum_seq, tmp_path, capsys):
    args = ["--dataset", "tum", "--root", tum_seq, *LEAST_SQUARES, *TUM_SIZE, "--out", tmp_path / "o"]
    assert _run(*args) == 0
    (tmp_path / "o" / f"{tum_seq.name}.txt").unlink()
    assert _run(*args, "--camera", "freiburg1") == 0  # the camera the folder name gave: the same run
    assert _run(*args, "--camera", "freiburg2") == 2  # another camera: another run
    assert "differs in sequences" in capsys.readouterr().err


def test_tum_times_are_written_with_their_own_digits(tum_seq, tmp_path):
    assert (
        _run("--dataset", "tum", "--root", tum_seq, *LEAST_SQUARES, *TUM_SIZE, "--out", tmp_path / "o") == 0
    )
    written = [
        line.split()[0] for line in (tmp_path / "o" / f"{tum_seq.name}.txt").read_text().splitlines()[1:]
    ]
    stems = sorted(path.stem for path in (tum_seq / "rgb").iterdir())
    assert [float(w) for w in written] == [float(stem) for stem in stems]  # the same float64
    assert all(len(w) <= len(stem) for w, stem in zip(written, stems))  # no more digits than the input
