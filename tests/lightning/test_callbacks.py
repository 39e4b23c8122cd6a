"""Trajectory callbacks: chaining by hand, metrics by hand, plots, prediction files, the LR stop."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from movo.lightning.callbacks import StopOnLowLR
from movo.lightning.cli import lightning_main
from movo.lightning.predictions import chain_predictions
from movo.metrics import sequence_metrics


def _translation(x: float, y: float, z: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = (x, y, z)
    return T


def _yaw(angle: float, translation=(0.0, 0.0, 0.0)) -> np.ndarray:
    """Rotation about the camera's y axis (KITTI yaw), then the translation."""
    c, s = math.cos(angle), math.sin(angle)
    T = np.eye(4)
    T[:3, :3] = [[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]]
    T[:3, 3] = translation
    return T


def test_convention_chain_predictions_right_multiplies_from_identity():
    # 1 m forward, then turn 90 degrees about y and move 1 m along the new camera's x.
    first, second = _translation(0, 0, 1), _yaw(math.pi / 2, (1.0, 0.0, 0.0))
    (trajectory,) = chain_predictions([("a", 0, first, first), ("a", 1, second, second)]).values()
    np.testing.assert_allclose(trajectory.pred[0], np.eye(4))
    np.testing.assert_allclose(trajectory.pred[1][:3, 3], [0.0, 0.0, 1.0])
    # T_2 = T_1 @ T_rel: the translation (1, 0, 0) of the second step is expressed in camera 1, which is
    # still aligned with the world, so the camera ends at (1, 0, 1), turned by 90 degrees.
    np.testing.assert_allclose(trajectory.pred[2][:3, 3], [1.0, 0.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(trajectory.pred[2][:3, :3], _yaw(math.pi / 2)[:3, :3], atol=1e-12)
    np.testing.assert_array_equal(trajectory.frames, [0, 1, 2])
    np.testing.assert_allclose(trajectory.gt, trajectory.pred)


def test_convention_chain_predictions_sorts_and_deduplicates_per_sequence():
    steps = [_translation(0, 0, k + 1.0) for k in range(4)]
    records = [("b", 2 * k, steps[k], None) for k in range(4)]
    shuffled = [records[2], records[0], records[3], records[1], records[0], records[3]]  # DDP padding repeats
    shuffled += [("a", 0, _translation(1, 0, 0), None)]
    trajectories = chain_predictions(shuffled)
    assert list(trajectories) == ["a", "b"]
    b = trajectories["b"]
    np.testing.assert_array_equal(b.frames, [0, 2, 4, 6, 8])  # stride 2 pairs (0, 2), (2, 4), ...
    np.testing.assert_allclose(b.pred[:, 2, 3], [0.0, 1.0, 3.0, 6.0, 10.0])
    assert b.gt is None


def test_sequence_metrics_by_hand():
    # A staircase in the x-z plane, 1 m per frame, without rotation; the prediction is twice as long.
    positions = [(0, 0, 0), (0, 0, 1), (1, 0, 1), (1, 0, 2)]
    gt = np.stack([_translation(*p) for p in positions]).astype(np.float64)
    pred = np.stack([_translation(*(2.0 * np.asarray(p))) for p in positions])
    values = sequence_metrics(gt, pred)
    assert values["rpe_t"] == pytest.approx(1.0)  # every step is 1 m too long
    assert values["rpe_r"] == pytest.approx(0.0, abs=1e-9)
    assert values["ate_none"] == pytest.approx(math.sqrt((0 + 1 + 2 + 5) / 4))  # |p_pred - p_gt| = |p_gt|
    assert values["ate_sim3"] == pytest.approx(0.0, abs=1e-9)  # a pure scale error
    assert 0.0 < values["ate"] < values["ate_none"]
    assert math.isnan(values["t_rel"]) and math.isnan(values["t_rel_rmse"])  # 3 m: no 100 m segment
    same = sequence_metrics(gt, gt)
    assert same["ate"] == pytest.approx(0.0, abs=1e-12) and same["rpe_t"] == pytest.approx(0.0, abs=1e-12)


def test_sequence_metrics_kitti_on_a_long_trajectory():
    gt = np.stack([_translation(0, 0, float(k)) for k in range(201)])
    pred = gt.copy()
    pred[:, 2, 3] *= 1.01  # 1 % too long
    values = sequence_metrics(gt, pred)
    assert math.isnan(values["ate"])  # a straight line has no unique SE(3) alignment
    # The devkit's 100 m segment ends at the first frame *beyond* 100 m: 101 frames of 1 m, so the error
    # is 1.01 m, divided by the nominal 100 m: 1.01 %; the RMSE variant uses the same segments.
    assert values["t_rel"] == pytest.approx(1.01)
    assert values["r_rel"] == pytest.approx(0.0, abs=1e-9)
    assert values["t_rel_rmse"] == pytest.approx(1.01)
    assert values["rpe_t"] == pytest.approx(0.01)


def test_validate_writes_plots_and_metrics_json(make_config, tmp_path):
    import json

    import matplotlib.image

    config = make_config(data={"val_sequences": 2})
    cli = lightning_main(["validate", "--config", str(config)])
    log_dir = tmp_path / "lightning_logs" / "version_0"
    plots = sorted((log_dir / "trajectory_plots").glob("val_epoch=0_*.png"))
    assert len(plots) == 2
    image = matplotlib.image.imread(plots[0])
    assert image.ndim == 3 and image.shape[0] > 100
    results = json.loads((log_dir / "trajectory_metrics" / "val_epoch=0.json").read_text())
    assert set(results) == {*cli.datamodule.dataset("val").sequences, "mean"}
    mean_ate = np.mean([results[s]["ate_none"] for s in results if s != "mean"])
    assert results["mean"]["ate_none"] == pytest.approx(mean_ate)
    assert float(cli.trainer.callback_metrics["val/ate_none"]) == pytest.approx(mean_ate, rel=1e-6)


def test_sanity_check_is_not_evaluated(make_config, tmp_path):
    # A real sanity check (2 validation batches of 2 pairs) and no validation epoch after it
    # (check_val_every_n_epoch=2 with 1 epoch): whatever trajectory output exists came from the sanity check.
    trainer = {"max_epochs": 1, "check_val_every_n_epoch": 2, "num_sanity_val_steps": 2}
    config = make_config(data={"val_sequences": 2}, trainer=trainer)
    cli = lightning_main(["fit", "--config", str(config)])
    assert cli.trainer.num_sanity_val_batches == [2]  # the sanity check did run on validation batches
    assert not list(tmp_path.rglob("trajectory_metrics/*.json"))
    assert not list(tmp_path.rglob("trajectory_plots/*.png"))
    logged = {*cli.trainer.callback_metrics, *cli.trainer.logged_metrics}
    assert not [name for name in logged if name.startswith("val/")], sorted(logged)
    # a validation epoch with the same settings is evaluated: the absence above is the guard's doing
    validated = lightning_main(["validate", "--config", str(config)])
    assert list(tmp_path.rglob("trajectory_metrics/*.json"))
    assert "val/ate_none" in validated.trainer.callback_metrics


def _pose_from_vector_by_hand(vector: np.ndarray) -> np.ndarray:
    """The 6-DoF vector (t_x, t_y, t_z, r_x, r_y, r_z) -> 4x4, R = Rz Ry Rx (docs/conventions.md), numpy."""
    (cx, cy, cz), (sx, sy, sz) = np.cos(vector[3:]), np.sin(vector[3:])
    rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    T = np.eye(4)
    T[:3, :3] = rz @ ry @ rx
    T[:3, 3] = vector[:3]
    return T


def test_predict_writes_files_movo_eval_reads(make_config, tmp_path):
    from movo.metrics import read_trajectory

    out = tmp_path / "predictions"
    config = make_config()
    cli = lightning_main(["predict", "--config", str(config), f"--prediction_writer.output_dir={out}"])
    predictions = cli.trainer.predict_loop.predictions
    poses = torch.cat([p["pose"] for p in predictions]).double().numpy()
    frames = torch.cat([p["frame"] for p in predictions]).numpy()
    (sequence,) = {s for p in predictions for s in p["sequence"]}
    order = np.argsort(frames)
    np.testing.assert_array_equal(frames[order], np.arange(len(frames)))  # stride 1 pairs (k, k + 1)
    # T_0 = I, T_k+1 = T_k @ T_rel,k, chained here one 4x4 product at a time
    expected = [np.eye(4)]
    for vector in poses[order]:
        expected.append(expected[-1] @ _pose_from_vector_by_hand(vector))
    written = read_trajectory(out / f"{sequence}.txt")
    assert len(written.poses) == len(frames) + 1
    np.testing.assert_allclose(written.poses, np.stack(expected), atol=1e-5)
    # the ground truth file is the dataset's trajectory moved to start at the identity: inv(T_w_0) T_w_k
    trajectory = cli.datamodule.dataset("predict").trajectory(sequence)[: len(frames) + 1]
    np.testing.assert_allclose(
        read_trajectory(out / "ground_truth" / f"{sequence}.txt").poses,
        np.linalg.inv(trajectory[0]) @ trajectory,
        atol=1e-5,
    )


def test_movo_eval_reads_the_prediction_files(make_config, tmp_path):
    import json

    from movo.cli import main as movo_main

    out = tmp_path / "predictions"
    config = make_config(data={"stride": 2, "sequence_length": 7})
    lightning_main(["predict", "--config", str(config), f"--prediction_writer.output_dir={out}"])
    (path,) = out.glob("*.txt")
    assert len(path.read_text().splitlines()) == 4  # 3 pairs (0, 2), (2, 4), (4, 6): 4 poses
    report = tmp_path / "report.json"
    movo_main(["eval", "--gt", str(out / "ground_truth"), "--pred", str(out), "--json", str(report)])
    assert path.stem in report.read_text() and json.loads(report.read_text())


def test_predict_tum_format(make_config, tmp_path):
    from movo.metrics import read_trajectory

    out = tmp_path / "tum"
    config = make_config()
    argv = ["predict", "--config", str(config), f"--prediction_writer.output_dir={out}"]
    cli = lightning_main([*argv, "--prediction_writer.format=tum", "--prediction_writer.frame_period=0.5"])
    (path,) = out.glob("*.txt")
    trajectory = read_trajectory(path, format="tum")
    # the synthetic frames have times (the dataset's timestamps): those, not frame x frame_period
    dataset = cli.datamodule.dataset("test")
    expected = dataset.timestamps(path.stem)[: len(trajectory.poses)]
    assert len(trajectory.poses) == 5 and not np.allclose(expected, 0.5 * np.arange(5))
    np.testing.assert_allclose(trajectory.timestamps, expected)


def test_stop_on_low_lr_stops_after_the_epoch(make_config):
    config = make_config(
        model={"optimizer": {"class_path": "torch.optim.Adam", "init_args": {"lr": 1e-6}}},
        trainer={"max_epochs": 4, "limit_val_batches": 0},
    )
    cli = lightning_main(["fit", "--config", str(config)])
    assert cli.trainer.current_epoch == 1
    assert cli.trainer.global_step == cli.trainer.num_training_batches  # one epoch of steps
    config = make_config(trainer={"max_epochs": 2, "limit_val_batches": 0})
    cli = lightning_main(["fit", "--config", str(config)])
    assert cli.trainer.current_epoch == 2  # lr 1e-3 >= 1e-5: no early stop


def test_convention_stop_on_low_lr_waits_for_every_parameter_group():
    from types import SimpleNamespace

    def trainer(*rates: float) -> SimpleNamespace:
        optimizer = SimpleNamespace(param_groups=[{"lr": rate} for rate in rates])
        return SimpleNamespace(optimizers=[optimizer], should_stop=False)

    callback = StopOnLowLR(min_lr=1e-5)
    for rates, stops in (((1e-6, 1e-3), False), ((1e-6, 2e-6), True), ((1e-5,), False)):
        state = trainer(*rates)
        callback.on_train_epoch_end(state, None)
        assert state.should_stop is stops, rates


def test_convention_stop_on_low_lr_rejects_bad_threshold():
    with pytest.raises(ValueError, match="min_lr"):
        StopOnLowLR(min_lr=-1.0)


@pytest.fixture
def svg_backend():
    """A non-Agg backend selected by the user (``svg`` needs no display); restored afterwards."""
    import matplotlib

    previous = matplotlib.get_backend()
    matplotlib.use("svg")
    yield "svg"
    matplotlib.use(previous)


def test_plot_trajectory_leaves_the_users_backend(svg_backend, tmp_path):
    import matplotlib
    import matplotlib.image

    from movo.metrics.plots import save_figure, top_view_figure

    steps = [_translation(0, 0, 1.0), _yaw(0.1, (0.1, 0.0, 1.0))]
    (trajectory,) = chain_predictions([("a", k, step, step) for k, step in enumerate(steps)]).values()
    figure = top_view_figure(trajectory.gt[:, :3, 3], {"prediction": trajectory.pred[:, :3, 3]}, title="a")
    save_figure(figure, tmp_path / "a.png")
    assert matplotlib.get_backend() == svg_backend
    assert matplotlib.image.imread(tmp_path / "a.png").shape == (600, 600, 4)  # 6 x 6 in at 100 dpi
    # The x-z plane of the camera centres: the ground truth's line ends at its last centre's (x, z).
    gt_line = figure.axes[0].get_lines()[0]
    np.testing.assert_allclose(gt_line.get_xdata(), trajectory.gt[:, 0, 3])
    np.testing.assert_allclose(gt_line.get_ydata(), trajectory.gt[:, 2, 3])


def _fake_predict(tmp_path, records_output, dataset=None):
    """Run PredictionWriter.write_on_epoch_end on one step output, as `movo predict` does; TUM format."""
    from types import SimpleNamespace

    from movo.lightning.callbacks import PredictionWriter

    trainer = SimpleNamespace(
        is_global_zero=True,
        world_size=1,
        log_dir=str(tmp_path),
        default_root_dir=str(tmp_path),
        predict_dataloaders=SimpleNamespace(dataset=dataset),
    )
    writer = PredictionWriter(output_dir=str(tmp_path / "out"), format="tum", frame_period=0.5)
    writer.write_on_epoch_end(trainer, None, [[records_output]], None)
    return writer.paths


def _step_output(frames, times=None, sequence="desk"):
    from movo.geometry import pose_from_vector

    pose = torch.zeros(len(frames), 6, dtype=torch.float64)
    pose[:, 2] = 0.1  # 10 cm forward per pair
    output = {
        "sequence": [sequence] * len(frames),
        "frame": torch.tensor(frames),
        "pose": pose,
        "T_rel": pose_from_vector(pose),
        "T_rel_gt": pose_from_vector(pose),
    }
    if times is not None:
        output["timestamp"] = torch.tensor(times, dtype=torch.float64)
    return output


#: real TUM times (fr1/desk): unix seconds, needing float64, unevenly spaced
TIMES = [1305031102.175304, 1305031102.211214, 1305031102.243211, 1305031102.275326, 1305031102.311267]


def test_prediction_record_carries_the_batch_timestamps():
    from movo.lightning.task import _prediction_record

    batch = {
        "sequence": ["desk", "desk"],
        "frame": torch.tensor([0, 1]),
        "timestamp": torch.tensor(TIMES[:2], dtype=torch.float64),
    }
    record = _prediction_record(batch, torch.zeros(2, 6))
    assert record["timestamp"].dtype == torch.float64
    assert record["timestamp"].tolist() == TIMES[:2]  # to the microsecond: no float32 on the way


def test_predict_tum_rows_carry_the_frames_real_times(tmp_path):
    from movo.metrics import read_trajectory

    class Dataset:
        def timestamps(self, sequence):
            assert sequence == "desk"
            return np.asarray(TIMES)

    # stride 2: pairs (0, 2), (2, 4); rows are frames 0, 2, 4, the last one's time from the dataset
    (path,) = _fake_predict(tmp_path, _step_output([0, 2], [TIMES[0], TIMES[2]]), Dataset())
    trajectory = read_trajectory(path, format="tum")
    np.testing.assert_allclose(trajectory.timestamps, [TIMES[0], TIMES[2], TIMES[4]], rtol=0, atol=1e-6)
    np.testing.assert_allclose(trajectory.poses[:, 2, 3], [0.0, 0.1, 0.2], atol=1e-12)
    gt = read_trajectory(tmp_path / "out" / "ground_truth" / "desk.txt", format="tum")
    np.testing.assert_allclose(gt.timestamps, trajectory.timestamps, rtol=0, atol=0)


def test_predict_tum_last_row_time_is_extrapolated_without_the_dataset(tmp_path):
    from movo.metrics import read_trajectory

    with pytest.warns(UserWarning, match="no time for frame 3.*extrapolated"):
        (path,) = _fake_predict(tmp_path, _step_output([0, 1, 2], TIMES[:3]))
    expected = [*TIMES[:3], TIMES[2] + (TIMES[2] - TIMES[1])]
    np.testing.assert_allclose(read_trajectory(path, format="tum").timestamps, expected, rtol=0, atol=1e-6)


def test_predict_tum_without_times_falls_back_to_frame_period_with_a_warning(tmp_path):
    from movo.metrics import read_trajectory

    with pytest.warns(UserWarning, match="no 'timestamp'.*frame x frame_period"):
        (path,) = _fake_predict(tmp_path, _step_output([3, 4]))
    np.testing.assert_allclose(read_trajectory(path, format="tum").timestamps, [1.5, 2.0, 2.5])


def test_predict_tum_real_frames_carry_the_rgb_times_and_movo_eval_associates_them(data_root, tmp_path):
    pytest.importorskip("cv2")
    import json
    from pathlib import Path

    from movo.cli import main as movo_main
    from movo.metrics import read_trajectory

    root = data_root / "real" / "tum_rgbd"
    sequence = "rgbd_dataset_freiburg1_desk_9frames"
    out = tmp_path / "predictions"
    config = Path(__file__).resolve().parents[2] / "examples" / "configs" / "tum.yaml"
    argv = [
        "predict", "--config", str(config), f"--data.root={root}", f"--data.test_sequences=[{sequence}]",
        "--data.batch_size=4", "--data.num_workers=0", f"--trainer.default_root_dir={tmp_path}",
        "--trainer.enable_progress_bar=false", "--trainer.logger=false",
        "--prediction_writer.format=tum", f"--prediction_writer.output_dir={out}",
    ]  # fmt: skip
    lightning_main(argv)
    written = read_trajectory(out / f"{sequence}.txt", format="tum")
    rgb = sorted(float(p.stem) for p in (root / sequence / "rgb").glob("*.png"))  # the frames' own times
    assert len(written.poses) == len(rgb) == 9  # 8 pairs: every frame is a row, the last one included
    np.testing.assert_allclose(written.timestamps, rgb, rtol=0, atol=1e-6)
    report = tmp_path / "report.json"
    gt = root / sequence / "groundtruth.txt"
    movo_main(["eval", "--gt", str(gt), "--pred", str(out / f"{sequence}.txt"), "--format", "tum",
               "--json", str(report)])  # fmt: skip
    result = json.loads(report.read_text())["sequences"][sequence]
    assert result["poses_pred"] == result["poses_matched"] == 9  # every row found its ground truth
