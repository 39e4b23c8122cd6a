"""``movo odometry`` end to end on real excerpts: outputs, agreement with the library and ``movo eval``,
resume, protocol checks and clear errors."""

from __future__ import annotations

import json
import subprocess
import sys
import warnings

import numpy as np
import pytest

import movo
from movo.metrics import read_trajectory
from movo.metrics.cli import main as eval_main
from movo.vo.cli import main

from .conftest import link_kitti, link_tum, write_frame_folder

KITTI_SIZE = ["--image-size", "24", "80"]
TUM_SIZE = ["--image-size", "48", "64"]


def _run(*args) -> int:
    return main([*map(str, args), "--no-progress"])


def _eval_numbers(capsys, gt, pred, align="se3", tmp=None):
    path = tmp / "eval.json"
    assert eval_main(["--gt", str(gt), "--pred", str(pred), "--align", align, "--json", str(path)]) == 0
    capsys.readouterr()
    return json.loads(path.read_text())["sequences"]


@pytest.mark.parametrize("kind", ["kitti", "tum"])
def test_least_squares_outputs_match_the_library_and_movo_eval(kind, kitti_seq, tum_seq, tmp_path, capsys):
    root, size = (kitti_seq, KITTI_SIZE) if kind == "kitti" else (tum_seq, TUM_SIZE)
    out = tmp_path / "out"
    assert _run("--dataset", kind, "--root", root, "--method", "least_squares", *size, "--out", out) == 0
    printed = capsys.readouterr().out
    assert "method: least_squares" in printed and "image_size: [" in printed
    sequence = root.name
    estimate = read_trajectory(out / f"{sequence}.txt")
    protocol = json.loads((out / "protocol.json").read_text())
    assert protocol["method"] == "least_squares" and protocol["depth"] == (
        "stereo" if kind == "kitti" else "files"
    )
    assert protocol["image_size"] == [int(size[1]), int(size[2])] and protocol["flow"]["name"] == "dis"
    assert (out / f"{sequence}.png").stat().st_size > 0
    np.testing.assert_allclose(estimate.poses[0], np.eye(4), atol=1e-15)
    if kind == "kitti":  # no times.txt: KITTI 12 columns, one line per frame
        assert estimate.format == "kitti" and len(estimate) == 6
        assert len((out / f"{sequence}.txt").read_text().split("\n")[0].split()) == 12
    else:  # TUM, with the frames' own timestamps
        assert estimate.format == "tum" and len(estimate) == 9
        stamps = sorted(float(path.stem) for path in (root / "rgb").iterdir())  # the frames shipped
        np.testing.assert_array_equal(estimate.timestamps, stamps)
    # the library call gives the same trajectory
    from movo.data import KittiOdometry, TumRgbd

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        size_tuple = (int(size[1]), int(size[2]))
        dataset = (
            KittiOdometry(root, camera=0, depth="stereo", image_size=size_tuple)
            if kind == "kitti"
            else TumRgbd(root, image_size=size_tuple)
        )
    library = movo.odometry(dataset, "least_squares")
    np.testing.assert_allclose(library.poses, estimate.poses, rtol=0, atol=1e-12)
    # metrics.json holds what movo eval prints for the written files
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["command"].startswith("movo eval --gt")
    evaluated = _eval_numbers(capsys, out / "ground_truth", out, tmp=tmp_path)
    assert evaluated[sequence] == metrics["sequences"][sequence]
    if kind == "kitti":  # and the withheld ground truth itself gives the same numbers
        evaluated = _eval_numbers(capsys, root / "poses.txt", out / f"{sequence}.txt", tmp=tmp_path)
        assert evaluated[sequence]["ate_m"] == metrics["sequences"][sequence]["ate_m"]
    # sanity at these tiny sizes: well below the distance travelled (KITTI 01: ~5 m in 5 pairs; TUM ~0.1 m)
    assert metrics["sequences"][sequence]["ate_m"]["rmse"] < (2.5 if kind == "kitti" else 0.05)


def test_align_reaches_metrics_json(kitti_seq, tmp_path, capsys):
    out = tmp_path / "out"
    argv = ["--dataset", "kitti", "--root", kitti_seq, "--method", "least_squares", *KITTI_SIZE]
    assert _run(*argv, "--align", "sim3", "--out", out) == 0
    capsys.readouterr()
    metrics = json.loads((out / "metrics.json").read_text())
    assert "--align sim3" in metrics["command"]
    sequence = kitti_seq.name
    sim3 = _eval_numbers(capsys, out / "ground_truth", out, align="sim3", tmp=tmp_path)[sequence]
    se3 = _eval_numbers(capsys, out / "ground_truth", out, align="se3", tmp=tmp_path)[sequence]
    assert metrics["sequences"][sequence] == sim3 and sim3["ate_m"] != se3["ate_m"]


def test_checkpoint_and_hybrid(tum_seq, tiny_checkpoint, tmp_path, capsys):
    from movo.vo import PriorCalibration

    out = tmp_path / "net"
    assert (
        _run(
            "--dataset",
            "tum",
            "--root",
            tum_seq,
            "--method",
            "checkpoint",
            "--checkpoint",
            tiny_checkpoint,
            "--batch-size",
            "3",
            "--out",
            out,
        )
        == 0
    )
    protocol = json.loads((out / "protocol.json").read_text())
    assert protocol["image_size"] == [24, 80]  # the checkpoint's own input size
    assert protocol["method_settings"]["input_size"] == [24, 80]
    assert len(protocol["checkpoint_sha256"]) == 64
    assert len(read_trajectory(out / f"{tum_seq.name}.txt")) == 9
    prior = PriorCalibration(sigma=[0.01] * 3 + [0.01] * 3, weight=0.0).save(tmp_path / "prior.json")
    out = tmp_path / "hybrid"
    assert (
        _run(
            "--dataset",
            "tum",
            "--root",
            tum_seq,
            "--method",
            "hybrid",
            "--checkpoint",
            tiny_checkpoint,
            "--prior",
            prior,
            *TUM_SIZE,
            "--out",
            out,
        )
        == 0
    )
    protocol = json.loads((out / "protocol.json").read_text())
    assert protocol["method_settings"]["prior_weight"] == 0.0 and protocol["image_size"] == [48, 64]
    hybrid = read_trajectory(out / f"{tum_seq.name}.txt")
    # prior weight 0: the solver's minimum reached from the network's pose, i.e. least squares
    assert (
        _run(
            "--dataset",
            "tum",
            "--root",
            tum_seq,
            "--method",
            "least_squares",
            *TUM_SIZE,
            "--out",
            tmp_path / "ls",
        )
        == 0
    )
    least_squares = read_trajectory(tmp_path / "ls" / f"{tum_seq.name}.txt")
    np.testing.assert_allclose(hybrid.poses, least_squares.poses, atol=1e-6)


def test_resume_after_a_kill_gives_the_uninterrupted_result(kitti_seq, tmp_path, capsys):
    args = [
        "--dataset",
        "kitti",
        "--root",
        kitti_seq,
        "--method",
        "least_squares",
        *KITTI_SIZE,
        "--batch-size",
        "2",
        "--save-every",
        "2",
        "--no-progress",
    ]
    args = [str(a) for a in args]
    assert main([*args, "--out", str(tmp_path / "whole")]) == 0
    saves = []

    def kill(sequence, poses):
        saves.append(len(poses))
        if len(poses) == 4:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        main([*args, "--out", str(tmp_path / "killed")], on_save=kill)
    assert saves == [2, 4] and not (tmp_path / "killed" / "01.txt").exists()
    assert np.load(tmp_path / "killed" / ".partial" / "01.npy").shape == (4, 4, 4)
    resumed = []
    assert main([*args, "--out", str(tmp_path / "killed")], on_save=lambda s, p: resumed.append(len(p))) == 0
    assert resumed == []  # the 5th pair only: no new partial state, nothing redone
    assert (tmp_path / "killed" / "01.txt").read_text() == (tmp_path / "whole" / "01.txt").read_text()
    assert not (tmp_path / "killed" / ".partial").exists()  # the partial state, and its empty folder, gone
    capsys.readouterr()
    assert main([*args, "--out", str(tmp_path / "killed")]) == 0
    assert "finished already" in capsys.readouterr().out


def test_rerun_with_another_protocol_is_refused(kitti_seq, tmp_path, capsys):
    out = tmp_path / "out"
    assert (
        _run(
            "--dataset", "kitti", "--root", kitti_seq, "--method", "least_squares", *KITTI_SIZE, "--out", out
        )
        == 0
    )
    assert (
        _run(
            "--dataset",
            "kitti",
            "--root",
            kitti_seq,
            "--method",
            "least_squares",
            "--flow",
            "farneback",
            *KITTI_SIZE,
            "--out",
            out,
        )
        == 2
    )
    error = capsys.readouterr().err
    assert "another protocol" in error and "flow" in error


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--method", "checkpoint"], "needs a checkpoint"),
        (["--method", "hybrid"], "needs a checkpoint"),
        (["--method", "checkpoint", "--checkpoint", "missing.ckpt"], "checkpoint not found: missing.ckpt"),
        (["--method", "least_squares", "--checkpoint", "x.ckpt"], "uses no network"),
        (["--method", "least_squares", "--batch-size", "0"], "--batch-size"),
    ],
)
def test_exception_clear_errors(kitti_seq, tmp_path, capsys, extra, message):
    assert _run("--dataset", "kitti", "--root", kitti_seq, *extra, "--out", tmp_path / "out") == 2
    assert message in capsys.readouterr().err


def test_exception_tum_has_no_stereo_depth(tum_seq, tmp_path, capsys):
    with pytest.raises(SystemExit):  # one vocabulary (movo.data.DEPTHS): TUM's Kinect images are "files"
        _run("--dataset", "tum", "--root", tum_seq, "--depth", "sensor", "--out", tmp_path / "o")
    assert "--depth: invalid choice: 'sensor'" in capsys.readouterr().err
    out = tmp_path / "out"
    assert _run("--dataset", "tum", "--root", tum_seq, "--depth", "stereo", "--out", out) == 2
    assert "--depth stereo: the tum dataset has no stereo pair; use files" in capsys.readouterr().err
    assert not out.exists()


def test_tum_camera_given_for_a_folder_not_named_after_it(data_root, tmp_path, capsys):
    root = link_tum(data_root, tmp_path / "t" / "desk")  # the name does not say freiburg1
    args = ["--dataset", "tum", "--root", root, "--method", "least_squares", *TUM_SIZE]
    assert _run(*args, "--out", tmp_path / "a") == 2
    error = capsys.readouterr().err  # worded for the command line, which has no camera_matrix=
    assert "does not name its camera" in error and "camera_matrix" not in error
    assert "--camera freiburg1|freiburg2|freiburg3|ros, or --intrinsics FX FY CX CY" in error
    assert _run(*args, "--camera", "freiburg1", "--out", tmp_path / "b") == 0
    # --intrinsics with freiburg1's K (the images are not undistorted): the same trajectory
    assert _run(*args, "--intrinsics", "517.3", "516.5", "318.6", "255.3", "--out", tmp_path / "k") == 0
    np.testing.assert_array_equal(
        read_trajectory(tmp_path / "b" / "desk.txt").poses, read_trajectory(tmp_path / "k" / "desk.txt").poses
    )
    assert (
        json.loads((tmp_path / "b" / "protocol.json").read_text())["sequences"]["desk"]["camera"]
        == "freiburg1"
    )
    named = link_tum(data_root, tmp_path / "u" / "rgbd_dataset_freiburg1_desk")
    named_args = ["--dataset", "tum", "--root", named, "--method", "least_squares", *TUM_SIZE]
    assert _run(*named_args, "--out", tmp_path / "c") == 0
    capsys.readouterr()
    np.testing.assert_array_equal(  # the same intrinsics, so the same trajectory
        read_trajectory(tmp_path / "b" / "desk.txt").poses,
        read_trajectory(tmp_path / "c" / "rgbd_dataset_freiburg1_desk.txt").poses,
    )
    kitti_args = ["--dataset", "kitti", "--root", root, "--method", "least_squares"]
    assert _run(*kitti_args, "--camera", "freiburg1", "--out", tmp_path / "d") == 2
    assert "a KITTI camera is 0, 1" in capsys.readouterr().err


def test_hybrid_without_prior_calibrates_one_and_keeps_it(tum_seq, tiny_checkpoint, tmp_path, capsys):
    from movo.vo import PriorCalibration
    from movo.vo.calibrate import calibrate_checkpoint

    out = tmp_path / "o"
    base = ["--dataset", "tum", "--root", tum_seq, "--checkpoint", tiny_checkpoint, "--out", out]
    assert _run(*base, "--method", "hybrid", *TUM_SIZE) == 0
    assert "calibrating the hybrid's prior" in capsys.readouterr().err
    kept = PriorCalibration.load(out / "prior.json")
    # what python -m movo.vo.calibrate gives for the footage's kind (hand-held) at the solver's size
    direct = calibrate_checkpoint(tiny_checkpoint, (48, 64), "handheld")
    assert (kept.sigma, kept.weight, kept.source) == (direct.sigma, direct.weight, direct.source)
    protocol = json.loads((out / "protocol.json").read_text())
    assert protocol["prior"] == str((out / "prior.json").resolve())
    assert _run(*base, "--method", "hybrid", *TUM_SIZE) == 0  # done, resumed: the kept prior, not again
    assert "calibrating" not in capsys.readouterr().err


def test_exception_checkpoint_size(tum_seq, tiny_checkpoint, tmp_path, capsys):
    base = ["--dataset", "tum", "--root", tum_seq, "--checkpoint", tiny_checkpoint, "--out", tmp_path / "o"]
    assert _run(*base, "--method", "checkpoint", *TUM_SIZE) == 2
    assert "its own input size 24 80" in capsys.readouterr().err


def test_exception_no_depth_source(data_root, tmp_path, capsys):
    root = link_kitti(data_root, tmp_path / "mono" / "01")
    for path in (root / "image_1").iterdir():
        path.unlink()
    (root / "image_1").rmdir()
    assert (
        _run("--dataset", "kitti", "--root", root, "--method", "least_squares", "--out", tmp_path / "o") == 2
    )
    assert "partner camera" in capsys.readouterr().err


def _readers_without_ground_truth(make):
    try:
        make()
    except FileNotFoundError as error:
        if "poses" in str(error) or "groundtruth" in str(error):
            pytest.skip("the readers of this movo need ground truth")
        raise


@pytest.mark.parametrize("kind", ["kitti", "tum"])
def test_without_ground_truth(kind, data_root, tmp_path, capsys):
    from movo.data import KittiOdometry, TumRgbd

    if kind == "kitti":
        root = link_kitti(data_root, tmp_path / "k" / "01", ground_truth=False)
        _readers_without_ground_truth(lambda: KittiOdometry(root, camera=0, depth="stereo"))
        size = KITTI_SIZE
    else:
        root = link_tum(data_root, tmp_path / "t" / "rgbd_dataset_freiburg1_desk", ground_truth=False)
        _readers_without_ground_truth(lambda: TumRgbd(root))
        size = TUM_SIZE
    out = tmp_path / "out"
    assert _run("--dataset", kind, "--root", root, "--method", "least_squares", *size, "--out", out) == 0
    assert not (out / "metrics.json").exists() and not (out / "ground_truth").exists()
    estimate = read_trajectory(out / f"{root.name}.txt")
    assert len(estimate) == (6 if kind == "kitti" else 9) and (out / f"{root.name}.png").is_file()
    # with the ground truth back, the same method gives the same poses
    with_gt = (
        link_kitti(data_root, tmp_path / "k2" / "01")
        if kind == "kitti"
        else link_tum(data_root, tmp_path / "t2" / "rgbd_dataset_freiburg1_desk")
    )
    assert (
        _run(
            "--dataset", kind, "--root", with_gt, "--method", "least_squares", *size, "--out", tmp_path / "o2"
        )
        == 0
    )
    np.testing.assert_allclose(
        read_trajectory(tmp_path / "o2" / f"{root.name}.txt").poses, estimate.poses, atol=1e-12
    )


def test_help_is_light_and_lists_the_owners_names():
    # the method and flow names come from movo.vo.pipeline.METHODS and movo.data.FLOW_ESTIMATORS (which
    # import torch); Lightning is never imported for --help
    code = (
        "import sys\nfrom movo.cli import main\ntry:\n    main(['odometry', '--help'])\nexcept SystemExit:\n"
        "    pass\nprint('lightning' in sys.modules)"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert result.stdout.strip().endswith("False")
    from movo.data import FLOW_ESTIMATORS
    from movo.vo.pipeline import METHODS

    assert "{" + ",".join(METHODS) + "}" in result.stdout
    assert "{" + ",".join(FLOW_ESTIMATORS) + "}" in result.stdout


def test_registered_in_movo_cli():
    from movo.cli import SUBCOMMANDS

    assert SUBCOMMANDS["odometry"][:2] == ("movo.vo.cli", "main")


def test_discoman_sequence_named_after_its_folder(data_root, tmp_path, capsys):
    root = data_root / "real/discoman_sample_000001"
    out = tmp_path / "out"
    args = ["--dataset", "discoman", "--root", root, "--method", "least_squares", "--image-size", "45", "80"]
    assert _run(*args, "--out", out) == 2  # the intrinsics are not in DISCOMAN's files
    assert "--intrinsics" in capsys.readouterr().err
    assert _run(*args, "--intrinsics", "320", "320", "319.5", "179.5", "--out", out) == 0
    estimate = read_trajectory(out / "discoman_sample_000001.txt")
    assert len(estimate) == 5 and (out / "ground_truth" / "discoman_sample_000001.txt").is_file()
    metrics = json.loads((out / "metrics.json").read_text())
    assert list(metrics["sequences"]) == ["discoman_sample_000001"]


def test_frame_folders_with_and_without_ground_truth(tmp_path, capsys):
    root = tmp_path / "footage"
    truth = write_frame_folder(root / "walk", seed=1)
    write_frame_folder(root / "drive", seed=2, times=False, poses=False)
    out = tmp_path / "out"
    assert _run("--dataset", "folder", "--root", root, "--method", "least_squares", "--out", out) == 0
    walk, drive = read_trajectory(out / "walk.txt"), read_trajectory(out / "drive.txt")
    assert walk.format == "tum" and walk.timestamps[0] == 100.0  # the frames' own times
    assert drive.format == "kitti" and len(drive) == 6  # no times: KITTI from the identity
    metrics = json.loads((out / "metrics.json").read_text())
    assert list(metrics["sequences"]) == ["walk"]  # no ground truth for "drive"
    assert (out / "walk.png").is_file() and (out / "drive.png").is_file()
    # the ground truth of metrics.json is the folder's poses.txt at the frames
    np.testing.assert_allclose(read_trajectory(out / "ground_truth" / "walk.txt").poses, truth, atol=1e-12)
    assert metrics["sequences"]["walk"]["ate_m"]["rmse"] < 0.02


def test_exception_frame_folder_without_depth(tmp_path, capsys):
    import shutil

    root = tmp_path / "walk"
    write_frame_folder(root, seed=1)
    shutil.rmtree(root / "depth")
    args = ["--dataset", "folder", "--root", root, "--method", "least_squares"]
    assert _run(*args, "--out", tmp_path / "o") == 2
    assert "no depth" in capsys.readouterr().err
