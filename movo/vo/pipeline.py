"""Visual odometry of a whole sequence: pairs -> a pose method -> relative poses -> a trajectory.

:func:`odometry` (also ``movo.odometry``) is the library entry point; :func:`relative_poses` the resumable
loop under it, which ``movo odometry`` (:mod:`movo.vo.cli`) drives with its partial-state files. Ground
truth is never handed to the method: pairs come from :class:`~movo.vo.frames.PairStream`, which reads
images, depth and intrinsics only.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from movo.data import build_flow_estimator
from movo.geometry import accumulate_poses
from movo.metrics.trajectory import Trajectory
from movo.vo.direct import START_SETTINGS, DirectMethod
from movo.vo.frames import PairStream, collate_pairs
from movo.vo.hybrid import HybridMethod, PriorCalibration
from movo.vo.methods import LeastSquaresMethod, NetworkMethod, load_checkpoint

__all__ = [
    "METHODS",
    "build_method",
    "odometry",
    "recommended_method",
    "relative_poses",
    "to_trajectory",
    "uses_stereo_depth",
]

#: method names of :func:`odometry` and ``movo odometry --method``.
METHODS = ("direct", "least_squares", "checkpoint", "hybrid")


def uses_stereo_depth(dataset: Any, sequence: str) -> bool:
    """Whether a sequence's depth comes from stereo matching (a driving rig) rather than a depth sensor
    or depth files."""
    depth_mode = getattr(dataset, "depth_mode", None)
    return callable(depth_mode) and depth_mode(sequence) == "stereo"


def recommended_method(dataset: Any, sequence: str) -> Any:
    """The method :func:`odometry` and ``movo odometry`` use when none is named: ``direct``
    (:class:`~movo.vo.direct.DirectMethod`), with keyframes for depth from a sensor or files (hand-held
    RGB-D) and pair by pair for stereo depth (driving), the variant each kind of synthetic validation
    sequence favoured (docs/odometry.md, "Which method")."""
    return build_method("direct", keyframes=not uses_stereo_depth(dataset, sequence))


def build_method(
    method: str,
    checkpoint: str | os.PathLike | None = None,
    prior: Any = None,
    *,
    keyframes: bool = True,
    **solver_kwargs: Any,
) -> Any:
    """A pose method by name.

    Args:
        method: ``"direct"``, ``"least_squares"``, ``"checkpoint"`` or ``"hybrid"``.
        checkpoint: the trained network (``checkpoint`` and ``hybrid``).
        prior: the hybrid's prior: a :class:`~movo.vo.hybrid.PriorCalibration`, the path of one, or
            ``(sigma, weight)``.
        keyframes: ``direct`` tracks against keyframes (``False``: pair by pair).
        **solver_kwargs: :class:`~movo.vo.methods.LeastSquaresMethod` settings (the start of ``direct``).

    Raises:
        ValueError: an unknown method, a missing checkpoint or prior.
        FileNotFoundError: the checkpoint or prior file does not exist.
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    if method in ("least_squares", "direct"):
        if checkpoint is not None:
            raise ValueError(f"method {method!r} uses no checkpoint; drop checkpoint or pick 'hybrid'")
        if method == "direct":
            start = LeastSquaresMethod(**{**START_SETTINGS, **solver_kwargs})
            return DirectMethod(start, keyframes=keyframes)
        return LeastSquaresMethod(**solver_kwargs)
    if checkpoint is None:
        raise ValueError(f"method {method!r} needs a checkpoint of a trained VisualOdometryTask")
    network = NetworkMethod(load_checkpoint(checkpoint), checkpoint)
    if method == "checkpoint":
        if solver_kwargs:
            raise ValueError(
                f"method 'checkpoint' runs no solver; got solver settings {sorted(solver_kwargs)}"
            )
        return network
    if prior is None:
        raise ValueError(
            "method 'hybrid' needs a prior: a calibration file from 'python -m movo.vo.calibrate' "
            "or the network's error sigma and a weight"
        )
    if isinstance(prior, str | os.PathLike):
        prior = PriorCalibration.load(prior)
    sigma, weight = (prior.sigma, prior.weight) if isinstance(prior, PriorCalibration) else prior
    return HybridMethod(network, sigma, weight, LeastSquaresMethod(**solver_kwargs))


def relative_poses(
    dataset: Any,
    sequence: str,
    method: Callable[[dict[str, Any]], torch.Tensor],
    flow_estimator: Any = None,
    *,
    done: np.ndarray | None = None,
    batch_size: int = 8,
    prefetch: int = 8,
    on_batch: Callable[[np.ndarray], None] | None = None,
    on_pairs: Callable[[dict[str, Any], np.ndarray], None] | None = None,
    progress: Any = None,
) -> np.ndarray:
    """Relative poses ``T_rel`` of every consecutive pair (t, t+1) of a sequence, (N-1, 4, 4) float64.

    Args:
        dataset: a frame-pair dataset.
        sequence: its sequence.
        method: ``method(batch) -> (B, 4, 4) T_rel``.
        flow_estimator: the flow of the pairs (``None``: the dataset's own).
        done: the poses of the first pairs, already computed (a resumed run starts after them).
        batch_size: pairs per method call.
        prefetch: pairs read ahead in a background thread (0: none).
        on_batch: called with all poses so far after every batch (e.g. to save a partial state).
        on_pairs: called with every batch of pairs (images, flow, depth, camera matrix, frame ids) and
            its ``(B, 4, 4)`` estimate, before ``on_batch`` (e.g. to record them,
            :class:`movo.vo.rerun_log.RerunRecording`).
        progress: a tqdm-like object whose ``update(n)`` is called per batch.

    Returns:
        ``(N-1, 4, 4)`` float64.
    """
    if batch_size < 1:
        raise ValueError(f"batch_size must be positive, got {batch_size}")
    count = dataset.num_frames(sequence) - 1
    poses = [] if done is None else list(np.asarray(done, dtype=np.float64))
    if len(poses) > count:
        raise ValueError(f"sequence {sequence}: {len(poses)} poses done but only {count} pairs")
    if len(poses) == count:
        return np.stack(poses) if poses else np.zeros((0, 4, 4))
    needs_depth = getattr(method, "needs_depth", True)
    # a stateful method (keyframes) rebuilds its state by recomputing the pairs since the frame it names;
    # their poses are dropped (the saved ones stand), so a resumed run equals an uninterrupted one
    resume_frame = getattr(method, "resume_frame", None)
    first = int(resume_frame(len(poses))) if callable(resume_frame) and poses else len(poses)
    if not 0 <= first <= len(poses):
        raise ValueError(
            f"method.resume_frame({len(poses)}) returned {first}, not a frame in 0 .. {len(poses)}"
        )
    replay = len(poses) - first
    stream = PairStream(dataset, sequence, flow_estimator, depth=needs_depth, start=first, prefetch=prefetch)
    pending: list[dict[str, Any]] = []

    def flush() -> None:
        if needs_depth and "depth" not in pending[0]:
            raise ValueError(
                f"sequence {sequence}: no depth for the method {getattr(method, 'name', method)!r}: give the "
                "dataset a depth source (sensor depth, stereo, or depth files)"
            )
        nonlocal replay
        batch = collate_pairs(pending)
        estimate = method(batch).detach().double().cpu().numpy()
        dropped = min(replay, len(estimate))
        replay -= dropped
        estimate = estimate[dropped:]
        poses.extend(estimate)
        if on_pairs is not None:
            on_pairs(batch, estimate)
        pending.clear()
        if progress is not None:
            progress.update(len(estimate))
        if on_batch is not None and len(estimate):
            on_batch(np.stack(poses))

    for pair in stream:
        pending.append(pair)
        if len(pending) == batch_size:
            flush()
    if pending:
        flush()
    return np.stack(poses)


def to_trajectory(T_rel: np.ndarray, timestamps: np.ndarray | None = None) -> Trajectory:
    """The trajectory of a sequence's relative poses: TUM-like (timestamps) where the frames have times,
    KITTI-like (frame ids 0 .. N-1) otherwise."""
    return Trajectory.of_frames(
        accumulate_poses(torch.as_tensor(np.asarray(T_rel, dtype=np.float64))).numpy(), timestamps
    )


def _timestamps(dataset: Any, sequence: str) -> np.ndarray | None:
    timestamps = getattr(dataset, "timestamps", None)
    if callable(timestamps):
        return timestamps(sequence)
    return None


def odometry(
    dataset: Any,
    method: str | Callable[[dict[str, Any]], torch.Tensor] | None = None,
    *,
    sequence: str | None = None,
    checkpoint: str | os.PathLike | None = None,
    prior: Any = None,
    flow: Any = "dis",
    batch_size: int = 8,
    prefetch: int = 8,
    progress: bool = False,
    **solver_kwargs: Any,
) -> Trajectory:
    """Visual odometry of one sequence of a dataset, without its ground truth.

    **Convention:** the trajectory starts at the identity and chains the relative poses of consecutive
    frames (docs/conventions.md); it has the frames' timestamps (TUM-like) where the dataset has times and
    frame ids otherwise. The method never sees ``T_rel`` or ``pose``. ``checkpoint`` runs the network on pairs
    of the dataset's size, resized by its input representation; build the dataset at the network's
    ``input_size`` (``movo odometry`` does) to give it flow computed at that size.

    Args:
        dataset: a :class:`~movo.data.FramePairDataset` (or any dataset with ``num_frames`` and
            ``make_sample``).
        method: ``"direct"``, ``"least_squares"``, ``"checkpoint"``, ``"hybrid"``, a callable
            ``method(batch) -> (B, 4, 4) T_rel``, or ``None`` for :func:`recommended_method`.
        sequence: the sequence (may be omitted when the dataset has one).
        checkpoint: the trained network of ``checkpoint`` / ``hybrid``.
        prior: the hybrid's prior (see :func:`build_method`).
        flow: a flow estimator name (``"dis"``, ``"tvl1"``, ``"ilk"``, ``"farneback"``), an estimator,
            or ``None`` for the dataset's own flow.
        batch_size: pairs per method call.
        prefetch: pairs read ahead in a background thread.
        progress: show a tqdm progress bar.
        **solver_kwargs: :class:`~movo.vo.methods.LeastSquaresMethod` settings.

    Returns:
        A :class:`~movo.metrics.Trajectory` of ``num_frames`` poses.

    Example:
        >>> from movo.data import SyntheticDataset
        >>> ds = SyntheticDataset("indoor", sequence_length=4, image_size=(48, 64))
        >>> trajectory = odometry(ds, "least_squares", flow=None)  # the renderer's exact flow
        >>> len(trajectory), bool(np.allclose(trajectory.poses, ds.trajectory(ds.sequences[0]), atol=1e-6))
        (4, True)
    """
    sequences = list(dataset.sequences)
    if sequence is None:
        if len(sequences) != 1:
            raise ValueError(f"the dataset has sequences {sequences}: pass sequence=")
        sequence = sequences[0]
    elif sequence not in sequences:
        raise KeyError(f"unknown sequence {sequence!r}; the dataset has {sequences}")
    if method is None:
        if checkpoint is not None or prior is not None or solver_kwargs:
            raise ValueError("name the method that takes checkpoint, prior or solver settings")
        method = recommended_method(dataset, sequence)
    elif isinstance(method, str):
        method = build_method(method, checkpoint=checkpoint, prior=prior, **solver_kwargs)
    if isinstance(flow, str):
        flow = build_flow_estimator(flow)
    bar = None
    if progress:
        bar = tqdm(total=dataset.num_frames(sequence) - 1, desc=f"movo odometry {sequence}", unit="pair")
    try:
        T_rel = relative_poses(
            dataset, sequence, method, flow, batch_size=batch_size, prefetch=prefetch, progress=bar
        )
    finally:
        if bar is not None:
            bar.close()
    return to_trajectory(T_rel, _timestamps(dataset, sequence))
