"""Callbacks: whole-trajectory metrics and plots during validation / test, prediction files, LR stop.

The callbacks collect the task's step outputs (from every process under DDP) and chain them per sequence
(:mod:`movo.lightning.predictions`), then hand the trajectories to :func:`movo.metrics.sequence_metrics`,
to :func:`movo.metrics.plots.top_view_figure` or to trajectory files (:func:`movo.metrics.write_trajectory`).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from lightning.pytorch import Callback, LightningModule, Trainer
from lightning.pytorch.callbacks import BasePredictionWriter
from lightning.pytorch.utilities import rank_zero_info, rank_zero_warn

from movo._atomic import write_text_atomic
from movo._json import json_safe
from movo.lightning.predictions import (
    PredictedTrajectory,
    chain_predictions,
    gather_records,
    records_from_output,
)
from movo.metrics.plots import save_figure, top_view_figure
from movo.metrics.sequence import sequence_metrics
from movo.metrics.trajectory import write_trajectory

__all__ = ["PredictionWriter", "StopOnLowLR", "TrajectoryMetrics", "TrajectoryPlots"]


class _TrajectoryCollector(Callback):
    """Collects the validation / test step outputs of one epoch and chains them per sequence."""

    def __init__(self, stages: Sequence[str] = ("val", "test")) -> None:
        unknown = [s for s in stages if s not in ("val", "test")]
        if unknown:
            raise ValueError(f"stages must be 'val' and/or 'test', got {list(stages)}")
        self.stages = tuple(stages)
        self._records: list[Any] = []

    def _collect(self, trainer: Trainer, outputs: Any) -> None:
        if trainer.sanity_checking or not isinstance(outputs, Mapping) or "T_rel" not in outputs:
            return
        self._records.extend(records_from_output(outputs))

    def on_validation_epoch_start(self, trainer: Trainer, pl_module: LightningModule) -> None:
        self._records = []

    def on_test_epoch_start(self, trainer: Trainer, pl_module: LightningModule) -> None:
        self._records = []

    def on_validation_batch_end(
        self, trainer, pl_module, outputs, batch, batch_idx, dataloader_idx=0
    ) -> None:
        if "val" in self.stages:
            self._collect(trainer, outputs)

    def on_test_batch_end(self, trainer, pl_module, outputs, batch, batch_idx, dataloader_idx=0) -> None:
        if "test" in self.stages:
            self._collect(trainer, outputs)

    def on_validation_epoch_end(self, trainer: Trainer, pl_module: LightningModule) -> None:
        if trainer.sanity_checking or "val" not in self.stages:
            return
        self._finish(trainer, pl_module, "val")

    def on_test_epoch_end(self, trainer: Trainer, pl_module: LightningModule) -> None:
        if "test" in self.stages:
            self._finish(trainer, pl_module, "test")

    def _finish(self, trainer: Trainer, pl_module: LightningModule, stage: str) -> None:
        records = gather_records(self._records, trainer)
        self._records = []
        if not records:
            return
        self.on_trajectories(trainer, pl_module, stage, chain_predictions(records))

    def on_trajectories(
        self,
        trainer: Trainer,
        pl_module: LightningModule,
        stage: str,
        trajectories: dict[str, PredictedTrajectory],
    ) -> None:
        raise NotImplementedError


class TrajectoryMetrics(_TrajectoryCollector):
    """Whole-trajectory metrics of every validation / test sequence, logged and kept in ``results``.

    **Convention:** predictions of the epoch are gathered from all processes and deduplicated by
    ``(sequence, frame)`` before chaining (:func:`chain_predictions`), so 2 DDP processes give the same
    numbers as 1; the sanity-check epoch is skipped. Per sequence ``<stage>/<sequence>/<metric>`` is logged,
    and the mean over sequences as ``<stage>/<metric>`` (NaN metrics, e.g. ``t_rel`` on indoor sequences
    shorter than 100 m, are not logged). Metrics: see :func:`movo.metrics.sequence_metrics`. With
    ``save_json`` the numbers also go to ``<log_dir>/trajectory_metrics/<stage>_epoch=<k>.json``.

    Args:
        stages: "val" and/or "test".
        rpe_delta: frame step of the RPE.
        log_per_sequence: also log one value per sequence.
        save_json: write the metrics of every epoch to a JSON file.

    Example:
        >>> callback = TrajectoryMetrics(rpe_delta=1)
    """

    def __init__(
        self,
        stages: Sequence[str] = ("val", "test"),
        rpe_delta: int = 1,
        log_per_sequence: bool = True,
        save_json: bool = True,
    ) -> None:
        super().__init__(stages)
        if not isinstance(rpe_delta, int) or rpe_delta < 1:
            raise ValueError(f"rpe_delta must be a positive integer, got {rpe_delta!r}")
        self.rpe_delta = rpe_delta
        self.log_per_sequence = log_per_sequence
        self.save_json = save_json
        #: ``{stage: {sequence: {metric: value}}}`` of the last epoch, plus ``"mean"`` per stage.
        self.results: dict[str, dict[str, dict[str, float]]] = {}

    def on_trajectories(self, trainer, pl_module, stage, trajectories) -> None:
        per_sequence: dict[str, dict[str, float]] = {}
        for sequence, trajectory in trajectories.items():
            if trajectory.gt is None:
                continue
            per_sequence[sequence] = sequence_metrics(trajectory.gt, trajectory.pred, self.rpe_delta)
        if not per_sequence:
            return
        names = sorted({name for values in per_sequence.values() for name in values})
        mean = {}
        for name in names:
            finite = [v[name] for v in per_sequence.values() if name in v and math.isfinite(v[name])]
            mean[name] = float(np.mean(finite)) if finite else math.nan
        self.results[stage] = {**per_sequence, "mean": mean}
        logged = {f"{stage}/{name}": value for name, value in mean.items() if math.isfinite(value)}
        if self.log_per_sequence and len(per_sequence) > 1:
            for sequence, values in per_sequence.items():
                logged.update({f"{stage}/{sequence}/{n}": v for n, v in values.items() if math.isfinite(v)})
        # Every process computed the same numbers from the same gathered predictions.
        for name, value in logged.items():
            pl_module.log(name, value, on_step=False, on_epoch=True, sync_dist=False, rank_zero_only=False)
        folder = _output_dir(trainer, "trajectory_metrics") if self.save_json else None
        if folder is not None and trainer.is_global_zero:
            path = folder / f"{stage}_epoch={trainer.current_epoch}.json"
            write_text_atomic(path, json.dumps(json_safe(self.results[stage]), indent=2, sort_keys=True))
        summary = ", ".join(f"{k}={v:.4g}" for k, v in mean.items() if math.isfinite(v))
        rank_zero_info(f"{stage} trajectories ({len(per_sequence)} sequences): {summary}")


class TrajectoryPlots(_TrajectoryCollector):
    """Top-view plots (x-z plane) of predicted and ground-truth trajectories per sequence, as PNG files.

    **Convention:** the camera frame is x right, y down, z forward, so the ground plane of driving and of a
    home robot is x-z: the plot shows x (m) against z (m) of the camera centres, both trajectories
    starting at the origin. Files go to ``<log_dir>/trajectory_plots/<stage>_epoch=<k>_<sequence>.png``
    (written atomically) and, for a TensorBoard logger, to the logger as figures.

    Args:
        stages: "val" and/or "test".
        every_n_epochs: plot every n-th validation epoch (test always).
        max_sequences: plot at most this many sequences per epoch.
    """

    def __init__(
        self, stages: Sequence[str] = ("val", "test"), every_n_epochs: int = 1, max_sequences: int = 4
    ):
        super().__init__(stages)
        if not isinstance(every_n_epochs, int) or every_n_epochs < 1:
            raise ValueError(f"every_n_epochs must be a positive integer, got {every_n_epochs!r}")
        self.every_n_epochs = every_n_epochs
        self.max_sequences = max_sequences
        #: paths written in the last epoch.
        self.paths: list[Path] = []

    def on_trajectories(self, trainer, pl_module, stage, trajectories) -> None:
        self.paths = []
        if stage == "val" and trainer.current_epoch % self.every_n_epochs != 0:
            return
        folder = _output_dir(trainer, "trajectory_plots")
        if not trainer.is_global_zero:
            return
        for sequence in list(trajectories)[: self.max_sequences]:
            trajectory = trajectories[sequence]
            figure = top_view_figure(
                None if trajectory.gt is None else trajectory.gt[:, :3, 3],
                {"prediction": trajectory.pred[:, :3, 3]},
                title=f"{stage} {sequence} epoch {trainer.current_epoch}",
            )
            path = folder / f"{stage}_epoch={trainer.current_epoch}_{_safe_name(sequence)}.png"
            save_figure(figure, path)
            self.paths.append(path)
            experiment = getattr(trainer.logger, "experiment", None)
            if hasattr(experiment, "add_figure"):
                experiment.add_figure(
                    f"{stage}/trajectory/{sequence}", figure, global_step=trainer.global_step
                )


class PredictionWriter(BasePredictionWriter):
    """Write the predicted trajectory of every ``movo predict`` sequence as a KITTI or TUM file.

    **Convention:** one file per sequence, ``<output_dir>/<sequence>.txt``, poses ``T_w_c`` chained from
    the predicted relative poses starting at the identity (:func:`chain_predictions`), written by
    :func:`movo.metrics.write_trajectory` (which ``movo eval`` reads back). With ground truth in the
    batches, ``<output_dir>/ground_truth/<sequence>.txt`` is written too, on the same frames, so
    ``movo eval --gt <output_dir>/ground_truth --pred <output_dir>`` compares them directly. KITTI files
    have the usual 12 columns, one row per chained pose: with ``stride`` s, row k is frame
    ``first + k * s``. TUM files carry the times of the rows' frames: the batches' ``timestamp`` (time of
    frame t of each pair) and, for the last row (frame t + s of the last pair), the dataset's
    ``timestamps(sequence)``; without the dataset's times the last row's time is extrapolated by the
    previous step, with a warning. Without times in the batches, the rows' times are the dataset's
    ``timestamps(sequence)`` of their frames, or, where the dataset has none either, the frame index times
    ``frame_period``, with a warning. Predictions of all DDP processes are gathered; rank 0 writes.

    Args:
        output_dir: folder of the files (default ``<log_dir>/predictions``).
        format: "kitti" or "tum".
        frame_period: seconds between frames, for TUM files of data without times.
        write_ground_truth: also write the chained ground truth when the batches have it.
    """

    def __init__(
        self,
        output_dir: str | None = None,
        format: str = "kitti",
        frame_period: float = 0.1,
        write_ground_truth: bool = True,
    ) -> None:
        super().__init__(write_interval="epoch")
        if format not in ("kitti", "tum"):
            raise ValueError(f"format must be 'kitti' or 'tum', got {format!r}")
        self.output_dir = output_dir
        self.format = format
        self.frame_period = float(frame_period)
        self.write_ground_truth = write_ground_truth
        #: files written by the last ``predict`` run.
        self.paths: list[Path] = []

    def write_on_epoch_end(self, trainer, pl_module, predictions, batch_indices) -> None:
        outputs = _flatten_predictions(predictions)
        records = [r for output in outputs for r in records_from_output(output)]
        records = gather_records(records, trainer)
        self.paths = []
        folder = Path(self.output_dir) if self.output_dir else _output_dir(trainer, "predictions")
        if not trainer.is_global_zero or not records:
            return
        folder.mkdir(parents=True, exist_ok=True)
        for sequence, trajectory in chain_predictions(records).items():
            options: dict[str, Any] = {"format": self.format}
            if self.format == "tum":
                options["timestamps"] = self.row_times(trajectory, _dataset_timestamps(trainer, sequence))
            path = folder / f"{_safe_name(sequence)}.txt"
            write_trajectory(path, trajectory.pred, **options)
            self.paths.append(path)
            if self.write_ground_truth and trajectory.gt is not None:
                gt_path = folder / "ground_truth" / f"{_safe_name(sequence)}.txt"
                gt_path.parent.mkdir(parents=True, exist_ok=True)
                write_trajectory(gt_path, trajectory.gt, **options)
        rank_zero_info(f"predicted trajectories written to {folder}")

    def row_times(
        self, trajectory: PredictedTrajectory, dataset_times: np.ndarray | None = None
    ) -> np.ndarray:
        """The (N + 1,) times (s) of a trajectory's rows for its TUM file (see the class's convention).

        Args:
            trajectory: the chained trajectory, with the batches' times or without.
            dataset_times: the dataset's per-frame times of the sequence (indexed by frame), if known.
        """
        frames = trajectory.frames
        known = dataset_times is not None and 0 <= frames.min() and frames.max() < len(dataset_times)
        if trajectory.timestamps is None and known:
            return np.asarray(dataset_times, dtype=np.float64)[frames]
        if trajectory.timestamps is None:
            rank_zero_warn(
                f"sequence {trajectory.sequence!r}: the batches carry no 'timestamp'; the TUM file's times "
                f"are frame x frame_period ({self.frame_period:g} s)"
            )
            return frames.astype(np.float64) * self.frame_period
        times = trajectory.timestamps.copy()
        last = int(frames[-1])
        if dataset_times is not None and 0 <= last < len(dataset_times):
            times[-1] = float(dataset_times[last])
        elif len(times) >= 3:
            times[-1] = times[-2] + (times[-2] - times[-3])
            rank_zero_warn(
                f"sequence {trajectory.sequence!r}: the dataset gives no time for frame {last}, the last row "
                "of the TUM file; its time is extrapolated from the previous step"
            )
        else:
            times[-1] = times[-2] + (frames[-1] - frames[-2]) * self.frame_period
            rank_zero_warn(
                f"sequence {trajectory.sequence!r}: the dataset gives no time for frame {last}, the last row "
                f"of the TUM file; its time is the previous row's + frame_period ({self.frame_period:g} s)"
            )
        return times


class StopOnLowLR(Callback):
    """Stop training once every learning rate has fallen below ``min_lr`` (the paper's stop at 1e-5).

    **Convention:** checked at the end of each training epoch, on the learning rates the epoch trained with
    (Lightning steps epoch-level schedulers right after this hook, so a rate lowered at the end of epoch k
    stops training at the end of epoch k + 1).

    Args:
        min_lr: the threshold.

    Example:
        >>> StopOnLowLR(min_lr=1e-5).min_lr
        1e-05
    """

    def __init__(self, min_lr: float = 1e-5) -> None:
        if not isinstance(min_lr, int | float) or not min_lr >= 0:
            raise ValueError(f"min_lr must be a non-negative number, got {min_lr!r}")
        self.min_lr = float(min_lr)

    def learning_rates(self, trainer: Trainer) -> list[float]:
        return [float(group["lr"]) for optimizer in trainer.optimizers for group in optimizer.param_groups]

    def on_train_epoch_end(self, trainer: Trainer, pl_module: LightningModule) -> None:
        rates = self.learning_rates(trainer)
        if rates and max(rates) < self.min_lr:
            trainer.should_stop = True
            rank_zero_info(f"StopOnLowLR: learning rate {max(rates):.3g} < {self.min_lr:.3g}, stopping")


def _flatten_predictions(predictions: Any) -> list[Mapping[str, Any]]:
    if isinstance(predictions, Mapping):
        return [predictions]
    outputs: list[Mapping[str, Any]] = []
    for item in predictions or []:
        outputs.extend(_flatten_predictions(item))
    return outputs


def _dataset_timestamps(trainer: Trainer, sequence: str) -> np.ndarray | None:
    """The predict dataset's per-frame times of ``sequence`` (``FramePairDataset.timestamps``), if any."""
    loaders = getattr(trainer, "predict_dataloaders", None)
    loaders = loaders if isinstance(loaders, Sequence) else [loaders]
    for loader in loaders:
        dataset = getattr(loader, "dataset", None)
        timestamps = getattr(dataset, "timestamps", None)  # InMemoryDataset forwards attributes
        if not callable(timestamps):
            continue
        try:
            times = timestamps(sequence)
        except (KeyError, ValueError):
            continue
        if times is not None:
            return np.asarray(times, dtype=np.float64)
    return None


def _output_dir(trainer: Trainer, name: str) -> Path:
    """``<log_dir>/<name>``, created on rank 0. Call it on every rank: ``trainer.log_dir`` broadcasts."""
    root = trainer.log_dir or trainer.default_root_dir
    folder = Path(root) / name
    if trainer.is_global_zero:
        folder.mkdir(parents=True, exist_ok=True)
    return folder


def _safe_name(sequence: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in str(sequence)) or "sequence"
