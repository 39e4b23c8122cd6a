"""The training task: a ``LightningModule`` holding an input representation, a pose network and a loss.

The task owns what happens to one batch (representation -> network -> loss) and the optimiser; the data
module owns the data, the callbacks own whole-trajectory evaluation.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import torch
from lightning.pytorch import LightningModule
from lightning.pytorch.cli import LRSchedulerCallable, OptimizerCallable
from torch import nn

from movo.data import MissingGroundTruthError
from movo.geometry import pose_from_vector, pose_to_vector
from movo.geometry._checks import check_image_size
from movo.nn import (
    DEFAULT_INPUT_SIZE,
    NETWORKS,
    REPRESENTATIONS,
    LeastSquaresPose,
    PhotometricLoss,
    PoseLoss,
    build_network,
    build_representation,
)

__all__ = [
    "DOF_NAMES",
    "LEAST_SQUARES",
    "PHOTOMETRIC",
    "VisualOdometryTask",
    "adam_amsgrad",
    "reduce_on_plateau",
]

#: Names of the 6-DoF vector's entries (the order of docs/conventions.md), used in logged metric names.
DOF_NAMES: tuple[str, ...] = ("t_x", "t_y", "t_z", "r_x", "r_y", "r_z")
#: ``network`` name of the parameter-free least-squares pose (flow + depth -> pose by robust Gauss-Newton).
LEAST_SQUARES = "least_squares"
#: Batch keys that describe where a pair comes from rather than what it looks like.
_INDEX_KEYS = ("sequence", "frame")
#: ``loss`` of training without ground truth (``movo.nn.PhotometricLoss``).
PHOTOMETRIC = "photometric"
#: ``state_dict`` prefixes that ``init_checkpoint`` loads: the weights of representation and network.
_WEIGHT_PREFIXES = ("representation.", "network.")


def adam_amsgrad(params: Iterable[torch.nn.Parameter]) -> torch.optim.Optimizer:
    """The paper's optimiser: Adam with AMSGrad, learning rate 1e-3 (the task's default ``optimizer``)."""
    return torch.optim.Adam(params, lr=1e-3, amsgrad=True)


def reduce_on_plateau(optimizer: torch.optim.Optimizer) -> torch.optim.lr_scheduler.ReduceLROnPlateau:
    """The paper's schedule: halve the learning rate when the validation loss stalls for 10 epochs."""
    return torch.optim.lr_scheduler.ReduceLROnPlateau(optimizer, mode="min", factor=0.5, patience=10)


def _available_networks() -> list[str]:
    return sorted({*NETWORKS, LEAST_SQUARES})


def _available_representations() -> list[str]:
    return sorted(REPRESENTATIONS)


class VisualOdometryTask(LightningModule):
    """Learn the relative pose of frame pairs: input representation -> pose network -> per-DoF loss.

    **Convention:** the network predicts the 6-DoF vector (t_x, t_y, t_z, r_x, r_y, r_z) of ``T_rel``, the
    pose of camera t+stride in camera t (docs/conventions.md), and is trained against the batch's ``pose``
    (the supervised losses; a batch without ground truth raises an error saying so) or, with
    ``loss="photometric"``, without ground truth: the vector goes through ``movo.geometry.pose_from_vector``
    into :class:`movo.nn.PhotometricLoss` on the batch's images, depth and intrinsics, and ``<stage>/loss`` is
    that loss (trajectory metrics still come from the callbacks wherever the evaluation batches have
    ``T_rel``). ``init_checkpoint`` starts from the representation and network weights of a trained checkpoint
    (a local file, never a download). The optimiser and the LR scheduler are dependency-injected callables, so
    a YAML config can pick any ``torch.optim`` class; the defaults are the paper's (Adam with AMSGrad, lr
    1e-3; lr x 0.5 after 10 epochs without improvement of ``val/loss``). Logged names: ``train/loss``,
    ``val/loss``, ``test/loss`` and the unweighted per-DoF terms ``<stage>/loss_<dof>``; an auxiliary loss
    (LS-VO's flow reconstruction) is logged as ``<stage>/auxiliary_loss`` and added with
    ``auxiliary_loss_weight``.

    Args:
        network: registry name of the pose network (``movo.nn.build_network``): "gated", "plain", "lsvo",
            "3dflow", "rtn", or "least_squares" (the parameter-free classical reference; it cannot be fit).
        input: registry name of the input representation (``movo.nn.build_representation``): "flow",
            "flow_disparity", "motion_maps", "motion_maps_4", "rgbd", "flow_depth_flow".
        input_size: (H, W) of the network input; ``movo fit`` sets it from ``data.image_size``
            (``movo.lightning.cli.network_input_size``).
        in_channels: expected channels of the representation; ``None`` takes the representation's own
            ``out_channels``. Given and different, the task refuses to build (a config error).
        network_kwargs: extra keyword arguments of the network (e.g. ``{"batch_norm": true}``).
        input_kwargs: extra keyword arguments of the representation (e.g. ``{"normalize": true}``).
        loss: "mae" (the paper's KITTI loss), "huber" (DISCOMAN), "mse", or "photometric" (self-supervised,
            no ground truth needed: :class:`movo.nn.PhotometricLoss`).
        huber_delta: Huber threshold.
        rotation_weight: weight of each rotation term (50 in the paper).
        translation_weight: weight of each translation term (1 in the paper).
        auxiliary_loss_weight: weight of the network's auxiliary loss, when it returns one.
        optimizer: callable ``params -> Optimizer``.
        lr_scheduler: callable ``optimizer -> scheduler`` or ``None`` for a constant learning rate.
        monitor: metric a ``ReduceLROnPlateau`` scheduler watches.
        photometric_kwargs: keyword arguments of :class:`movo.nn.PhotometricLoss` (``alpha``,
            ``auto_mask``, ``depth_weight``, ...), with ``loss="photometric"``.
        init_checkpoint: path of a checkpoint (a Lightning ``.ckpt`` of this task, or a file holding its
            ``state_dict``), or the name of a shipped model (:mod:`movo.models`), whose
            ``representation.*`` and ``network.*`` weights initialise the task; the architectures must
            match.

    Example:
        >>> task = VisualOdometryTask(network="gated", input="motion_maps", input_size=(32, 64))
        >>> task.representation.out_channels
        7
    """

    def __init__(
        self,
        network: str = "gated",
        input: str = "motion_maps",
        input_size: tuple[int, int] = DEFAULT_INPUT_SIZE,
        in_channels: int | None = None,
        network_kwargs: dict[str, Any] | None = None,
        input_kwargs: dict[str, Any] | None = None,
        loss: str = "mae",
        huber_delta: float = 1.0,
        rotation_weight: float = 50.0,
        translation_weight: float = 1.0,
        auxiliary_loss_weight: float = 1.0,
        optimizer: OptimizerCallable = adam_amsgrad,
        lr_scheduler: LRSchedulerCallable | None = reduce_on_plateau,
        monitor: str = "val/loss",
        photometric_kwargs: dict[str, Any] | None = None,
        init_checkpoint: str | None = None,
    ) -> None:
        super().__init__()
        # The callables are code, not hyperparameters: the CLI's saved config records them.
        self.save_hyperparameters(ignore=["optimizer", "lr_scheduler"])
        self.optimizer_factory = optimizer
        self.scheduler_factory = lr_scheduler
        self.input_size = check_image_size(input_size, "model.input_size")
        self.representation, self.network = self._build(
            network, input, in_channels, dict(network_kwargs or {}), dict(input_kwargs or {})
        )
        if photometric_kwargs and loss != PHOTOMETRIC:
            raise ValueError(
                f"model.photometric_kwargs is given but model.loss is {loss!r}, not 'photometric'"
            )
        self.photometric = PhotometricLoss(**dict(photometric_kwargs or {})) if loss == PHOTOMETRIC else None
        self.criterion = PoseLoss(
            kind="mae" if loss == PHOTOMETRIC else loss,
            delta=huber_delta,
            rotation_weight=rotation_weight,
            translation_weight=translation_weight,
        )
        if init_checkpoint is not None:
            self.load_weights(init_checkpoint)

    # ------------------------------------------------------------------ construction
    def _build(
        self,
        network: str,
        input: str,
        in_channels: int | None,
        network_kwargs: dict[str, Any],
        input_kwargs: dict[str, Any],
    ) -> tuple[nn.Module, nn.Module]:
        if not isinstance(network, str) or network not in _available_networks():
            raise ValueError(
                f"model.network: unknown network {network!r}; available: {', '.join(_available_networks())}"
            )
        if network == LEAST_SQUARES:
            if in_channels is not None:
                raise ValueError("model.in_channels: the least_squares model takes no network input channels")
            # The solver reads the batch itself: the identity representation hands it over unchanged.
            return nn.Identity(), LeastSquaresPose(**network_kwargs)
        if not isinstance(input, str) or input not in _available_representations():
            raise ValueError(
                f"model.input: unknown input representation {input!r}; available: "
                f"{', '.join(_available_representations())}"
            )
        # The representation resizes batches of another size to the network's (intrinsics and flow too).
        input_kwargs.setdefault("input_size", self.input_size)
        representation = build_representation(input, **input_kwargs)
        channels = int(representation.out_channels)
        if in_channels is not None and in_channels != channels:
            raise ValueError(
                f"model.in_channels={in_channels} does not match the input representation {input!r}, "
                f"which produces {channels} channels (drop in_channels or set it to {channels})"
            )
        pose_network = build_network(
            network, in_channels=channels, input_size=self.input_size, **network_kwargs
        )
        return representation, pose_network

    def load_weights(self, path: str) -> None:
        """Copy the ``representation.*`` and ``network.*`` weights of the checkpoint ``path`` (a file, or
        the name of a shipped model, :func:`movo.models.model_names`) into the task.

        Raises:
            FileNotFoundError: ``path`` is not a file.
            ValueError: the file holds no such weights, or they do not fit this task's architecture.
        """
        from movo.models import model_names, resolve_checkpoint

        try:
            file = resolve_checkpoint(Path(path).expanduser())
        except FileNotFoundError:
            shipped = ", ".join(model_names()) or "none"
            raise FileNotFoundError(
                f"model.init_checkpoint: no checkpoint file {str(path)!r} (nor a shipped model: {shipped})"
            ) from None
        checkpoint = torch.load(file, map_location="cpu", weights_only=True)
        state = checkpoint.get("state_dict", checkpoint) if isinstance(checkpoint, Mapping) else None
        if not isinstance(state, Mapping):
            raise ValueError(f"model.init_checkpoint: {str(file)!r} holds no state_dict")
        weights = {k: v for k, v in state.items() if k.startswith(_WEIGHT_PREFIXES)}
        expected = {k for k in self.state_dict() if k.startswith(_WEIGHT_PREFIXES)}
        if not weights and expected:
            raise ValueError(f"model.init_checkpoint: {str(file)!r} has no representation / network weights")
        missing, unexpected = sorted(expected - set(weights)), sorted(set(weights) - expected)
        if missing or unexpected:
            raise ValueError(
                f"model.init_checkpoint: {str(file)!r} does not fit model.network={self.hparams.network!r}, "
                f"model.input={self.hparams.input!r}: missing {missing[:5]}, unexpected {unexpected[:5]}"
            )
        try:
            self.load_state_dict(weights, strict=False)
        except RuntimeError as error:
            raise ValueError(f"model.init_checkpoint: {str(file)!r}: {error}") from None

    @property
    def is_trainable(self) -> bool:
        """Whether the task has parameters to fit (``False`` for the least-squares reference)."""
        return any(p.requires_grad for p in self.parameters())

    # ------------------------------------------------------------------ forward
    def network_input(self, batch: Mapping[str, Any]) -> Any:
        """The representation of a batch: (B, C, H, W) (the batch itself for the least-squares solver)."""
        return self.representation(batch)

    def forward(self, batch: Mapping[str, Any]) -> torch.Tensor:
        """Relative poses of a batch as 6-DoF vectors, (B, 6)."""
        return self.network(self.network_input(batch))

    def _forward_train(self, batch: Mapping[str, Any]) -> tuple[torch.Tensor, torch.Tensor | None]:
        x = self.network_input(batch)
        if hasattr(self.network, "forward_train"):
            return self.network.forward_train(x)
        return self.network(x), None

    def _shared_step(self, batch: Mapping[str, Any], stage: str) -> tuple[torch.Tensor, torch.Tensor]:
        pose, auxiliary = self._forward_train(batch) if stage == "train" else (self(batch), None)
        batch_size = pose.shape[0]
        on_step, sync_dist = stage == "train", stage != "train"
        if self.photometric is not None:
            loss = self.photometric(batch, pose_from_vector(pose))
        else:
            target = _ground_truth(batch, stage).to(pose.dtype)
            loss = self.criterion(pose, target)
            with torch.no_grad():  # the per-DoF terms are logged, not trained on
                terms = self.criterion.terms(pose, target)
            self.log_dict(
                {f"{stage}/loss_{name}": term for name, term in zip(DOF_NAMES, terms, strict=True)},
                on_step=False,
                on_epoch=True,
                batch_size=batch_size,
                sync_dist=sync_dist,
            )
        if auxiliary is not None and stage == "train":
            self.log(
                f"{stage}/auxiliary_loss", auxiliary, on_step=on_step, on_epoch=True, batch_size=batch_size
            )
            loss = loss + self.hparams.auxiliary_loss_weight * auxiliary
        self.log(
            f"{stage}/loss",
            loss,
            on_step=on_step,
            on_epoch=True,
            prog_bar=True,
            batch_size=batch_size,
            sync_dist=sync_dist,
        )
        return loss, pose

    def training_step(self, batch: Mapping[str, Any], batch_idx: int) -> torch.Tensor:
        if not self.is_trainable:
            raise RuntimeError(
                f"model.network={self.hparams.network!r} has no parameters to fit; use 'movo validate', "
                "'movo test' or 'movo predict' with it"
            )
        loss, _ = self._shared_step(batch, "train")
        return loss

    def _evaluation_step(self, batch: Mapping[str, Any], stage: str) -> dict[str, Any]:
        loss, pose = self._shared_step(batch, stage)
        return {"loss": loss, **_prediction_record(batch, pose)}

    def validation_step(self, batch: Mapping[str, Any], batch_idx: int) -> dict[str, Any]:
        return self._evaluation_step(batch, "val")

    def test_step(self, batch: Mapping[str, Any], batch_idx: int) -> dict[str, Any]:
        return self._evaluation_step(batch, "test")

    def predict_step(
        self, batch: Mapping[str, Any], batch_idx: int, dataloader_idx: int = 0
    ) -> dict[str, Any]:
        """Relative poses with where they come from.

        Returns:
            A dict with ``sequence`` (list of B str), ``frame`` (B,) int64, ``pose`` (B, 6) predicted
            6-DoF vectors, ``T_rel`` (B, 4, 4) the predicted relative poses, and, when the batch has ground
            truth, ``T_rel_gt`` (B, 4, 4).
        """
        return _prediction_record(batch, self(batch))

    # ------------------------------------------------------------------ optimisation
    def configure_optimizers(self) -> Any:
        if not self.is_trainable:
            return None
        optimizer = self.optimizer_factory(self.parameters())
        if self.scheduler_factory is None:
            return optimizer
        scheduler = self.scheduler_factory(optimizer)
        # strict=False: a run without validation (limit_val_batches=0) keeps a constant learning rate
        # instead of failing on the missing monitor.
        config = {
            "scheduler": scheduler,
            "monitor": self.hparams.monitor,
            "interval": "epoch",
            "strict": False,
        }
        return {"optimizer": optimizer, "lr_scheduler": config}


def _prediction_record(batch: Mapping[str, Any], pose: torch.Tensor) -> dict[str, Any]:
    pose = pose.detach()
    record: dict[str, Any] = {
        "sequence": _as_list(batch.get("sequence"), pose.shape[0], default="0"),
        "frame": _frames(batch.get("frame"), pose.shape[0], pose.device),
        "pose": pose,
        "T_rel": pose_from_vector(pose),
    }
    if "T_rel" in batch:
        record["T_rel_gt"] = batch["T_rel"].detach().to(pose.dtype)
    if "timestamp" in batch:  # the time of frame t of each pair (float64 seconds), for TUM files
        record["timestamp"] = torch.as_tensor(batch["timestamp"]).detach().to(torch.float64).reshape(-1)
    return record


def _ground_truth(batch: Mapping[str, Any], stage: str) -> torch.Tensor:
    """The batch's ground-truth 6-DoF vectors (``pose``, or ``T_rel`` converted); an error without them."""
    if "pose" in batch:
        return batch["pose"]
    if "T_rel" in batch:
        return pose_to_vector(batch["T_rel"])
    raise MissingGroundTruthError(
        f"the {stage} batch has no ground truth ('pose' / 'T_rel' are missing; it has {sorted(batch)}): a "
        "supervised loss needs ground-truth poses; train on data without them with "
        "model.loss=photometric"
    )


def _as_list(value: Any, batch_size: int, default: str) -> list[str]:
    if value is None:
        return [default] * batch_size
    if isinstance(value, str):
        return [value] * batch_size
    return [str(v) for v in value]


def _frames(value: Any, batch_size: int, device: torch.device) -> torch.Tensor:
    if value is None:
        return torch.full((batch_size,), -1, dtype=torch.int64, device=device)
    return torch.as_tensor(value, dtype=torch.int64).reshape(-1).to(device)
