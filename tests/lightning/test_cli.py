"""The training CLI end to end: every model x input trains (fast_dev_run), bad configs fail clearly."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from movo.cli import main as movo_main
from movo.lightning.cli import lightning_main
from tests.helpers import PAPER_MODELS

#: (network, input) pairs of the paper's tables: the regressor (gated / plain) on every flow-based input,
#: and each baseline on its own input.
MODEL_INPUTS = list(PAPER_MODELS)


@pytest.mark.parametrize(("network", "input"), MODEL_INPUTS, ids=[f"{n}-{i}" for n, i in MODEL_INPUTS])
def test_fit_fast_dev_run_every_model_and_input(make_config, network, input):
    config = make_config(network=network, input=input)
    cli = movo_main(["fit", "--config", str(config), "--trainer.fast_dev_run=true"])
    trainer = cli.trainer
    assert trainer.state.finished
    assert trainer.global_step == 1
    loss = trainer.callback_metrics["train/loss"]
    assert torch.isfinite(loss)
    assert cli.model.network.in_channels == cli.model.representation.out_channels


def test_fit_updates_the_weights(make_config):
    config = make_config(network="gated", input="motion_maps")
    cli = lightning_main(["fit", "--config", str(config), "--trainer.max_steps=0"], run=True)
    before = {k: v.clone() for k, v in cli.model.state_dict().items()}
    cli = lightning_main(["fit", "--config", str(config), "--trainer.fast_dev_run=true"])
    changed = [k for k, v in cli.model.state_dict().items() if not torch.equal(v, before[k])]
    assert changed, "one optimiser step changed no weight"


def test_defaults_are_the_papers_optimizer_and_schedule(make_config):
    config = make_config()
    cli = lightning_main(["fit", "--config", str(config), "--trainer.fast_dev_run=true"])
    (optimizer,) = cli.trainer.optimizers
    assert isinstance(optimizer, torch.optim.Adam)
    assert optimizer.param_groups[0]["amsgrad"] is True
    assert (
        optimizer.param_groups[0]["initial_lr" if "initial_lr" in optimizer.param_groups[0] else "lr"] == 1e-3
    )
    (scheduler_config,) = cli.trainer.lr_scheduler_configs
    scheduler = scheduler_config.scheduler
    assert isinstance(scheduler, torch.optim.lr_scheduler.ReduceLROnPlateau)
    assert scheduler.factor == 0.5 and scheduler.patience == 10
    assert scheduler_config.monitor == "val/loss"


def test_optimizer_and_scheduler_from_the_config(make_config):
    config = make_config(
        model={
            "optimizer": {"class_path": "torch.optim.SGD", "init_args": {"lr": 0.05, "momentum": 0.9}},
            "lr_scheduler": {"class_path": "torch.optim.lr_scheduler.StepLR", "init_args": {"step_size": 3}},
        }
    )
    cli = lightning_main(["fit", "--config", str(config), "--trainer.fast_dev_run=true"])
    (optimizer,) = cli.trainer.optimizers
    assert isinstance(optimizer, torch.optim.SGD)
    assert optimizer.param_groups[0]["momentum"] == 0.9
    assert isinstance(cli.trainer.lr_scheduler_configs[0].scheduler, torch.optim.lr_scheduler.StepLR)


def test_validate_and_test_log_trajectory_metrics(make_config):
    config = make_config()
    cli = lightning_main(["validate", "--config", str(config)])
    metrics = cli.trainer.callback_metrics
    for name in ("val/loss", "val/ate_none", "val/rpe_t", "val/rpe_r"):
        assert name in metrics and torch.isfinite(metrics[name]), name
    cli = lightning_main(["test", "--config", str(config)])
    assert "test/ate_none" in cli.trainer.callback_metrics


def test_print_config_shows_the_defaults(make_config, capsys):
    config = make_config()
    with pytest.raises(SystemExit) as info:
        lightning_main(["fit", "--config", str(config), "--print_config"])
    assert info.value.code == 0
    out = capsys.readouterr().out
    for text in (
        "movo.lightning.VisualOdometryTask",
        "movo.lightning.SyntheticDataModule",
        "stop_on_low_lr",
        "trajectory_metrics",
        "min_lr: 1.0e-05",
    ):
        assert text in out, text


def test_model_input_size_follows_data_image_size(make_config, capsys):
    config = make_config(data={"image_size": [48, 80]})  # the tiny configs give no model.input_size
    cli = lightning_main(["--config", str(config)], run=False)
    assert cli.model.input_size == (48, 80) and cli.model.network.input_size == (48, 80)
    assert cli.datamodule.image_size == (48, 80)
    cli = lightning_main(["--config", str(config), "--data.image_size=[16, 32]"], run=False)
    assert cli.model.input_size == (16, 32)
    # the same size given twice is no contradiction; another one is, and says which keys
    cli = lightning_main(["--config", str(config), "--model.input_size=[48, 80]"], run=False)
    assert cli.model.input_size == (48, 80)
    with pytest.raises(SystemExit):
        lightning_main(["--config", str(config), "--model.input_size=[16, 32]"], run=False)
    err = capsys.readouterr().err
    assert "model.input_size=[16, 32]" in err and "contradicts data.image_size=[48, 80]" in err
    # data at the source's own size: the network keeps model.input_size, the representation resizes
    argv = ["--config", str(config), "--data.image_size=null", "--model.input_size=[16, 32]"]
    cli = lightning_main(argv, run=False)
    assert cli.datamodule.image_size is None and cli.model.input_size == (16, 32)
    cli = lightning_main(["--config", str(config), "--data.image_size=null"], run=False)
    assert cli.model.input_size == (96, 320)  # the task's default
    # --print_config shows the size once, under data (a link target is not printed)
    with pytest.raises(SystemExit):
        lightning_main(["fit", "--config", str(config), "--print_config"])
    printed = yaml.safe_load(capsys.readouterr().out)
    assert "input_size" not in printed["model"]["init_args"]
    assert printed["data"]["init_args"]["image_size"] == [48, 80]


def test_convention_unknown_network_is_named(make_config):
    config = make_config(network="resnet9000")
    with pytest.raises(ValueError, match=r"model\.network: unknown network 'resnet9000'.*gated"):
        lightning_main(["fit", "--config", str(config), "--trainer.fast_dev_run=true"])


def test_convention_unknown_input_is_named(make_config):
    config = make_config(input="sonar")
    with pytest.raises(ValueError, match=r"model\.input: unknown input representation 'sonar'.*motion_maps"):
        lightning_main(["fit", "--config", str(config), "--trainer.fast_dev_run=true"])


def test_convention_input_channels_must_match_the_representation(make_config):
    config = make_config(input="flow", model={"in_channels": 7})
    with pytest.raises(ValueError, match=r"model\.in_channels=7 does not match .*'flow'.* 2 channels"):
        lightning_main(["fit", "--config", str(config), "--trainer.fast_dev_run=true"])


def test_convention_missing_data_root_is_named(make_config, tmp_path):
    missing = tmp_path / "no_such_kitti"
    config = make_config(data_class="movo.lightning.KittiDataModule", data={"root": str(missing)})
    # jsonargparse wraps the data module's FileNotFoundError in a ValueError that quotes its message.
    with pytest.raises(
        (FileNotFoundError, ValueError), match=r"data\.root: .*no_such_kitti.* does not exist"
    ):
        lightning_main(["fit", "--config", str(config)])


def test_exception_data_errors_are_printed_alone(make_config, tmp_path, capsys):
    """``movo fit`` prints a data error as one message, without jsonargparse's Union report or a
    traceback: an omitted root (raised while jsonargparse builds the module), an unknown sequence and a
    damaged calib.txt (raised in setup)."""
    import cv2

    folder = tmp_path / "footage" / "walk" / "images"
    folder.mkdir(parents=True)
    for frame in range(3):
        cv2.imwrite(str(folder / f"{frame:06d}.png"), np.full((32, 64, 3), 40 * frame, np.uint8))
    (folder.parent / "calib.txt").write_text("nan 50 31.5 15.5\n")
    cases = [
        ({"root": None}, "data.root: give the folder of the frame folder dataset"),
        ({"root": str(tmp_path / "footage"), "train_sequences": ["nosuch"]}, "no frame folders ['nosuch']"),
        (
            {"root": str(tmp_path / "footage"), "train_sequences": ["walk"]},
            "calib.txt:1: value 1 must be finite",
        ),
    ]
    for data, message in cases:
        config = make_config(data_class="movo.lightning.FolderDataModule", data={**data, "flow": "farneback"})
        with pytest.raises(SystemExit) as exit_:
            movo_main(["fit", "--config", str(config), "--trainer.fast_dev_run=true"])
        error = capsys.readouterr().err
        assert exit_.value.code == 2 and "Union" not in error and "Traceback" not in error
        lines = [line for line in error.splitlines() if "error" in line]
        assert len(lines) == 1 and lines[0].startswith("movo fit: error: ") and message in lines[0]


def test_help_says_it_is_loading_at_once():
    import subprocess
    import sys

    process = subprocess.Popen(
        [sys.executable, "-m", "movo", "fit", "--help"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    first = process.stderr.readline()  # before Lightning is imported
    out, _ = process.communicate(timeout=300)
    assert first.strip() == "movo fit: loading Lightning ..." and "--trainer" in out


def test_convention_least_squares_cannot_be_fit_but_validates(make_config):
    config = make_config(network="least_squares")
    cli = lightning_main(["validate", "--config", str(config)])
    # Exact synthetic flow and depth: the classical solver recovers the motion, so the trajectory error
    # is at floating-point level, far below a learnt model's.
    assert float(cli.trainer.callback_metrics["val/ate_none"]) < 1e-3
    with pytest.raises(RuntimeError, match="no parameters to fit"):
        lightning_main(["fit", "--config", str(config), "--trainer.fast_dev_run=true"])


# -- real-data modules: sequence names and reader options from the command line ---------------------------

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


def test_documented_kitti_split_command_line_parses(tmp_path):
    # kitti.yaml documents the authors' split as this command line; YAML reads 00 and 02 as integers.
    config = EXAMPLES / "configs" / "kitti.yaml"
    assert '--data.train_sequences "[00, 02, 08, 09]"' in config.read_text()
    argv = ["--config", str(config), f"--data.root={tmp_path}", f"--trainer.default_root_dir={tmp_path}"]
    cli = lightning_main([*argv, "--data.train_sequences", "[00, 02, 08, 09]"], run=False)
    assert cli.datamodule.sequences["train"] == ["00", "02", "08", "09"]
    cli = lightning_main([*argv, "--data.val_sequences=[3, 10]", "--data.test_sequences=['09']"], run=False)
    assert cli.datamodule.sequences["val"] == ["03", "10"] and cli.datamodule.sequences["predict"] == ["09"]


def test_kitti_camera_and_depth_options_reach_the_reader(data_root, tmp_path):
    pytest.importorskip("cv2")
    argv = [
        "--config", str(EXAMPLES / "configs" / "kitti.yaml"),
        f"--data.root={data_root / 'real' / 'kitti_odom_01_000000-000050'}",
        "--data.train_sequences=[01]", "--data.val_sequences=[]", "--data.test_sequences=[]",
        "--data.camera=1", "--data.depth=stereo", "--data.stereo_kwargs={num_disparities: 64}",
        f"--trainer.default_root_dir={tmp_path}",
    ]  # fmt: skip
    cli = lightning_main(argv, run=False)
    dataset = cli.datamodule.dataset("train")
    assert dataset.sequences == ["01"] and dataset.camera == 1 and dataset.depth_mode("01") == "stereo"
    assert dataset.stereo_matcher((96, 320)).num_disparities == 64  # the default would be 32 at width 320
    image = dataset.image("01", 0)
    assert torch.equal(image[0], image[2])  # camera 1 is grayscale
    with pytest.raises(ValueError, match=r"data\.camera must be 0, 1 .* got 4"):
        lightning_main([*argv, "--data.camera=4"], run=False)
    with pytest.raises(ValueError, match=r"data\.dataset_kwargs sets \['camera'\].*use data\.camera instead"):
        lightning_main([*argv, "--data.dataset_kwargs={camera: 0}"], run=False)


def test_tum_options_reach_the_reader(data_root, make_config):
    pytest.importorskip("cv2")
    name = "rgbd_dataset_freiburg1_desk_9frames"
    data = {
        "root": str(data_root / "real" / "tum_rgbd"),
        "train_sequences": [name],
        "flow": None,
        "image_size": None,
    }
    config = make_config(data_class="movo.lightning.TumDataModule", data=data)
    argv = [
        "--config",
        str(config),
        "--data.camera=ros",
        "--data.max_difference=0.012",
        "--data.depth_scale=2500",
    ]
    cli = lightning_main(argv, run=False)
    with pytest.warns(UserWarning, match="have no depth frame within 0.012 s"):
        dataset = cli.datamodule.dataset("train")
    np.testing.assert_allclose(
        dataset.camera_matrix(name).numpy(), [[525, 0, 319.5], [0, 525, 239.5], [0, 0, 1]]
    )
    from movo.data import TumRgbd

    with pytest.warns(UserWarning, match="left out"):
        reference = TumRgbd(data_root / "real" / "tum_rgbd" / name, camera="ros", max_difference=0.012)
    assert dataset.num_frames(name) == reference.num_frames(name) == 1  # depth lags rgb by 9-15 ms
    depth = dataset.load_depth(name, 0)
    torch.testing.assert_close(depth, 2.0 * reference.load_depth(name, 0))  # 2500 units per metre
    assert float(depth.max()) > 0


def test_discoman_options_reach_the_reader(data_root, make_config):
    pytest.importorskip("cv2")
    import cv2

    root = data_root / "real" / "discoman_sample_000001"
    K = [[460.0, 0.0, 319.5], [0.0, 460.0, 179.5], [0.0, 0.0, 1.0]]
    data = {"root": str(root), "camera_matrix": K, "train_sequences": ["."], "image_size": None}
    config = make_config(data_class="movo.lightning.DiscomanDataModule", data=data)
    cli = lightning_main(
        ["--config", str(config), "--data.depth_scale=500", "--data.frame_step=5"], run=False
    )
    sample = cli.datamodule.dataset("train")[0]
    raw = cv2.imread(str(root / "000000_depth.png"), cv2.IMREAD_UNCHANGED)
    np.testing.assert_allclose(sample["depth"][0].numpy(), raw / 500.0, rtol=1e-6)
    cli = lightning_main(["--config", str(config), "--data.depth=null"], run=False)
    assert "depth" not in cli.datamodule.dataset("train")[0]


@pytest.mark.parametrize(
    ("module", "reader"),
    [("KittiDataModule", "KittiOdometry"), ("TumDataModule", "TumRgbd"), ("DiscomanDataModule", "Discoman")],
)
def test_every_reader_option_is_a_data_module_option(module, reader):
    import inspect

    import movo.data
    import movo.lightning

    # Set by the module from its own arguments: the root, the split lists, the flow source, VODataModule's.
    derived = {"root", "sequences", "split", "flow", "image_size", "stride", "step"}
    renamed = {"stereo": "stereo_kwargs"}  # an object: built from its arguments
    module_parameters = inspect.signature(getattr(movo.lightning, module)).parameters
    for name, parameter in inspect.signature(getattr(movo.data, reader)).parameters.items():
        if name in derived:
            continue
        assert renamed.get(name, name) in module_parameters, (
            f"{reader}({name}=...) is not an option of {module}"
        )
        if name not in renamed and parameter.default is not inspect.Parameter.empty:
            assert module_parameters[name].default == parameter.default, name
