"""VisualOdometryTask: it overfits a tiny batch, trains a flow module placed before the motion maps, and
predicts relative poses with their sequence and frame."""

from __future__ import annotations

import warnings

import lightning.pytorch as pl
import pytest
import torch
from torch import nn

from movo.geometry import pose_from_vector
from movo.lightning import SyntheticDataModule, VisualOdometryTask
from movo.nn import LeastSquaresPose, PoseLoss

TINY = (32, 64)  # the CLI tests' size: the paper's network reduces it 16x to 2 x 4


def _datamodule(**kwargs) -> SyntheticDataModule:
    defaults = dict(
        image_size=TINY, train_sequences=1, val_sequences=1, test_sequences=1, sequence_length=5, batch_size=4
    )
    return SyntheticDataModule(**{**defaults, **kwargs})


def _batch(dm: SyntheticDataModule, split: str = "train") -> dict:
    dm.setup(None)
    return next(iter(dm.train_dataloader() if split == "train" else dm.val_dataloader()))


def test_convention_synthetic_splits_render_their_own_scenes():
    dm = _datamodule()
    dm.setup(None)
    image = {split: dm.dataset(split)[0]["image"] for split in ("train", "val", "test", "predict")}
    for a, b in (("train", "val"), ("train", "test"), ("val", "test")):
        assert not torch.equal(image[a], image[b]), (a, b)
    assert torch.equal(image["predict"], image["test"])  # predict runs on the test split


def test_convention_training_order_is_a_new_permutation_every_epoch():
    from movo.lightning.datamodule import EpochShuffleSampler

    sampler = EpochShuffleSampler(50, seed=3)
    orders = []
    for epoch in (0, 1, 0):
        sampler.set_epoch(epoch)
        orders.append(list(sampler))
    assert sorted(orders[0]) == list(range(50)) and orders[0] != list(range(50))
    assert orders[1] != orders[0] and orders[2] == orders[0]  # depends on (seed, epoch) only
    assert list(EpochShuffleSampler(50, seed=4)) != orders[0]


def test_overfits_a_tiny_batch():
    torch.manual_seed(0)
    batch = _batch(_datamodule())
    task = VisualOdometryTask(network="gated", input="motion_maps", input_size=TINY)
    optimizer = torch.optim.Adam(task.parameters(), lr=1e-3, amsgrad=True)
    losses = []
    for _ in range(150):
        optimizer.zero_grad()
        loss = task.criterion(task(batch), batch["pose"])
        loss.backward()
        optimizer.step()
        losses.append(loss.item())
    assert losses[-1] < losses[0] / 10, (losses[0], losses[-1])


class TinyFlowNet(nn.Module):
    """A differentiable 'flow network': images of both frames -> flow (B, 2, H, W), plus a learnt offset."""

    def __init__(self) -> None:
        super().__init__()
        self.conv = nn.Conv2d(6, 2, 3, padding=1)

    def forward(self, image: torch.Tensor, image_next: torch.Tensor) -> torch.Tensor:
        return self.conv(torch.cat([image, image_next], dim=1))


@pytest.mark.parametrize("input", ["motion_maps", "motion_maps_4"])
def test_convention_gradients_reach_a_flow_module_before_the_motion_maps(input):
    batch = _batch(_datamodule())
    task = VisualOdometryTask(network="gated", input=input, input_size=TINY)
    flow_net = TinyFlowNet()
    estimated = {**batch, "flow": flow_net(batch["image"], batch["image_next"])}
    loss = task.criterion(task(estimated), batch["pose"])
    loss.backward()
    gradient = flow_net.conv.weight.grad
    assert gradient is not None and torch.isfinite(gradient).all() and gradient.abs().sum() > 0


def test_predict_step_returns_poses_with_sequence_and_frame():
    dm = _datamodule(eval_batch_size=3)
    task = VisualOdometryTask(network="gated", input="flow", input_size=TINY)
    trainer = pl.Trainer(
        accelerator="cpu", logger=False, enable_progress_bar=False, enable_model_summary=False, callbacks=[]
    )
    predictions = trainer.predict(task, datamodule=dm)
    dataset = dm.dataset("predict")
    frames = torch.cat([p["frame"] for p in predictions])
    sequences = [s for p in predictions for s in p["sequence"]]
    assert len(frames) == len(dataset)
    expected = [(dataset[i]["sequence"], dataset[i]["frame"]) for i in range(len(dataset))]
    assert list(zip(sequences, frames.tolist(), strict=True)) == expected
    for p in predictions:
        assert p["pose"].shape == (len(p["sequence"]), 6)
        torch.testing.assert_close(p["T_rel"], pose_from_vector(p["pose"]))
        assert p["T_rel_gt"].shape == (len(p["sequence"]), 4, 4)
    with torch.no_grad():
        first = dataset[0]
        direct = task({k: (v[None] if torch.is_tensor(v) else [v]) for k, v in first.items()})
    torch.testing.assert_close(predictions[0]["pose"][0], direct[0])


@pytest.mark.parametrize("loss", ["mae", "photometric"])
def test_lsvo_auxiliary_loss_is_added_with_its_weight(loss):
    batch = _batch(_datamodule())
    torch.manual_seed(0)
    task = VisualOdometryTask(
        network="lsvo", input="flow", input_size=TINY, loss=loss, auxiliary_loss_weight=2.0
    )
    pose, auxiliary = task.network.forward_train(task.network_input(batch))
    if loss == "photometric":
        base = task.photometric(batch, pose_from_vector(pose))
    else:
        base = task.criterion(pose, batch["pose"])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # self.log outside a Trainer is a no-op with a warning
        total = task.training_step(batch, 0)
    assert auxiliary.item() > 0
    torch.testing.assert_close(total, base + 2.0 * auxiliary)
    # d total / d theta = d base / d theta + 2 d auxiliary / d theta for every parameter; the decoder only
    # serves the reconstruction, so without the auxiliary term its gradient would be zero.
    params = [p for p in task.parameters() if p.requires_grad]

    def gradients(value: torch.Tensor) -> list[torch.Tensor]:
        return torch.autograd.grad(
            value, params, retain_graph=True, allow_unused=True, materialize_grads=True
        )

    expected = [b + 2.0 * a for b, a in zip(gradients(base), gradients(auxiliary), strict=True)]
    actual = gradients(total)
    assert sum(float(a.abs().sum()) for a in gradients(auxiliary)) > 0
    for got, want in zip(actual, expected, strict=True):
        torch.testing.assert_close(got, want)


def test_lsvo_auxiliary_loss_is_logged_and_added():
    dm = _datamodule()
    task = VisualOdometryTask(network="lsvo", input="flow", input_size=TINY, auxiliary_loss_weight=2.0)
    trainer = pl.Trainer(
        accelerator="cpu",
        logger=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        max_steps=1,
        limit_val_batches=0,
        enable_checkpointing=False,
        callbacks=[],
    )
    trainer.fit(task, datamodule=dm)
    metrics = trainer.callback_metrics
    assert metrics["train/auxiliary_loss"] > 0


def test_convention_bad_loss_and_size_are_named():
    with pytest.raises(ValueError, match="kind"):
        VisualOdometryTask(network="gated", input="flow", input_size=TINY, loss="l7")
    with pytest.raises(ValueError, match=r"model\.input_size"):
        VisualOdometryTask(network="gated", input="flow", input_size=(32,))


def test_logged_loss_is_the_pose_loss():
    dm = _datamodule()
    task = VisualOdometryTask(network="plain", input="flow", input_size=TINY, loss="huber", huber_delta=0.5)
    trainer = pl.Trainer(
        accelerator="cpu", logger=False, enable_progress_bar=False, enable_model_summary=False, callbacks=[]
    )
    trainer.validate(task, datamodule=dm, verbose=False)
    batch = _batch(dm, "val")
    with torch.no_grad():
        expected = task.criterion(task(batch), batch["pose"])
    assert len(dm.dataset("val")) <= dm.eval_batch_size  # one batch: the epoch mean is that batch's loss
    torch.testing.assert_close(trainer.callback_metrics["val/loss"], expected)


@pytest.mark.parametrize("loss", ["mae", "huber", "mse"])
def test_step_loss_is_pose_loss_and_logs_its_terms(loss):
    dm = _datamodule()
    batch = _batch(dm)
    weights = dict(rotation_weight=20.0, translation_weight=3.0)
    task = VisualOdometryTask(
        network="gated", input="flow", input_size=TINY, loss=loss, huber_delta=0.05, **weights
    ).eval()
    logged = {}
    task.log = lambda name, value, **kwargs: logged.__setitem__(name, value)
    task.log_dict = lambda values, **kwargs: logged.update(values)
    with torch.no_grad():
        pose = task(batch)
        step_loss, _ = task._shared_step(batch, "val")
    error = pose - batch["pose"].to(pose.dtype)
    by_hand = {
        "mae": error.abs(),
        "mse": error.square(),
        "huber": torch.where(error.abs() <= 0.05, 0.5 * error.square(), 0.05 * (error.abs() - 0.025)),
    }[loss].mean(dim=0)
    expected = 3.0 * by_hand[:3].sum() + 20.0 * by_hand[3:].sum()
    torch.testing.assert_close(step_loss, expected)
    torch.testing.assert_close(step_loss, PoseLoss(loss, delta=0.05, **weights)(pose, batch["pose"]))
    torch.testing.assert_close(logged["val/loss"], expected)
    for k, name in enumerate(("t_x", "t_y", "t_z", "r_x", "r_y", "r_z")):
        torch.testing.assert_close(logged[f"val/loss_{name}"], by_hand[k])


def test_least_squares_task_is_the_solver_and_validates_and_tests():
    dm = _datamodule()
    dm.setup(None)
    task = VisualOdometryTask(network="least_squares")
    assert not task.is_trainable and isinstance(task.network, LeastSquaresPose)
    trainer = pl.Trainer(
        accelerator="cpu", logger=False, enable_progress_bar=False, enable_model_summary=False, callbacks=[]
    )
    for run, stage, loader in (
        (trainer.validate, "val", dm.val_dataloader),
        (trainer.test, "test", dm.test_dataloader),
    ):
        batch = next(iter(loader()))
        assert len(dm.dataset(stage)) <= dm.eval_batch_size  # one batch: the epoch mean is its loss
        with torch.no_grad():
            solved = LeastSquaresPose()(batch)
            torch.testing.assert_close(task(batch), solved)
            expected = PoseLoss("mae")(solved, batch["pose"])
        # exact synthetic flow and depth: the solver recovers the motion, far below a learnt model's loss
        assert float(expected) < 1e-3
        (metrics,) = run(task, datamodule=dm, verbose=False)
        assert metrics[f"{stage}/loss"] == pytest.approx(float(expected), abs=1e-6)
    predictions = trainer.predict(task, datamodule=dm)
    torch.testing.assert_close(predictions[0]["T_rel"], pose_from_vector(predictions[0]["pose"]))


def test_convention_target_from_T_rel_when_the_batch_has_no_pose_vector():
    batch = _batch(_datamodule(), "val")
    task = VisualOdometryTask(network="plain", input="flow", input_size=TINY).eval()
    with torch.no_grad(), warnings.catch_warnings():
        warnings.simplefilter("ignore")  # self.log outside a Trainer is a no-op with a warning
        with_pose = task.validation_step(batch, 0)["loss"]
        from_T_rel = task.validation_step({k: v for k, v in batch.items() if k != "pose"}, 0)["loss"]
    torch.testing.assert_close(from_T_rel, with_pose)


# ---------------------------------------------------------------- training without ground truth


class _WithoutGroundTruth(torch.utils.data.Dataset):
    """A dataset's samples without ``T_rel`` and ``pose`` (an unlabeled sequence)."""

    def __init__(self, dataset) -> None:
        self.dataset = dataset

    def __len__(self) -> int:
        return len(self.dataset)

    def __getitem__(self, index: int) -> dict:
        return {k: v for k, v in self.dataset[index].items() if k not in ("T_rel", "pose")}


class UnlabeledSyntheticDataModule(SyntheticDataModule):
    """Synthetic scenes whose splits listed in ``unlabeled`` carry no ground truth (CLI tests)."""

    def __init__(self, unlabeled: tuple[str, ...] = ("train", "val"), **kwargs) -> None:
        super().__init__(**kwargs)
        self.unlabeled = tuple(unlabeled)

    def build_dataset(self, split: str):
        dataset = super().build_dataset(split)
        return _WithoutGroundTruth(dataset) if dataset is not None and split in self.unlabeled else dataset


def test_supervised_loss_on_a_batch_without_ground_truth_says_it_is_missing():
    dm = UnlabeledSyntheticDataModule(image_size=TINY, train_sequences=1, sequence_length=3, batch_size=2)
    dm.setup("fit")
    batch = next(iter(dm.train_dataloader()))
    task = VisualOdometryTask(network="gated", input="flow", input_size=TINY)
    with pytest.raises(ValueError, match="ground truth"):
        task.training_step(batch, 0)


def test_photometric_task_loss_is_the_photometric_loss_of_the_predicted_pose():
    from movo.nn import PhotometricLoss

    dm = _datamodule()
    task = VisualOdometryTask(
        network="gated", input="flow", input_size=TINY, loss="photometric", photometric_kwargs={"alpha": 0.5}
    )
    batch = {k: v for k, v in _batch(dm).items() if k not in ("T_rel", "pose")}
    task.eval()
    with torch.no_grad():
        expected = PhotometricLoss(alpha=0.5)(batch, pose_from_vector(task(batch)))
        loss, _ = task._shared_step(batch, "val")
    torch.testing.assert_close(loss, expected)
    with pytest.raises(ValueError, match="photometric_kwargs"):
        VisualOdometryTask(network="gated", input="flow", input_size=TINY, photometric_kwargs={"alpha": 0.5})


def _mean_photometric_loss(task, dataset) -> float:
    from movo.nn import PhotometricLoss

    loader = torch.utils.data.DataLoader(dataset, batch_size=len(dataset))
    batch = next(iter(loader))
    task.eval()
    with torch.no_grad():
        return PhotometricLoss(auto_mask=False)(batch, pose_from_vector(task(batch))).item()


def test_cli_fit_on_unlabeled_data_lowers_the_photometric_loss(tmp_path):
    from movo.lightning.cli import lightning_main

    from .conftest import tiny_config

    config = tiny_config(
        tmp_path,
        network="gated",
        input="flow",
        model={"loss": "photometric", "photometric_kwargs": {"auto_mask": False}},
        data={"sequence_length": 9, "unlabeled": ["train", "val"]},
        trainer={"max_epochs": 8, "enable_checkpointing": False},
        data_class="tests.lightning.test_task.UnlabeledSyntheticDataModule",
    )
    cli = lightning_main(["--config", str(config)], run=False)
    cli.datamodule.setup("fit")
    dataset = cli.datamodule.dataset("train")
    assert "T_rel" not in dataset[0] and "pose" not in dataset[0]
    before = _mean_photometric_loss(cli.model, dataset)
    cli = lightning_main(["fit", "--config", str(config)])
    assert cli.trainer.state.finished
    after = _mean_photometric_loss(cli.model, dataset)
    assert after < 0.8 * before, (before, after)
    # validation without ground truth: the loss is logged, the trajectory metrics are skipped
    assert "val/loss" in cli.trainer.callback_metrics and "val/rpe_t" not in cli.trainer.callback_metrics


def test_photometric_fit_reports_trajectory_metrics_where_validation_has_ground_truth():
    from movo.lightning import TrajectoryMetrics

    dm = UnlabeledSyntheticDataModule(
        unlabeled=("train",),
        image_size=TINY,
        train_sequences=1,
        val_sequences=1,
        sequence_length=4,
        batch_size=2,
    )
    task = VisualOdometryTask(network="gated", input="flow", input_size=TINY, loss="photometric")
    metrics = TrajectoryMetrics(stages=("val",), save_json=False)
    trainer = pl.Trainer(
        accelerator="cpu", logger=False, enable_progress_bar=False, enable_model_summary=False,
        enable_checkpointing=False, callbacks=[metrics], max_epochs=1, num_sanity_val_steps=0,
    )  # fmt: skip
    trainer.fit(task, datamodule=dm)
    assert torch.isfinite(trainer.callback_metrics["val/rpe_t"]) and "val" in metrics.results


def test_init_checkpoint_copies_representation_and_network_weights(tmp_path):
    source = VisualOdometryTask(network="gated", input="flow", input_size=TINY)
    trainer = pl.Trainer(accelerator="cpu", logger=False, enable_progress_bar=False, max_steps=0)
    trainer.strategy.connect(source)
    path = tmp_path / "trained.ckpt"
    trainer.save_checkpoint(path)
    task = VisualOdometryTask(
        network="gated", input="flow", input_size=TINY, loss="photometric", init_checkpoint=str(path)
    )
    fresh = VisualOdometryTask(network="gated", input="flow", input_size=TINY)
    expected = source.state_dict()
    assert any(
        not torch.equal(v, fresh.state_dict()[k]) for k, v in expected.items() if v.is_floating_point()
    )
    for key, value in task.state_dict().items():
        torch.testing.assert_close(value, expected[key], rtol=0, atol=0)
    with pytest.raises(FileNotFoundError, match=r"init_checkpoint.*nowhere\.ckpt"):
        VisualOdometryTask(
            network="gated", input="flow", input_size=TINY, init_checkpoint=str(tmp_path / "nowhere.ckpt")
        )
    with pytest.raises(ValueError, match="does not fit"):
        VisualOdometryTask(network="plain", input="motion_maps", input_size=TINY, init_checkpoint=str(path))
