"""Visual odometry of a whole sequence: pairs -> a pose method -> relative poses -> a trajectory.

:func:`odometry` (also ``movo.odometry``) is the library entry point; :func:`relative_poses` the resumable
loop under it, which ``movo odometry`` (:mod:`movo.vo.cli`) drives with its partial-state files. Ground
truth is never handed to the method: pairs come from :class:`~movo.vo.frames.PairStream`, which reads
images, depth and intrinsics only.

**Failed pairs.** A pair with fewer than :data:`MIN_VALID_PIXELS` pixels of valid flow (and depth, for a
method that reads depth), or whose estimate is not a finite rigid motion of the right shape, is never
passed off as a measurement: :func:`relative_poses` raises :class:`~movo.vo.PairError` naming the sequence and
the pair, and the poses before it stay with the caller (``movo odometry`` keeps them in its partial state).
The check is ``check_pair`` / ``check_estimate``, outside the methods, so that a method's own
failure handling runs first and its output is still checked.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from movo.data import build_flow_estimator
from movo.geometry import accumulate_poses
from movo.metrics.trajectory import Trajectory
from movo.models import resolve_model
from movo.sample import valid_pixels
from movo.vo.direct import START_SETTINGS, STEREO_SETTINGS, STEREO_START_SETTINGS, DirectMethod
from movo.vo.frames import FrameSource, PairStream, collate_pairs
from movo.vo.hybrid import HybridMethod, PriorCalibration, check_prior_checkpoint
from movo.vo.methods import LeastSquaresMethod, NetworkMethod, load_checkpoint

__all__ = [
    "METHODS",
    "MIN_VALID_PIXELS",
    "PairError",
    "build_method",
    "check_estimate",
    "check_pair",
    "odometry",
    "recommended_method",
    "relative_poses",
    "to_trajectory",
    "uses_stereo_depth",
]

#: method names of :func:`odometry` and ``movo odometry --method``, as the methods call themselves.
METHODS = (DirectMethod.name, LeastSquaresMethod.name, NetworkMethod.name, HybridMethod.name)
#: fewest pixels with valid flow (and depth, where the method reads it) a pair needs: each gives two
#: equations, so 16 give 32 for the 6 unknowns of a pose, a margin over the minimum of 3 points.
MIN_VALID_PIXELS = 16
#: largest deviation of a returned rotation from orthonormality (|R^T R - I|, max), of det R from 1 and of
#: the last row from (0, 0, 0, 1): float32 rounding is 1e-7, a scaled or sheared matrix is off by far more.
RIGID_TOLERANCE = 1e-5


class PairError(ValueError):
    """A pair odometry cannot estimate, or whose estimate is not a rigid motion; names sequence and pair.

    Example:
        >>> issubclass(PairError, ValueError)
        True
    """


def _pair_name(sequence: str, frame: int) -> str:
    return f"sequence {sequence}, pair {frame} -> {frame + 1}"


def check_pair(pair: Mapping[str, Any], needs_depth: bool) -> None:
    """Refuse a pair that a method cannot estimate: no flow, no depth where the method reads it, or fewer
    than :data:`MIN_VALID_PIXELS` pixels of valid flow (and depth).

    Raises:
        ValueError: no flow or no depth source at all (a setup error).
        ~movo.vo.PairError: too few valid pixels (e.g. a depth map of zeros), naming the sequence and pair.

    Example:
        >>> pair = {"flow": torch.zeros(2, 8, 8), "depth": torch.zeros(1, 8, 8), "sequence": "s", "frame": 3}
        >>> try:
        ...     check_pair(pair, needs_depth=True)
        ... except PairError as error:
        ...     print(error)  # doctest: +ELLIPSIS
        sequence s, pair 3 -> 4: 0 of 64 pixels have valid flow and depth (at least 16 are needed); ...
    """
    sequence, frame = pair.get("sequence"), int(pair.get("frame", 0))
    if "flow" not in pair:
        raise ValueError(f"sequence {sequence}: the pairs have no flow: pass a flow estimator")
    if needs_depth and "depth" not in pair:
        raise ValueError(
            f"sequence {sequence}: no depth for a method that reads depth: give the dataset a depth source "
            "(depth files, stereo, or a depth estimator)"
        )
    _, valid = valid_pixels(pair["flow"], pair["depth"] if needs_depth else None, pair.get("valid"))
    what = "flow and depth" if needs_depth else "flow"
    count = int(valid.sum())
    if count < MIN_VALID_PIXELS:
        raise PairError(
            f"{_pair_name(sequence, frame)}: {count} of {valid.numel()} pixels have valid {what} (at least "
            f"{MIN_VALID_PIXELS} are needed); check the frames' depth (all zero? another depth_scale?)"
        )


def check_estimate(estimate: Any, pairs: list[Mapping[str, Any]], method: Any) -> torch.Tensor:
    """A method's output for ``pairs`` as ``(B, 4, 4)`` float64, checked: a tensor of that shape, each pose
    finite and rigid (orthonormal rotation with det 1, last row (0, 0, 0, 1), within
    :data:`RIGID_TOLERANCE`).

    Raises:
        ~movo.vo.PairError: naming the method, the sequence and the first pair that fails.

    Example:
        >>> pairs = [{"sequence": "s", "frame": 0}]
        >>> check_estimate(torch.eye(4)[None], pairs, "m").shape
        torch.Size([1, 4, 4])
        >>> try:
        ...     check_estimate(2 * torch.eye(4)[None], pairs, "m")
        ... except PairError as error:
        ...     print(error)  # doctest: +ELLIPSIS
        sequence s, pair 0 -> 1: method 'm' returned a pose that is not a rigid motion (rotation off by 3, ...
    """
    name = getattr(method, "name", method)
    sequence = pairs[0].get("sequence")
    if not isinstance(estimate, torch.Tensor):
        raise PairError(
            f"sequence {sequence}: method {name!r} returned {type(estimate).__name__}, not a tensor"
        )
    if tuple(estimate.shape) != (len(pairs), 4, 4):
        raise PairError(
            f"sequence {sequence}: method {name!r} returned shape {tuple(estimate.shape)} for a batch of "
            f"{len(pairs)} pairs; expected ({len(pairs)}, 4, 4)"
        )
    estimate = estimate.detach().double().cpu()
    rotation = estimate[:, :3, :3]
    identity = torch.eye(3, dtype=torch.float64)
    for b, pair in enumerate(pairs):
        where = _pair_name(pair.get("sequence"), int(pair.get("frame", 0)))
        pose = estimate[b]
        if not bool(torch.isfinite(pose).all()):
            raise PairError(f"{where}: method {name!r} returned a pose that is not finite")
        off = float((rotation[b].T @ rotation[b] - identity).abs().max())
        det = float(torch.linalg.det(rotation[b]))
        row = pose[3].tolist()
        if (
            off > RIGID_TOLERANCE
            or abs(det - 1.0) > RIGID_TOLERANCE
            or max(abs(a - b) for a, b in zip(row, (0.0, 0.0, 0.0, 1.0))) > RIGID_TOLERANCE
        ):
            raise PairError(
                f"{where}: method {name!r} returned a pose that is not a rigid motion (rotation off by "
                f"{off:.3g}, last row {row})"
            )
    return estimate


def uses_stereo_depth(dataset: Any, sequence: str) -> bool:
    """Whether a sequence's depth comes from stereo matching (a driving rig) rather than a depth sensor
    or depth files."""
    depth_mode = getattr(dataset, "depth_mode", None)
    return callable(depth_mode) and depth_mode(sequence) == "stereo"


def recommended_method(dataset: Any, sequence: str) -> Any:
    """The method :func:`odometry` and ``movo odometry`` use when none is named: ``direct``
    (:class:`~movo.vo.direct.DirectMethod`) with keyframes, and for stereo depth (driving: larger motions)
    a deeper pyramid with more Gauss-Newton steps per level and no revisits of earlier keyframes
    (``STEREO_SETTINGS``), the
    settings each kind of synthetic
    validation sequence favoured (docs/odometry.md, "The methods")."""
    return build_method("direct", stereo=uses_stereo_depth(dataset, sequence))


def build_method(
    method: str,
    checkpoint: str | os.PathLike | None = None,
    prior: Any = None,
    *,
    stereo: bool = False,
    **solver_kwargs: Any,
) -> Any:
    """A pose method by name.

    Args:
        method: ``"direct"``, ``"least_squares"``, ``"checkpoint"`` or ``"hybrid"``.
        checkpoint: the trained network (``checkpoint`` and ``hybrid``): a checkpoint file or the name
            of a shipped model (:func:`movo.models.model_names`).
        prior: the hybrid's prior: a :class:`~movo.vo.hybrid.PriorCalibration`, the path of one, or
            ``(sigma, weight)``; for a shipped model, its shipped prior by default.
        stereo: ``direct`` with the settings for stereo depth (``STEREO_SETTINGS``: 4 levels, more steps,
            no revisits, no brightness estimation).
        **solver_kwargs: :class:`~movo.vo.methods.LeastSquaresMethod` settings (the start of ``direct``).

    Raises:
        ValueError: an unknown method, a missing checkpoint or prior, a prior for a method without one,
            a prior calibrated for another checkpoint (its recorded SHA-256).
        FileNotFoundError: the checkpoint or prior file does not exist.
    """
    direct, least_squares, network_name, hybrid = METHODS
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    if prior is not None and method != hybrid:
        raise ValueError(f"a prior is for method {hybrid!r} only, not {method!r}")
    if method in (least_squares, direct):
        if checkpoint is not None:
            raise ValueError(f"method {method!r} uses no network: drop the checkpoint (or pick {hybrid!r})")
        if method == direct:
            start = LeastSquaresMethod(
                **{**(STEREO_START_SETTINGS if stereo else START_SETTINGS), **solver_kwargs}
            )
            if stereo:
                return DirectMethod(start, **STEREO_SETTINGS)
            return DirectMethod(start)
        return LeastSquaresMethod(**solver_kwargs)
    if checkpoint is None:
        raise ValueError(
            f"method {method!r} needs a checkpoint of a trained VisualOdometryTask (--checkpoint CKPT on "
            "the command line)"
        )
    checkpoint, shipped_prior = resolve_model(checkpoint)
    network = NetworkMethod(load_checkpoint(checkpoint), checkpoint)
    if method == network_name:
        if solver_kwargs:
            raise ValueError(
                f"method {network_name!r} runs no solver; got solver settings {sorted(solver_kwargs)}"
            )
        return network
    if prior is None:
        prior = shipped_prior
    if prior is None:
        raise ValueError(
            f"method {hybrid!r} needs a prior (--prior FILE on the command line): the calibration made on "
            "synthetic validation data by 'python -m movo.vo.calibrate --checkpoint CKPT --out FILE' "
            "(docs/odometry.md), or the network's error sigma and a weight"
        )
    if isinstance(prior, str | os.PathLike):
        prior = PriorCalibration.load(prior)
    if isinstance(prior, PriorCalibration):
        check_prior_checkpoint(prior, checkpoint)
        return HybridMethod(
            network,
            prior.sigma,
            prior.weight,
            LeastSquaresMethod(**solver_kwargs),
            calibrated_size=prior.source.get("image_size"),
        )
    sigma, weight = prior
    return HybridMethod(network, sigma, weight, LeastSquaresMethod(**solver_kwargs))


def relative_poses(
    dataset: FrameSource,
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

    Every pair is checked before the method sees it (``check_pair``) and every estimate after
    (``check_estimate``).

    Args:
        dataset: a ``movo.vo.frames.FrameSource``.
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

    Raises:
        ~movo.vo.PairError: a pair without enough valid pixels, or an estimate that is not a rigid motion (the
            poses before it were handed to ``on_batch``).
    """
    _check_source(dataset)
    if isinstance(batch_size, bool) or not isinstance(batch_size, int) or batch_size < 1:
        raise ValueError(f"batch_size must be a positive integer, got {batch_size!r}")
    count = dataset.num_frames(sequence) - 1
    poses = [] if done is None else list(np.asarray(done, dtype=np.float64))
    if len(poses) > count:
        raise ValueError(f"sequence {sequence}: {len(poses)} poses done but only {count} pairs")
    if len(poses) >= count:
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
        nonlocal replay
        batch = collate_pairs(pending)
        estimate = check_estimate(method(batch), pending, method).numpy()
        dropped = min(replay, len(estimate))  # recomputed to rebuild the method's state: not kept
        replay -= dropped
        if dropped:
            estimate = estimate[dropped:]
            batch = collate_pairs(pending[dropped:]) if len(estimate) else None
        poses.extend(estimate)
        if on_pairs is not None and len(estimate):
            on_pairs(batch, estimate)
        pending.clear()
        if progress is not None:
            progress.update(len(estimate))
        if on_batch is not None and len(estimate):
            on_batch(np.stack(poses))

    for pair in stream:
        try:
            check_pair(pair, needs_depth)
        except PairError:
            if pending:  # the pairs before the failed one are good: keep them
                flush()
            raise
        pending.append(pair)
        if len(pending) == batch_size:
            flush()
    if pending:
        flush()
    return np.stack(poses)


def _check_source(dataset: Any) -> None:
    if not isinstance(dataset, FrameSource):
        what = (
            f"the {type(dataset).__name__} {dataset!r}"
            if isinstance(dataset, str | os.PathLike)
            else (f"a {type(dataset).__name__}")
        )
        raise TypeError(
            f"dataset must be a frame source (a movo.data reader such as FrameFolder(path), TumRgbd(path), "
            f"or any object with sequences, num_frames, timestamps, make_sample and flow_estimator), got "
            f"{what}"
        )


def to_trajectory(T_rel: np.ndarray, timestamps: np.ndarray | None = None) -> Trajectory:
    """The trajectory of a sequence's relative poses: TUM-like (timestamps) where the frames have times,
    KITTI-like (frame ids 0 .. N-1) otherwise."""
    return Trajectory.of_frames(
        accumulate_poses(torch.as_tensor(np.asarray(T_rel, dtype=np.float64))).numpy(), timestamps
    )


def odometry(
    dataset: FrameSource,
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
        dataset: a ``movo.vo.frames.FrameSource``: a :class:`~movo.data.FramePairDataset`, or any
            dataset with ``sequences``, ``num_frames``, ``timestamps``, ``make_sample`` and
            ``flow_estimator`` (e.g. :class:`~movo.data.SyntheticDataset`).
        method: ``"direct"``, ``"least_squares"``, ``"checkpoint"``, ``"hybrid"``, a callable
            ``method(batch) -> (B, 4, 4) T_rel``, or ``None`` for :func:`recommended_method`.
        sequence: the sequence (may be omitted when the dataset has one).
        checkpoint: the trained network of ``checkpoint`` / ``hybrid``: a file or a shipped model's name.
        prior: the hybrid's prior (see :func:`build_method`).
        flow: a flow estimator name (``"dis"``, ``"tvl1"``, ``"ilk"``, ``"farneback"``), an estimator,
            or ``None`` for the dataset's own flow.
        batch_size: pairs per method call.
        prefetch: pairs read ahead in a background thread.
        progress: show a tqdm progress bar.
        **solver_kwargs: :class:`~movo.vo.methods.LeastSquaresMethod` settings.

    Returns:
        A :class:`~movo.metrics.Trajectory` of ``num_frames`` poses.

    Raises:
        TypeError: ``dataset`` is not a frame source (e.g. a path: build a reader first), ``method``
            neither a name nor a callable.
        ~movo.vo.PairError: a pair that cannot be estimated, or an estimate that is not a rigid motion.

    Example:
        >>> from movo.data import SyntheticDataset
        >>> ds = SyntheticDataset("indoor", sequence_length=4, image_size=(48, 64))
        >>> trajectory = odometry(ds, "least_squares", flow=None)  # the renderer's exact flow
        >>> len(trajectory), bool(np.allclose(trajectory.poses, ds.trajectory(ds.sequences[0]), atol=1e-6))
        (4, True)
    """
    _check_source(dataset)
    if method is not None and not isinstance(method, str) and not callable(method):
        raise TypeError(
            f"method must be one of {METHODS}, a callable batch -> (B, 4, 4) T_rel, or None (the "
            f"recommended method), got {method!r}"
        )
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
    return to_trajectory(T_rel, dataset.timestamps(sequence))
