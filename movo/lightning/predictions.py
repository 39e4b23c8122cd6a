"""The step outputs of validation, test and predict as per-pair records, chained into trajectories.

The task's ``validation_step`` / ``test_step`` / ``predict_step`` return, per batch, the predicted relative
poses with their ``sequence`` and ``frame`` (and the ground truth and times when the batch has them):
:func:`records_from_output` turns one output into per-pair records, :func:`gather_records` collects them
from every process under DDP, :func:`chain_predictions` chains them per sequence into
:class:`PredictedTrajectory` objects, which the callbacks of :mod:`movo.lightning.callbacks` hand to the
metrics, the plots and the trajectory files.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from lightning.pytorch import Trainer
from lightning.pytorch.utilities import rank_zero_warn

from movo.geometry import accumulate_poses

__all__ = ["PredictedTrajectory", "chain_predictions", "gather_records", "records_from_output"]


@dataclass
class PredictedTrajectory:
    """A sequence's chained prediction and ground truth, both starting at the identity.

    Not to be confused with :class:`movo.metrics.Trajectory` (the poses of one trajectory file).

    Attributes:
        sequence: the sequence name.
        frames: (N + 1,) frame indices of the poses (the first pair's frame t, then every frame t + stride).
        pred: (N + 1, 4, 4) float64 predicted ``T_w_c`` (``T_w_0 = I``).
        gt: (N + 1, 4, 4) float64 ground-truth ``T_w_c`` chained from the batches' ``T_rel``, or ``None``.
        timestamps: (N + 1,) float64 seconds of the rows' frames, from the batches' ``timestamp`` (the time
            of frame t of each pair); the last row's frame is no pair's frame t, so its time is NaN here
            (:class:`PredictionWriter` takes it from the dataset). ``None`` when a pair has no time.
    """

    sequence: str
    frames: np.ndarray
    pred: np.ndarray
    gt: np.ndarray | None
    timestamps: np.ndarray | None = None


def records_from_output(output: Mapping[str, Any]) -> list[tuple[Any, ...]]:
    """(sequence, frame, T_rel (4, 4), T_rel_gt (4, 4) or None, timestamp or None) per pair of an output."""
    sequences = list(output["sequence"])
    frames = torch.as_tensor(output["frame"]).reshape(-1).tolist()
    t_rel = output["T_rel"].detach().to("cpu", torch.float64).numpy()
    gt = output.get("T_rel_gt")
    gt = None if gt is None else gt.detach().to("cpu", torch.float64).numpy()
    times = output.get("timestamp")
    times = (
        None
        if times is None
        else torch.as_tensor(times).detach().to("cpu", torch.float64).reshape(-1).tolist()
    )
    if not (len(sequences) == len(frames) == len(t_rel)) or (times is not None and len(times) != len(t_rel)):
        raise ValueError(
            f"prediction output has {len(sequences)} sequences, {len(frames)} frames, {len(t_rel)} poses and "
            f"{'no' if times is None else len(times)} timestamps"
        )
    return [
        (
            sequences[i],
            int(frames[i]),
            t_rel[i],
            None if gt is None else gt[i],
            None if times is None else times[i],
        )
        for i in range(len(t_rel))
    ]


def gather_records(records: list[Any], trainer: Trainer | None) -> list[Any]:
    """All processes' records on every process (``all_gather_object``); a no-op in a single process."""
    world_size = 1 if trainer is None else trainer.world_size
    if world_size <= 1 or not torch.distributed.is_available() or not torch.distributed.is_initialized():
        return list(records)
    gathered: list[list[Any] | None] = [None] * world_size
    torch.distributed.all_gather_object(gathered, records)
    return [record for part in gathered for record in (part or [])]


def chain_predictions(records: Iterable[tuple[Any, ...]]) -> dict[str, PredictedTrajectory]:
    """Chain per-pair relative poses into one trajectory per sequence.

    **Convention:** pairs are deduplicated by ``(sequence, frame)`` (a distributed sampler repeats samples
    to even out the processes; the first copy is kept, all copies are equal) and sorted by frame; the
    trajectory is ``T_0 = I``, ``T_k+1 = T_k @ T_rel,k`` (:func:`movo.geometry.accumulate_poses`). The
    ground truth is chained the same way from the batches' ``T_rel``, so both trajectories sample the same
    frames whatever the stride. A gap in the frames (a pair missing) is chained over with a warning. Row k
    of a trajectory is the pose of its frame k, so it carries the time of that frame: the timestamp of the
    pair starting there (the last row, the end of the last pair, gets NaN: see
    :class:`PredictedTrajectory`).

    Args:
        records: ``(sequence, frame, T_rel (4, 4), T_rel_gt (4, 4) or None[, timestamp or None])`` per
            pair, the timestamp being the time of frame t in seconds.

    Returns:
        ``{sequence: PredictedTrajectory}`` in sorted sequence order.
    """
    by_sequence: dict[str, dict[int, tuple[np.ndarray, np.ndarray | None, float | None]]] = {}
    for sequence, frame, t_rel, t_rel_gt, *time in records:
        entry = (t_rel, t_rel_gt, time[0] if time else None)
        by_sequence.setdefault(str(sequence), {}).setdefault(int(frame), entry)
    trajectories: dict[str, PredictedTrajectory] = {}
    for sequence in sorted(by_sequence):
        pairs = by_sequence[sequence]
        frames = sorted(pairs)
        steps = np.diff(frames)
        if len(steps) and np.any(steps != steps[0]):
            rank_zero_warn(
                f"sequence {sequence!r}: pairs are not evenly spaced in frames; chaining over gaps"
            )
        stride = int(steps[0]) if len(steps) else 1
        t_rel = torch.from_numpy(np.stack([pairs[f][0] for f in frames]))
        pred = accumulate_poses(t_rel).numpy()
        gt = None
        if all(pairs[f][1] is not None for f in frames):
            gt = accumulate_poses(torch.from_numpy(np.stack([pairs[f][1] for f in frames]))).numpy()
        trajectory_frames = np.asarray([*frames, frames[-1] + stride], dtype=np.int64)
        times = None
        if all(pairs[f][2] is not None for f in frames):
            times = np.asarray([*(pairs[f][2] for f in frames), math.nan], dtype=np.float64)
        trajectories[sequence] = PredictedTrajectory(sequence, trajectory_frames, pred, gt, times)
    return trajectories
