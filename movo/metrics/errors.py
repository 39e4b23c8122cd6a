"""Absolute trajectory error (ATE) and relative pose error (RPE) with evo's definitions."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from functools import cached_property
from typing import Any

import numpy as np

from movo.metrics._inputs import pair_inputs
from movo.metrics._se3 import as_poses, rotation_angle
from movo.metrics.alignment import _align
from movo.metrics.association import Matching
from movo.metrics.trajectory import Trajectory

__all__ = [
    "AbsoluteTrajectoryError",
    "ErrorStatistics",
    "RelativePoseError",
    "ate",
    "rpe",
    "rpe_pairs",
]


@dataclass(frozen=True)
class ErrorStatistics:
    """Statistics of a list of errors, named as evo prints them (``std`` is the population std)."""

    rmse: float
    mean: float
    median: float
    std: float
    min: float
    max: float
    sse: float
    n: int

    @classmethod
    def from_errors(cls, errors: np.ndarray) -> ErrorStatistics:
        errors = np.asarray(errors, dtype=np.float64)
        if errors.size == 0:
            nan = float("nan")
            return cls(nan, nan, nan, nan, nan, nan, nan, 0)
        squared = errors**2
        return cls(
            rmse=float(np.sqrt(np.mean(squared))),
            mean=float(np.mean(errors)),
            median=float(np.median(errors)),
            std=float(np.std(errors)),
            min=float(np.min(errors)),
            max=float(np.max(errors)),
            sse=float(np.sum(squared)),
            n=int(errors.size),
        )

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


class _RotationStatistics:
    """The ``rotation`` statistics (deg) of a result's ``rotation_errors``, computed when first read."""

    @cached_property
    def rotation(self) -> ErrorStatistics:
        return ErrorStatistics.from_errors(self.rotation_errors)


@dataclass(repr=False)
class AbsoluteTrajectoryError(_RotationStatistics):
    """Result of :func:`ate`.

    Attributes:
        translation: statistics of the position errors (m); ``.rmse`` is the ATE.
        translation_errors: (N,) per-pose position errors (m).
        align: the alignment used.
        transform: (4, 4) rigid part of the alignment applied to the estimate.
        scale: scale applied to the estimate's translations.
        aligned: (N, 4, 4) the aligned estimate.
        gt: (N, 4, 4) the ground truth.
        matching: how the poses were paired, when the inputs were trajectories (``None`` for arrays).
        rotation_errors: (N,) per-pose rotation errors (deg), computed when first read.
        rotation: statistics of the rotation errors (deg), computed when first read.
    """

    translation: ErrorStatistics
    translation_errors: np.ndarray
    align: str
    transform: np.ndarray
    scale: float
    aligned: np.ndarray
    gt: np.ndarray
    matching: Matching | None = None

    @property
    def rmse(self) -> float:
        return self.translation.rmse

    def __repr__(self) -> str:
        t = self.translation
        return (
            f"AbsoluteTrajectoryError(rmse={t.rmse:.6g} m, mean={t.mean:.6g} m, max={t.max:.6g} m, n={t.n}, "
            f"align={self.align!r}, scale={self.scale:.9g}, per-pose arrays {self.translation_errors.shape})"
        )

    @cached_property
    def rotation_errors(self) -> np.ndarray:
        relative = (
            np.swapaxes(self.aligned[:, :3, :3], 1, 2) @ self.gt[:, :3, :3]
        )  # rotation of inv(P'_i) G_i
        return np.degrees(rotation_angle(relative, "log"))


def ate(
    gt: Any,
    pred: Any,
    align: str = "none",
    *,
    max_difference: float | None = None,
    association: str = "unique",
) -> AbsoluteTrajectoryError:
    """Absolute trajectory error after alignment, as evo's ``evo_ape`` (and TUM's ``evaluate_ate``).

    The estimate is aligned with :func:`~movo.metrics.align_trajectory` (``none``, ``origin``, ``se3``,
    ``sim3``, ``scale``); the translation error of pose i is ``|p'_i - g_i|`` (evo
    ``-r trans_part``), the rotation error the angle of ``inv(P'_i) G_i`` (evo ``-r angle_deg``).

    **Convention:** poses ``T_w_c`` matched row by row; two :class:`~movo.metrics.Trajectory` objects are
    paired first by :func:`~movo.metrics.match_trajectories` (frame ids, or timestamps), as ``movo eval``
    pairs them. Rotation angles are the SO(3)-log angle of the nearest
    rotation (evo with SciPy >= 1.15), robust at small angles; the inverse is the rigid (transposed)
    inverse, as evo's.

    Args:
        gt: (N, 4, 4) ground truth (numpy or torch), or a :class:`~movo.metrics.Trajectory`.
        pred: (N, 4, 4) estimate, or a :class:`~movo.metrics.Trajectory` (then both are).
        align: ``"none"``, ``"origin"``, ``"se3"``, ``"sim3"`` or ``"scale"``.
        max_difference: timestamp tolerance (s) for trajectories with timestamps; ``None`` is the
            association's default (0.02 s unique, 0.01 s evo).
        association: ``"unique"`` (TUM ``associate.py``) or ``"evo"``, see
            :func:`~movo.metrics.associate_timestamps`.

    Returns:
        :class:`AbsoluteTrajectoryError`; ``.rmse`` is the ATE in metres.

    Example:
        >>> g = np.eye(4)[None].repeat(4, 0); g[:, 0, 3] = [0.0, 1, 2, 4]; g[:, 1, 3] = [0.0, 1, 0, 1]
        >>> p = g.copy(); p[:, :3, 3] = 0.5 * g[:, :3, 3] + 3.0  # half scale, shifted
        >>> round(ate(g, p, align="sim3").rmse, 12), round(ate(g, p, align="sim3").scale, 12)
        (0.0, 2.0)
    """
    gt, pred, _, matching = pair_inputs(gt, pred, max_difference=max_difference, association=association)
    gt = as_poses(gt, "gt")
    pred = as_poses(pred, "pred")
    aligned, transform, scale = _align(gt, pred, align)
    difference = aligned[:, :3, 3] - gt[:, :3, 3]
    translation_errors = np.sqrt(np.sum(difference**2, axis=1))
    return AbsoluteTrajectoryError(
        translation=ErrorStatistics.from_errors(translation_errors),
        translation_errors=translation_errors,
        align=align,
        transform=transform,
        scale=scale,
        aligned=aligned,
        gt=gt,
        matching=matching,
    )


def _relative(poses: np.ndarray, i: np.ndarray, j: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotation and translation of ``inv(T_i) T_j`` with the rigid inverse."""
    rotation_i_t = np.swapaxes(poses[i, :3, :3], 1, 2)
    rotation = rotation_i_t @ poses[j, :3, :3]
    translation = np.einsum("nij,nj->ni", rotation_i_t, poses[j, :3, 3] - poses[i, :3, 3])
    return rotation, translation


def _path_steps(positions: np.ndarray) -> np.ndarray:
    step = positions[1:] - positions[:-1]
    return np.sqrt(np.sum(step**2, axis=1))


def rpe_pairs(
    poses: Any,
    delta: float = 1,
    unit: str = "frames",
    all_pairs: bool = False,
    rel_delta_tol: float = 0.1,
    *,
    timestamps: Any = None,
) -> np.ndarray:
    """Index pairs (i, j) of evo's RPE (``filters.filter_pairs_by_index`` / ``filter_pairs_by_path``), or of
    TUM's ``evaluate_rpe.py`` for a delta in seconds.

    - frames, consecutive: ``i = 0, δ, 2δ, ...`` and ``j`` the next one.
    - frames, all pairs: ``(i, i + δ)`` for every i.
    - metres, consecutive: a new pair end is the first frame where the path travelled since the last end
      reaches ``δ`` (``>=``); pairs join consecutive ends, starting at frame 0.
    - metres, all pairs: for every i, the j > i whose path distance from i is nearest to ``δ`` (first on
      ties), kept when within ``rel_delta_tol · δ``.
    - seconds (TUM ``evaluate_rpe.py --fixed_delta --delta_unit s``; evo has no time unit): for every i,
      the j whose timestamp is nearest to ``t_i + δ`` (the earlier of two equally near), and the pair is
      dropped when j is the last pose, as TUM's script drops it (which also drops pairs that would run
      past the end). Pairs start at every frame, with or without ``all_pairs``, as TUM's do.

    Args:
        poses: (N, 4, 4) the trajectory whose path defines the pairs.
        delta: frames (integer), metres or seconds.
        unit: ``"frames"``, ``"m"`` or ``"s"``.
        all_pairs: every start frame instead of consecutive pairs (seconds: always every start frame).
        rel_delta_tol: relative tolerance of the all-pairs metre rule (evo's ``--delta_tol``).
        timestamps: (N,) non-decreasing seconds of the poses; needed for ``unit="s"`` only.

    Returns:
        (K, 2) int64.

    Example:
        >>> poses = np.eye(4)[None].repeat(5, 0)
        >>> rpe_pairs(poses, 1.0, "s", timestamps=[0.0, 0.4, 0.9, 1.5, 2.0]).tolist()  # last pose: dropped
        [[0, 2], [1, 3]]
    """
    poses = as_poses(poses)
    n = len(poses)
    if unit == "s":
        return _pairs_by_time(n, delta, timestamps)
    if timestamps is not None:
        raise ValueError(f"timestamps are for unit='s'; unit {unit!r} pairs poses by index or path")
    if unit == "frames":
        if delta != int(delta) or delta < 1:
            raise ValueError(f"delta must be a positive integer for unit='frames', got {delta}")
        delta = int(delta)
        if all_pairs:
            first = np.arange(max(n - delta, 0))
            return np.stack([first, first + delta], axis=1)
        ids = np.arange(0, n, delta)
        return np.stack([ids[:-1], ids[1:]], axis=1)
    if unit not in ("m", "meters", "metres"):
        raise ValueError(f"unit must be 'frames', 'm' or 's', got {unit!r}")
    if not delta > 0:
        raise ValueError(f"delta must be positive, got {delta}")
    steps = _path_steps(poses[:, :3, 3])
    distance = np.concatenate([[0.0], np.cumsum(steps)])
    if not all_pairs:
        # evo accumulates the step lengths since the last pair end and starts again from 0 there; the
        # global cumulative distance only guesses how far to look, the running sum decides.
        ids = [0]
        last = 0
        while last < n - 1:
            guess = int(np.searchsorted(distance, distance[last] + delta, side="left"))
            width = max(guess - last + 2, 16)
            while True:
                running = np.cumsum(steps[last : last + width])
                hit = np.flatnonzero(running >= delta)
                if hit.size or last + width >= n - 1:
                    break
                width *= 2
            if not hit.size:
                break
            last = last + int(hit[0]) + 1
            ids.append(last)
        ids = np.asarray(ids, dtype=np.int64)
        return np.stack([ids[:-1], ids[1:]], axis=1)
    tol = delta * rel_delta_tol
    first = np.arange(n - 1)
    target = distance[first] + delta
    k_hi = np.searchsorted(distance, target, side="left")
    candidates = []
    for offset in (-2, -1, 0, 1):
        k = np.clip(k_hi + offset, first + 1, n - 1)
        # the first frame of a zero-motion run, as argmin returns the first of equal values
        k = np.maximum(np.searchsorted(distance, distance[k], side="left"), first + 1)
        candidates.append(k)
    candidates = np.stack(candidates, axis=1)
    error = np.abs((distance[candidates] - distance[first][:, None]) - delta)
    best_error = error.min(axis=1)
    best = np.where(error == best_error[:, None], candidates, np.iinfo(np.int64).max).min(axis=1)
    keep = best_error <= tol
    return np.stack([first[keep], best[keep]], axis=1)


def _pairs_by_time(n: int, delta: float, timestamps: Any) -> np.ndarray:
    """TUM ``evaluate_rpe.py``'s fixed-delta pairs in seconds (see :func:`rpe_pairs`)."""
    if timestamps is None:
        raise ValueError("unit='s' pairs poses by time: pass their timestamps")
    stamps = np.asarray(timestamps, dtype=np.float64).reshape(-1)
    if stamps.shape != (n,):
        raise ValueError(f"{stamps.size} timestamps for {n} poses")
    if not np.all(np.isfinite(stamps)) or np.any(np.diff(stamps) < 0):
        raise ValueError("timestamps must be finite and non-decreasing")
    if not delta > 0:
        raise ValueError(f"delta must be positive, got {delta}")
    if n == 0:
        return np.zeros((0, 2), dtype=np.int64)
    target = stamps + delta
    above = np.minimum(np.searchsorted(stamps, target, side="left"), n - 1)  # first stamp >= target
    below = np.maximum(above - 1, 0)
    nearest = np.where(np.abs(stamps[above] - target) < np.abs(stamps[below] - target), above, below)
    first = np.arange(n)
    keep = nearest != n - 1
    return np.stack([first[keep], nearest[keep]], axis=1).astype(np.int64)


@dataclass(repr=False)
class RelativePoseError(_RotationStatistics):
    """Result of :func:`rpe`.

    Attributes:
        translation: statistics of ``|t_E|`` (m).
        translation_errors: (K,) per pair (m).
        rotation_matrices: (K, 3, 3) ``R_E`` per pair.
        rotation_errors: (K,) angle of ``R_E`` per pair (deg), computed when first read.
        rotation: statistics of the rotation errors (deg), computed when first read.
        pairs: (K, 2) index pairs (i, j).
        delta: the pair distance.
        unit: ``"frames"``, ``"m"`` or ``"s"``.
        all_pairs: whether every start frame was used.
        align: the alignment applied before.
        scale: the alignment's scale.
        matching: how the poses were paired, when the inputs were trajectories (``None`` for arrays).
    """

    translation: ErrorStatistics
    translation_errors: np.ndarray
    rotation_matrices: np.ndarray
    pairs: np.ndarray
    delta: float
    unit: str
    all_pairs: bool
    align: str
    scale: float
    matching: Matching | None = None

    def __repr__(self) -> str:
        t = self.translation
        pairs = "all pairs" if self.all_pairs or self.unit == "s" else "consecutive"
        return (
            f"RelativePoseError(translation rmse={t.rmse:.6g} m, mean={t.mean:.6g} m, n={t.n}, "
            f"delta={self.delta:g} {self.unit} ({pairs}), align={self.align!r}, scale={self.scale:.9g}, "
            f"per-pair arrays {self.translation_errors.shape})"
        )

    @cached_property
    def rotation_errors(self) -> np.ndarray:
        return np.degrees(rotation_angle(self.rotation_matrices, "log"))


def rpe(
    gt: Any,
    pred: Any,
    delta: float = 1,
    unit: str = "frames",
    *,
    all_pairs: bool = False,
    align: str = "none",
    pairs_from: str = "pred",
    rel_delta_tol: float = 0.1,
    max_difference: float | None = None,
    association: str = "unique",
    timestamps: Any = None,
) -> RelativePoseError:
    """Relative pose error as evo's ``evo_rpe`` (Sturm et al. 2012, the TUM ``evaluate_rpe`` error).

    For each pair (i, j) of :func:`rpe_pairs` (evo's pairing rule, computed by default on the estimate's
    path as evo does; for ``unit="s"`` TUM ``evaluate_rpe.py``'s pairs one ``delta`` apart in time, on the
    estimate's timestamps), ``E = inv(inv(G_i) G_j) inv(P_i) P_j``; the translation error is ``|t_E|`` (m),
    the rotation error the angle of ``R_E`` (deg): per ``delta`` seconds for ``unit="s"``, so m/s and deg/s
    at ``delta=1``, the drift figures TUM RGB-D papers publish. With ``align``, the estimate is first
    aligned as in :func:`ate` (only the scale matters for RPE).

    **Convention:** poses ``T_w_c`` matched row by row (two :class:`~movo.metrics.Trajectory` objects are
    paired first, as in :func:`ate`). Inverses are rigid (transposed rotation), as in
    evo; the angle is the SO(3)-log angle of the nearest rotation (evo with SciPy >= 1.15), not the
    clamped arccos: on 7-digit KITTI rotations the mean 1-frame angle of the two differs by about 2 %.

    Args:
        gt: (N, 4, 4) ground truth, or a :class:`~movo.metrics.Trajectory`.
        pred: (N, 4, 4) estimate, or a :class:`~movo.metrics.Trajectory` (then both are).
        delta: pair distance in frames, metres or seconds.
        unit: ``"frames"``, ``"m"`` or ``"s"``.
        all_pairs: use every start frame (evo ``--all_pairs``); seconds always do.
        align: ``"none"``, ``"origin"``, ``"se3"``, ``"sim3"`` or ``"scale"``.
        pairs_from: ``"pred"`` (evo's default) or ``"gt"`` (evo ``--pairs_from_reference``): whose path
            defines metre-based pairs.
        rel_delta_tol: relative tolerance of all-pairs metre pairs.
        max_difference: timestamp tolerance (s) for trajectories, as in :func:`ate`.
        association: ``"unique"`` or ``"evo"``, as in :func:`ate`.
        timestamps: (N,) seconds of the rows, for ``unit="s"`` with pose arrays; trajectories give
            their matched estimated timestamps (an explicit value is then an error).

    Returns:
        :class:`RelativePoseError`.

    Example:
        >>> g = np.eye(4)[None].repeat(5, 0); g[:, 2, 3] = np.arange(5.0)
        >>> p = g.copy(); p[:, 2, 3] *= 1.1  # 10 % too long: 0.1 m per frame
        >>> r = rpe(g, p, delta=1)
        >>> r.translation.n, round(r.translation.mean, 12), r.rotation.max
        (4, 0.1, 0.0)
    """
    trajectory = pred if isinstance(pred, Trajectory) else None
    gt, pred, _, matching = pair_inputs(gt, pred, max_difference=max_difference, association=association)
    if trajectory is not None and unit == "s":
        if timestamps is not None:
            raise ValueError("timestamps= is for pose arrays; trajectories carry their own")
        if trajectory.timestamps is None:
            raise ValueError(f"unit='s' needs timestamps; {trajectory.path} has frame ids (KITTI)")
        timestamps = trajectory.timestamps[matching.pred_index]
    gt = as_poses(gt, "gt")
    pred = as_poses(pred, "pred")
    if pairs_from not in ("pred", "gt"):
        raise ValueError(f"pairs_from must be 'pred' or 'gt', got {pairs_from!r}")
    aligned, _, scale = _align(gt, pred, align)
    pairs = rpe_pairs(
        aligned if pairs_from == "pred" else gt,
        delta,
        unit,
        all_pairs,
        rel_delta_tol,
        timestamps=timestamps,
    )
    i, j = pairs[:, 0], pairs[:, 1]
    # E = inv(dG) dP with dX = inv(X_i) X_j, all inverses rigid (transposed rotations), on 3x3 blocks
    rotation_gt_rel, translation_gt_rel = _relative(gt, i, j)
    rotation_pred_rel, translation_pred_rel = _relative(aligned, i, j)
    rotation_gt_rel_t = np.swapaxes(rotation_gt_rel, 1, 2)
    error_t = np.einsum("nij,nj->ni", rotation_gt_rel_t, translation_pred_rel - translation_gt_rel)
    translation_errors = np.sqrt(np.sum(error_t**2, axis=1))
    return RelativePoseError(
        translation=ErrorStatistics.from_errors(translation_errors),
        translation_errors=translation_errors,
        rotation_matrices=rotation_gt_rel_t @ rotation_pred_rel,
        pairs=pairs,
        delta=delta,
        unit=unit if unit in ("frames", "s") else "m",
        all_pairs=all_pairs,
        align=align,
        scale=scale,
        matching=matching,
    )
