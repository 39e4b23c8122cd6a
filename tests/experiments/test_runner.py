"""Smoke runs of every table through ``movo experiment``, resumption, skipping, and the data they use."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from lightning.pytorch import Callback

from movo.cli import main as movo_main
from movo.data import RENDER_VERSION, build_flow_estimator, validate_sample
from movo.experiments import (
    PackedDataset,
    load_table,
    path_length,
    realistic_valid,
    run_single,
    run_status,
)
from movo.experiments.data import _settings, prepare_benchmark, write_json_atomic
from movo.experiments.runner import success_rate
from movo.metrics import read_trajectory

TABLES = Path(__file__).resolve().parents[2] / "examples" / "experiments"
SMOKE_RUNS = {
    "indoor": ["gated_motion_maps", "least_squares"],
    "outdoor": ["gated_flow_disparity", "least_squares"],
    "indoor_hard": ["gated_flow"],
    "outdoor_hard": ["least_squares"],
}


def _quiet(capsys):
    return capsys.readouterr().out


@pytest.mark.parametrize("name", sorted(SMOKE_RUNS))
def test_smoke_table_runs_and_aggregates(tmp_path, name, capsys):
    table_file = TABLES / f"{name}.yaml"
    out = tmp_path / name
    only = SMOKE_RUNS[name]
    status = movo_main(["experiment", "run", str(table_file), "--smoke", "--out", str(out), "--only", *only])
    assert status == 0
    table = load_table(table_file, profile="smoke")
    metric_names = table.protocol["metrics"]
    for run in table.runs(only):
        folder = run.folder(out)
        assert (folder / "done.json").is_file() and (folder / "config.yaml").is_file()
        metrics = json.loads((folder / "metrics.json").read_text())
        assert set(metric_names) <= set(metrics["test"]["mean"]) | {
            "t_rel",
            "r_rel",
            "t_rel_rmse",
            "r_rel_rmse",
        }
        sequences = metrics["test"]["sequences"]
        assert list(sequences) == ["00"]
        # Trajectory files: prediction and ground truth on the same frames, the ground truth matching the
        # generator's poses at the pair frames.
        pred = read_trajectory(folder / "trajectories" / "00.txt", format="kitti").poses
        gt = read_trajectory(folder / "trajectories" / "ground_truth" / "00.txt", format="kitti").poses
        dataset = PackedDataset(out / "data", "test")
        frames = [t for _, t, _ in dataset.pairs] + [dataset.pairs[-1][2]]
        truth = dataset.trajectory("00")[frames]
        np.testing.assert_allclose(gt, np.linalg.inv(truth[0]) @ truth, atol=1e-4)
        assert pred.shape == gt.shape
        assert list(folder.glob("logs/version_*/trajectory_plots/test_*.png"))
        if run.configuration.trainable:
            assert (folder / "checkpoints" / "last.ckpt").is_file()
            assert metrics["training"]["global_step"] == 2  # the smoke profile's max_steps
    printed = _quiet(capsys)
    assert "| Method |" in printed
    markdown = (out / "table.md").read_text()
    for configuration in table.configurations:
        line = next(row for row in markdown.splitlines() if row.startswith(f"| {configuration.label} |"))
        # Runs not made show dashes; made ones count their seed.
        seeds = line.split("|")[-3].strip()
        assert seeds == ("1" if configuration.name in only else "—"), line


def test_finished_run_is_skipped_and_settings_are_checked(tmp_path, capsys):
    table = load_table(TABLES / "indoor.yaml", profile="smoke")
    run = table.runs(["least_squares"])[0]
    first = run_single(run, tmp_path, log=lambda _: None)
    assert first["status"] == "done"
    done = run.folder(tmp_path) / "done.json"
    stamp = done.stat().st_mtime_ns
    second = run_single(run, tmp_path, log=lambda _: None)
    assert second["status"] == "skipped" and done.stat().st_mtime_ns == stamp
    assert second["test"] == first["test"]
    other = load_table(TABLES / "indoor.yaml", profile="smoke", overrides=["protocol.huber_delta=2.0"])
    with pytest.raises(ValueError, match="other settings"):
        run_single(other.runs(["least_squares"])[0], tmp_path, log=lambda _: None)
    changed_data = load_table(
        TABLES / "indoor.yaml", profile="smoke", overrides=["benchmark.depth_noise=0.5"]
    )
    with pytest.raises(ValueError, match="other settings"):
        prepare_benchmark(changed_data.benchmark, tmp_path / "data")


class _Kill(Callback):
    """Interrupts training at the start of the second epoch, after the first epoch's checkpoint."""

    def on_train_epoch_start(self, trainer, pl_module):
        if trainer.current_epoch == 1:
            raise RuntimeError("killed")


def test_killed_run_resumes_from_last_checkpoint(tmp_path):
    table = load_table(
        TABLES / "indoor.yaml",
        profile="smoke",
        overrides=["training.max_steps=null", "training.max_epochs=2", "training.batch_size=1"],
    )
    run = table.runs(["gated_flow"])[0]
    with pytest.raises(RuntimeError, match="killed"):
        run_single(run, tmp_path, extra_callbacks=[_Kill()], log=lambda _: None)
    assert run_status(run, tmp_path) == "partial"
    assert not (run.folder(tmp_path) / "done.json").exists()
    steps_per_epoch = len(PackedDataset(tmp_path / "data", "train"))  # batch size 1
    result = run_single(run, tmp_path, log=lambda _: None)
    assert result["training"]["resumed_from"].endswith("last.ckpt")
    assert result["training"]["resumed_at_step"] == steps_per_epoch
    assert result["training"]["global_step"] == 2 * steps_per_epoch
    assert run_status(run, tmp_path) == "done"
    assert len(list(run.folder(tmp_path).glob("logs/version_*"))) == 2  # the first log is kept


def test_packed_data_schema_and_realistic_inputs(tmp_path):
    table = load_table(TABLES / "indoor_hard.yaml", profile="smoke")
    metadata = prepare_benchmark(table.benchmark, tmp_path)
    assert metadata["complete"] and metadata["settings"]["flow"]["name"] == "dis"
    assert metadata["settings"]["render_version"] == RENDER_VERSION
    dataset = PackedDataset(tmp_path, "train")
    sample = dataset[0]
    validate_sample(sample)
    assert dataset.pairs[0] == ("00", 0, 2)  # every second frame
    assert sample["image"].shape == (3, 24, 40)
    # The flow is the estimator's, not the exact one: it differs from the rigid flow of the true pose.
    assert metadata["splits"]["train"]["flow_epe_mean_px"] > 0
    # Depth holes are unknown depth and invalid pixels.
    assert (sample["depth"] == 0).any()
    assert not sample["valid"][sample["depth"] == 0].any()
    # Each split has its own scenes: test images differ from training images.
    assert not torch.equal(PackedDataset(tmp_path, "test")[0]["image"], sample["image"])


def test_realistic_valid_by_hand():
    flow = torch.zeros(1, 2, 3, 4)
    flow[0, 0, 0, 0] = -0.5  # leaves on the left
    flow[0, 1, 2, 1] = 0.5  # leaves at the bottom
    flow[0, 0, 1, 1] = float("nan")
    depth = torch.ones(1, 1, 3, 4)
    depth[0, 0, 1, 3] = 0.0
    expected = torch.tensor([[0, 1, 1, 1], [1, 0, 1, 0], [1, 0, 1, 1]], dtype=torch.bool)
    assert torch.equal(realistic_valid(flow, depth)[0, 0], expected)


def test_success_rate_and_path_length_by_hand():
    poses = np.eye(4)[None].repeat(4, 0)
    poses[:, 0, 3] = [0.0, 3.0, 3.0, 3.0]
    poses[:, 2, 3] = [0.0, 4.0, 4.0, 5.0]
    assert path_length(poses) == pytest.approx(6.0)
    per_sequence = {"a": {"ate": 1.0}, "b": {"ate": 1.3}, "c": {"ate": None}, "d": {"ate": math.nan}}
    lengths = {"a": 6.0, "b": 6.0, "c": 6.0, "d": 6.0}
    assert success_rate(per_sequence, lengths, 0.2) == pytest.approx(25.0)  # 1.2 m allowed
    assert success_rate(per_sequence, lengths, 0.25) == pytest.approx(50.0)


def test_cli_errors_are_clear(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)  # the default --out is relative to the working directory
    with pytest.raises(SystemExit) as info:
        movo_main(["experiment", "run", str(tmp_path / "missing.yaml")])
    assert info.value.code == 2
    assert "missing.yaml" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        movo_main(["experiment", "run", str(TABLES / "indoor.yaml"), "--smoke", "--only", "resnet"])
    assert "no run" in capsys.readouterr().err
    assert not (tmp_path / "runs").exists()  # nothing written for a command that failed


@pytest.mark.parametrize("version", [None, RENDER_VERSION + 1])
def test_data_of_another_or_an_unrecorded_render_version_is_refused(tmp_path, version):
    """Same settings otherwise, complete: only the renderer version tells the folder apart."""
    table = load_table(TABLES / "indoor.yaml", profile="smoke")
    flow = table.benchmark["flow"]
    settings = _settings(table.benchmark, build_flow_estimator(flow["estimator"], **flow["params"]))
    if version is None:
        del settings["render_version"]  # a folder prepared before the version was recorded
    else:
        settings["render_version"] = version
    write_json_atomic(tmp_path / "metadata.json", {"settings": settings, "complete": True, "splits": {}})
    expected = "records no renderer version" if version is None else f"renderer version {version}"
    with pytest.raises(ValueError, match=expected):
        prepare_benchmark(table.benchmark, tmp_path)
