"""Resumable runs of an experiment table: one folder per (configuration, seed), never redone once finished.

Layout of a table's output folder ``<out>``::

    table.yaml                         the table as run (profile and overrides applied)
    data/                              the prepared benchmark (movo.experiments.data), shared by all runs
    <configuration>/seed<k>/
        config.yaml                    the run's settings (compared on every restart)
        checkpoints/last.ckpt, best.ckpt
        logs/version_<k>/metrics.csv   Lightning's CSV log of each invocation (losses, learning rate)
        logs/version_<k>/trajectory_metrics/test_*.json, logs/version_<k>/trajectory_plots/test_*.png
        trajectories/<seq>.txt, trajectories/ground_truth/<seq>.txt   KITTI-format T_w_c
        metrics.json                   test metrics per sequence and mean, success rate, compute
        done.json                      written last, atomically: the run is finished

A run with ``done.json`` is skipped. A run without it restarts training from ``checkpoints/last.ckpt``
(Lightning's ``ckpt_path``), so a killed run loses at most the epoch (or ``checkpoint_every_n_steps``) it
was in.
"""

from __future__ import annotations

import functools
import json
import math
import os
import platform
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import lightning.pytorch as pl
import numpy as np
import torch
import yaml
from lightning.pytorch import Callback
from lightning.pytorch.callbacks import ModelCheckpoint
from lightning.pytorch.loggers import CSVLogger

from movo._atomic import write_text_atomic
from movo._json import json_safe
from movo.experiments.data import PackedDataset, prepare_benchmark, write_json_atomic
from movo.experiments.spec import RunSpec, TableSpec
from movo.lightning.callbacks import PredictionWriter, StopOnLowLR, TrajectoryMetrics, TrajectoryPlots
from movo.lightning.datamodule import VODataModule
from movo.lightning.task import VisualOdometryTask
from movo.lightning.trainer import build_trainer
from movo.metrics.trajectory import read_trajectory

__all__ = [
    "ExperimentDataModule",
    "RunResult",
    "build_task",
    "path_length",
    "run_single",
    "run_table",
    "run_status",
]


class ExperimentDataModule(VODataModule):
    """The prepared splits of a benchmark (:class:`~movo.experiments.data.PackedDataset`).

    Args:
        folder: the prepared data folder.
        **kwargs: :class:`movo.lightning.VODataModule`'s arguments (batch_size, seed, ...).
    """

    def __init__(self, folder: str | os.PathLike, **kwargs: Any) -> None:
        kwargs.setdefault("image_size", None)
        super().__init__(**kwargs)
        self.folder = Path(folder)

    def build_dataset(self, split: str):
        return PackedDataset(self.folder, "test" if split == "predict" else split)


def build_task(run: RunSpec):
    """The :class:`movo.lightning.VisualOdometryTask` of a run (network, representation, loss, optimiser).

    Raises:
        ValueError: the configuration cannot be built (the message names the configuration).
    """
    c, protocol, training = run.configuration, run.table.protocol, run.table.training
    kwargs: dict[str, Any] = {
        "network": c.network,
        "input_size": tuple(run.table.benchmark["image_size"]),
        "network_kwargs": dict(c.network_kwargs),
        "loss": protocol["loss"],
        "huber_delta": protocol["huber_delta"],
        "rotation_weight": protocol["rotation_weight"],
        "translation_weight": protocol["translation_weight"],
        "optimizer": functools.partial(torch.optim.Adam, lr=training["lr"], amsgrad=True),
        "lr_scheduler": functools.partial(
            torch.optim.lr_scheduler.ReduceLROnPlateau,
            mode="min",
            factor=training["lr_factor"],
            patience=training["lr_patience"],
        ),
    }
    if c.trainable:
        kwargs["input"] = c.input
        kwargs["input_kwargs"] = dict(c.input_kwargs)
    try:
        return VisualOdometryTask(**kwargs)
    except (ValueError, TypeError, KeyError) as error:
        raise ValueError(f"table {run.table.name!r}, configuration {c.name!r}: {error}") from error


def path_length(poses: np.ndarray) -> float:
    """Length (m) of the path through the camera centres of ``poses`` (N, 4, 4)."""
    positions = np.asarray(poses)[:, :3, 3]
    return float(np.linalg.norm(np.diff(positions, axis=0), axis=1).sum())


def success_rate(
    per_sequence: dict[str, dict[str, float]], lengths: dict[str, float], max_fraction: float
) -> float:
    """Percentage of sequences tracked: finite SE(3)-aligned ATE <= ``max_fraction`` x path length.

    **Convention:** the robustness measure of claim (c) (the paper's Table 3 counts the sequences a method
    tracks to the end); a method that always answers can still lose track, which shows as an ATE comparable
    to the path length. A sequence without a finite ATE counts as a failure.

    Example:
        >>> success_rate({"a": {"ate": 0.1}, "b": {"ate": 5.0}}, {"a": 10.0, "b": 10.0}, 0.2)
        50.0
    """
    if not per_sequence:
        return math.nan
    tracked = 0
    for sequence, values in per_sequence.items():
        ate = values.get("ate", math.nan)
        if ate is not None and math.isfinite(ate) and ate <= max_fraction * lengths[sequence]:
            tracked += 1
    return 100.0 * tracked / len(per_sequence)


class RunResult(dict):
    """``metrics.json`` of a run, with ``status`` ("done", "skipped")."""


def run_status(run: RunSpec, out: str | os.PathLike) -> str:
    """ "done", "partial" (a checkpoint, no ``done.json``) or "missing"."""
    folder = run.folder(out)
    if (folder / "done.json").is_file():
        return "done"
    if (folder / "checkpoints" / "last.ckpt").is_file():
        return "partial"
    return "missing"


def _check_config(folder: Path, settings: dict[str, Any]) -> None:
    path = folder / "config.yaml"
    if path.is_file():
        existing = yaml.safe_load(path.read_text())
        if existing != settings:
            keys = sorted(
                k for k in set(existing or {}) | set(settings) if (existing or {}).get(k) != settings.get(k)
            )
            raise ValueError(
                f"{folder} was started with other settings (differences in {keys}); "
                "use another --out folder or delete that run folder"
            )
    else:
        write_text_atomic(path, yaml.safe_dump(settings, sort_keys=True))


class _StartStep(Callback):
    """Records the global step at which ``fit`` started (> 0 when resumed from a checkpoint)."""

    def __init__(self) -> None:
        self.step = 0
        self.epoch = 0

    def on_train_start(self, trainer, pl_module) -> None:
        self.step = int(trainer.global_step)
        self.epoch = int(trainer.current_epoch)


def test_and_predict(
    trainer: Any,
    task: Any,
    datamodule: Any,
    ckpt_path: str | None,
    metrics: Any,
    trajectories: Path,
    protocol: dict[str, Any],
) -> dict[str, Any]:
    """Test and predict with ``ckpt_path``; the ``test`` entry of a ``metrics.json``.

    ``metrics`` is the trainer's :class:`~movo.lightning.TrajectoryMetrics`, ``trajectories`` the
    :class:`~movo.lightning.PredictionWriter`'s folder (its ``ground_truth/`` gives the path lengths).

    Returns:
        ``{"mean": ..., "sequences": ..., "path_length_m": ...}``, the mean with the protocol's success
        rate when it has one.
    """
    trainer.test(task, datamodule=datamodule, ckpt_path=ckpt_path, verbose=False)
    trainer.predict(task, datamodule=datamodule, ckpt_path=ckpt_path, return_predictions=False)
    test = metrics.results.get("test", {})
    per_sequence = {k: v for k, v in test.items() if k != "mean"}
    lengths = {
        sequence: path_length(
            read_trajectory(trajectories / "ground_truth" / f"{sequence}.txt", format="kitti").poses
        )
        for sequence in per_sequence
    }
    mean = dict(test.get("mean", {}))
    success = protocol.get("success")
    if success is not None:
        mean["success_rate"] = success_rate(per_sequence, lengths, success["max_ate_fraction"])
    return {"mean": mean, "sequences": per_sequence, "path_length_m": lengths}


def run_single(
    run: RunSpec,
    out: str | os.PathLike,
    data_folder: str | os.PathLike | None = None,
    progress: bool = False,
    extra_callbacks: Sequence[Any] = (),
    log: Callable[[str], None] = print,
) -> RunResult:
    """Run (or resume, or skip) one run of a table; returns its ``metrics.json`` contents.

    Args:
        run: the run.
        out: the table's output folder.
        data_folder: the prepared benchmark (default ``<out>/data``; prepared if missing).
        progress: Lightning progress bars.
        extra_callbacks: more Lightning callbacks (tests use them to interrupt a run).
        log: where one-line status messages go.
    """
    folder = run.folder(out)
    settings = run.settings()
    if (folder / "done.json").is_file():
        _check_config(folder, settings)
        result = RunResult(_read_json(folder / "metrics.json"))
        result["status"] = "skipped"
        log(f"movo experiment: {run.run_id}: done already, skipped")
        return result
    _check_config(folder, settings)
    data_folder = Path(data_folder) if data_folder is not None else Path(out) / "data"
    prepare_benchmark(run.table.benchmark, data_folder, progress=progress)
    training = run.table.training
    started = time.perf_counter()
    pl.seed_everything(run.seed, workers=True, verbose=False)
    task = build_task(run)
    datamodule = ExperimentDataModule(
        data_folder,
        batch_size=training["batch_size"],
        eval_batch_size=training["eval_batch_size"],
        num_workers=training["num_workers"],
        seed=run.seed,
        stride=run.table.benchmark["stride"],
    )
    checkpoints = folder / "checkpoints"
    last = checkpoints / "last.ckpt"
    resumed_from = str(last) if last.is_file() else None
    metrics_callback = TrajectoryMetrics(stages=("test",), rpe_delta=1)
    start = _StartStep()
    checkpoint = ModelCheckpoint(
        dirpath=checkpoints,
        filename="best",
        monitor="val/loss",
        mode="min",
        save_top_k=1,
        save_last=True,
        every_n_train_steps=training["checkpoint_every_n_steps"],
    )
    callbacks = [
        metrics_callback,
        TrajectoryPlots(stages=("test",), max_sequences=4),
        PredictionWriter(output_dir=str(folder / "trajectories"), format="kitti"),
        *extra_callbacks,
    ]
    if task.is_trainable:
        callbacks += [checkpoint, StopOnLowLR(min_lr=training["min_lr"]), start]
    trainer = build_trainer(
        folder,
        callbacks,
        logger=CSVLogger(save_dir=folder, name="logs"),  # logs/version_<k>: one per invocation
        progress=progress,
        checkpointing=task.is_trainable,
        max_epochs=training["max_epochs"],
        max_steps=training["max_steps"],
        max_time=training["max_time"],
    )
    log(f"movo experiment: {run.run_id}: " + (f"resuming from {last}" if resumed_from else "starting"))
    ckpt_path = None
    if task.is_trainable:
        trainer.fit(task, datamodule=datamodule, ckpt_path=resumed_from)
        best = checkpoint.best_model_path
        ckpt_path = best if best and Path(best).is_file() else str(last)
    test = test_and_predict(
        trainer, task, datamodule, ckpt_path, metrics_callback, folder / "trajectories", run.table.protocol
    )
    mean = test["mean"]
    wall = time.perf_counter() - started
    result = RunResult(
        {
            "run": run.run_id,
            "table": run.table.name,
            "configuration": run.configuration.name,
            "label": run.configuration.label,
            "seed": run.seed,
            "test": test,
            "training": {
                "trainable": task.is_trainable,
                "parameters": sum(p.numel() for p in task.parameters() if p.requires_grad),
                "epochs": int(trainer.current_epoch) if task.is_trainable else 0,
                "global_step": int(trainer.global_step) if task.is_trainable else 0,
                "resumed_from": resumed_from,
                "resumed_at_step": start.step if resumed_from else None,
                "checkpoint": ckpt_path,
                "wall_time_s": wall,
                "accelerator": type(trainer.accelerator).__name__,
                "threads": torch.get_num_threads(),
                "machine": platform.processor() or platform.machine(),
            },
        }
    )
    result = RunResult(json_safe(result))  # NaN -> None, as metrics.json reads back
    write_json_atomic(folder / "metrics.json", result)
    write_json_atomic(folder / "done.json", {"run": run.run_id, "finished": time.time(), "wall_time_s": wall})
    result["status"] = "done"
    summary = ", ".join(f"{k}={v:.4g}" for k, v in mean.items() if isinstance(v, float) and math.isfinite(v))
    log(f"movo experiment: {run.run_id}: done in {wall:.1f} s: {summary}")
    return result


def run_table(
    table: TableSpec,
    out: str | os.PathLike | None = None,
    only: Sequence[str] | None = None,
    progress: bool = False,
    max_runs: int | None = None,
    log: Callable[[str], None] = print,
) -> list[RunResult]:
    """Run every (selected) run of a table, skipping finished ones; the data is prepared first.

    Args:
        table: the table.
        out: output folder (default :meth:`TableSpec.default_out`).
        only: ``--only`` patterns (:meth:`TableSpec.runs`).
        progress: progress bars and per-sequence data messages.
        max_runs: stop after this many runs that were not skipped (spreading a table over invocations).
        log: where status messages go.
    """
    out = Path(out) if out is not None else table.default_out()
    runs = table.runs(only)  # a bad --only pattern fails before anything is written
    out.mkdir(parents=True, exist_ok=True)
    _write_table(table, out)
    log(f"movo experiment: table {table.name!r}: {len(runs)} runs in {out}")
    metadata = prepare_benchmark(table.benchmark, out / "data", progress=True)
    for split, info in metadata.get("splits", {}).items():
        log(
            f"movo experiment: data {split}: {info['pairs']} pairs, flow EPE median "
            f"{info['flow_epe_median_px']:.3g} px (mean {info['flow_epe_mean_px']:.3g})"
        )
    results = []
    executed = 0
    for run in runs:
        if max_runs is not None and executed >= max_runs and run_status(run, out) != "done":
            log(f"movo experiment: --max-runs {max_runs} reached; rerun the command to continue")
            break
        result = run_single(run, out, progress=progress, log=log)
        if result["status"] != "skipped":
            executed += 1
        results.append(result)
    return results


def _write_table(table: TableSpec, out: Path) -> None:
    path = out / "table.yaml"
    settings = table.as_dict()
    if path.is_file():
        existing = yaml.safe_load(path.read_text())
        if existing.get("benchmark") != settings["benchmark"]:
            raise ValueError(
                f"{out} holds runs of another benchmark definition ({path}); use another --out folder"
            )
    write_text_atomic(path, yaml.safe_dump(settings, sort_keys=False))


def _read_json(path: Path) -> dict[str, Any]:
    return json.loads(path.read_text())
