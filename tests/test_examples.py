"""The examples run: the end-to-end flow script (a few steps) and every config of examples/configs."""

from __future__ import annotations

import importlib.util
import json
import math
import warnings
from pathlib import Path

import pytest
import yaml

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
CONFIGS = sorted((EXAMPLES / "configs").glob("*.yaml"))
#: configs of real datasets: their data.root is a command-line argument.
REAL = {"kitti.yaml", "tum.yaml", "adapt_kitti.yaml", "adapt_tum.yaml", "adapt_handheld.yaml"}


def _load(path: Path):
    spec = importlib.util.spec_from_file_location(path.stem, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_end_to_end_flow_trains_the_flow_network_through_motion_maps(capsys):
    example = _load(EXAMPLES / "end_to_end_flow.py")
    argv = ["--steps", "4", "--sequences", "1", "--sequence-length", "7", "--image-size", "32", "64"]
    result = example.main([*argv, "--batch-size", "2"])
    assert result["steps"] == 4
    # the pose loss alone reaches the flow network through MotionMapLayer
    assert math.isfinite(result["flow_gradient"]) and result["flow_gradient"] > 0
    assert math.isfinite(result["pose_loss_end"])
    assert "gradient of the pose loss reaching the flow network" in capsys.readouterr().out


def test_there_are_the_five_configs():
    names = {p.name for p in CONFIGS}
    assert {"quickstart.yaml", "discoman_like.yaml", "kitti_like.yaml", "kitti.yaml", "tum.yaml"} <= names


@pytest.mark.parametrize("config", [c for c in CONFIGS if c.name not in REAL], ids=lambda p: p.name)
def test_synthetic_config_fast_dev_run(config, tmp_path):

    from movo.lightning.cli import lightning_main

    text = yaml.safe_load(config.read_text())
    assert text["data"]["class_path"] == "movo.lightning.SyntheticDataModule"
    # The config as shipped, with fewer and shorter sequences so that one batch is quick to render.
    argv = [
        "fit", "--config", str(config), "--trainer.fast_dev_run=true",
        f"--trainer.default_root_dir={tmp_path}", "--trainer.enable_progress_bar=false",
        "--data.init_args.train_sequences=1", "--data.init_args.val_sequences=1",
        "--data.init_args.sequence_length=9", "--data.init_args.batch_size=2",
    ]  # fmt: skip
    cli = lightning_main(argv)
    assert cli.trainer.state.finished and cli.trainer.global_step == 1


def test_kitti_config_on_real_kitti_frames(data_root, tmp_path):
    pytest.importorskip("cv2")
    import torch

    from movo.lightning.cli import lightning_main

    sequence = "kitti_odom_01_000000-000050"
    argv = [
        "fit", "--config", str(EXAMPLES / "configs" / "kitti.yaml"),
        f"--data.root={data_root / 'real' / sequence}",
        f"--data.train_sequences=[{sequence}]", f"--data.val_sequences=[{sequence}]",
        "--data.test_sequences=[]",
        "--data.camera=0", "--data.batch_size=2", "--trainer.fast_dev_run=true",
        f"--trainer.default_root_dir={tmp_path}", "--trainer.enable_progress_bar=false",
    ]  # fmt: skip
    cli = lightning_main(argv)
    assert cli.trainer.global_step == 1
    assert torch.isfinite(cli.trainer.callback_metrics["train/loss"])


def test_tum_config_on_real_tum_frames(data_root, tmp_path):
    pytest.importorskip("cv2")

    from movo.lightning.cli import lightning_main

    root = data_root / "real" / "tum_rgbd"
    sequence = "rgbd_dataset_freiburg1_desk_9frames"  # the shorter of the two recordings there
    argv = [
        "fit", "--config", str(EXAMPLES / "configs" / "tum.yaml"), f"--data.root={root}",
        f"--data.train_sequences=[{sequence}]", f"--data.val_sequences=[{sequence}]",
        "--data.test_sequences=[]",
        "--data.batch_size=2", "--trainer.fast_dev_run=true", f"--trainer.default_root_dir={tmp_path}",
        "--trainer.enable_progress_bar=false",
    ]  # fmt: skip
    cli = lightning_main(argv)
    assert cli.trainer.global_step == 1


def _checkpoint_of(config: Path, path: Path) -> Path:
    """A checkpoint of the config's architecture (untrained): what ``init_checkpoint`` loads."""
    import torch

    from movo.lightning import VisualOdometryTask

    text = yaml.safe_load(config.read_text())
    args, size = text["model"]["init_args"], text["data"]["init_args"]["image_size"]  # the CLI links them
    task = VisualOdometryTask(network=args["network"], input=args["input"], input_size=size)
    torch.save({"state_dict": task.state_dict()}, path)
    return path


@pytest.mark.parametrize(
    "name, folder, sequence",
    [
        ("adapt_tum.yaml", "tum_rgbd", "rgbd_dataset_freiburg1_rpy_200frames"),
        ("adapt_kitti.yaml", "kitti_odom_01_000000-000050", "kitti_odom_01_000000-000050"),
    ],
)
def test_adapt_configs_on_real_frames_without_labels(name, folder, sequence, data_root, tmp_path):
    pytest.importorskip("cv2")
    import torch

    from movo.lightning.cli import lightning_main

    config = EXAMPLES / "configs" / name
    checkpoint = _checkpoint_of(config, tmp_path / "start.ckpt")
    argv = [
        "fit", "--config", str(config), f"--data.root={data_root / 'real' / folder}",
        f"--model.init_checkpoint={checkpoint}", "--trainer.fast_dev_run=true",
        f"--trainer.default_root_dir={tmp_path}", "--trainer.enable_progress_bar=false",
    ]  # fmt: skip
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # TUM excerpts list frames whose files are not shipped
        cli = lightning_main(argv)
    assert cli.trainer.global_step == 1
    assert torch.isfinite(cli.trainer.callback_metrics["train/loss"])
    # the frame ranges of the config split the sequence
    frames = {split: [t for _, t, _ in cli.datamodule.dataset(split).pairs] for split in ("train", "test")}
    assert max(frames["train"]) < min(frames["test"])


def test_adapt_handheld_starts_from_the_shipped_model_by_name(data_root, tmp_path):
    pytest.importorskip("cv2")
    import torch

    from movo.lightning import VisualOdometryTask
    from movo.lightning.cli import lightning_main
    from movo.models import resolve_checkpoint

    config = EXAMPLES / "configs" / "adapt_handheld.yaml"
    args = yaml.safe_load(config.read_text())["model"]["init_args"]
    task = VisualOdometryTask(
        network=args["network"],
        input=args["input"],
        input_size=(96, 128),
        init_checkpoint=args["init_checkpoint"],
    )
    shipped = torch.load(resolve_checkpoint(args["init_checkpoint"]), weights_only=True)["state_dict"]
    for key, value in task.state_dict().items():
        if key.startswith(("network.", "representation.")):
            torch.testing.assert_close(value, shipped[key].float(), rtol=0, atol=0)
    argv = [
        "fit", "--config", str(config), f"--data.root={data_root / 'real' / 'tum_rgbd'}",
        "--trainer.fast_dev_run=true", f"--trainer.default_root_dir={tmp_path}",
        "--trainer.enable_progress_bar=false",
    ]  # fmt: skip
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # TUM excerpts list frames whose files are not shipped
        cli = lightning_main(argv)
    assert cli.trainer.global_step == 1 and torch.isfinite(cli.trainer.callback_metrics["train/loss"])


def test_adapt_config_without_the_checkpoint_file_names_it(tmp_path):
    from movo.lightning.cli import lightning_main

    argv = [
        "fit", "--config", str(EXAMPLES / "configs" / "adapt_tum.yaml"), f"--data.root={tmp_path}",
        f"--model.init_checkpoint={tmp_path / 'missing.ckpt'}", f"--trainer.default_root_dir={tmp_path}",
    ]  # fmt: skip
    # the CLI reports the task's FileNotFoundError inside its own ValueError, with the message unchanged
    with pytest.raises(
        (FileNotFoundError, ValueError), match=r"init_checkpoint: no checkpoint file .*missing"
    ):
        lightning_main(argv)


@pytest.mark.parametrize("name", sorted(REAL))
def test_convention_real_configs_need_a_root(name, tmp_path):
    from movo.lightning.cli import lightning_main

    argv = ["fit", "--config", str(EXAMPLES / "configs" / name), f"--trainer.default_root_dir={tmp_path}"]
    with pytest.raises((ValueError, FileNotFoundError), match=r"data\.root"):
        lightning_main(argv)


def test_adaptation_table_means_changes_and_per_seed_values(tmp_path):
    table = _load(EXAMPLES / "adaptation_table.py").table

    def record(route, seed, ate, rpe_t, rpe_r, checkpoint_seed=None, wall=10.0):
        (tmp_path / f"{route}_seed{seed}.json").write_text(
            json.dumps(
                {
                    "route": route,
                    "seed": seed,
                    "checkpoint_seed": checkpoint_seed,
                    "test": {"ate": ate, "rpe_t": rpe_t, "rpe_r": rpe_r},
                    "wall_time_s": wall,
                }
            )
        )

    record("synthetic", 0, 1.0, 0.02, 4.0)
    record("synthetic", 1, 3.0, 0.04, 2.0)
    record("photometric", 0, 0.5, 0.01, 1.0)  # ratios 0.5 and 0.25 to synthetic seed 0
    record("photometric", 1, 1.5, 0.03, 2.0)  # ratios 0.75 and 1.0 to synthetic seed 1
    record("least_squares", 0, 0.1, 0.015, 0.6, checkpoint_seed=0)  # 0.015 / 0.03, 0.6 / 3.0
    lines = table(tmp_path).splitlines()
    assert (
        lines[2]
        == "| synthetic only (table checkpoint) | 0,1 | 2.0000 ± 1.4142 | 0.0300 ± 0.0141 | 3.00 ± 1.41 "
        "|  | 20 |"
    )
    # mean ratio 0.625 -> -38 % (rounded half to even: -37.5), RPE_r mean ratio 0.625 as well
    assert (
        lines[3] == "| photometric adaptation | 0,1 | 1.0000 ± 0.7071 | 0.0200 ± 0.0141 | 1.50 ± 0.71 "
        "| -38 % / -38 % | 20 |"
    )
    assert lines[4] == "| least squares (no training) | 0 | 0.1000 | 0.0150 | 0.60 | -50 % / -80 % | 10 |"
    assert "| photometric adaptation | 1 (1) | 1.5000 | 0.0300 | 2.00 |" in lines
