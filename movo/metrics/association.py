"""Pairing the poses of two trajectories: equal frame ids (KITTI) or timestamps (TUM) by one of two rules.

``"unique"`` is the rule of TUM RGB-D's ``associate.py`` (each timestamp used at most once);
``"evo"`` is the nearest-timestamp rule of evo's ``associate_trajectories``, for numbers comparable with
``evo_ape`` / ``evo_rpe`` at their defaults. The metric functions call :func:`match_trajectories` when
they are given :class:`~movo.metrics.Trajectory` objects.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from movo.metrics.trajectory import Trajectory

__all__ = [
    "ASSOCIATIONS",
    "DEFAULT_MAX_DIFFERENCE",
    "Matching",
    "associate_timestamps",
    "match_frames",
    "match_trajectories",
]

#: Timestamp association rules of :func:`associate_timestamps`.
ASSOCIATIONS: tuple[str, ...] = ("unique", "evo")

#: Default largest timestamp difference (s) of each rule: TUM's ``associate.py`` (0.02) and evo's
#: ``--t_max_diff`` (0.01).
DEFAULT_MAX_DIFFERENCE: dict[str, float] = {"unique": 0.02, "evo": 0.01}


@dataclass(repr=False)
class Matching:
    """Rows of two trajectories that belong together.

    Attributes:
        gt_index: (M,) rows of the ground truth.
        pred_index: (M,) rows of the estimate, paired with ``gt_index``.
        num_gt: poses in the ground truth.
        num_pred: poses in the estimate.
        rule: how the pairs were made, for the printed protocol.
    """

    gt_index: np.ndarray
    pred_index: np.ndarray
    num_gt: int
    num_pred: int
    rule: str

    @property
    def num_matched(self) -> int:
        return len(self.gt_index)

    def pairs(self) -> list[tuple[int, int]]:
        """``[(ground-truth row, estimated row), ...]`` as Python ints, in the matching's order."""
        return list(zip(self.gt_index.tolist(), self.pred_index.tolist(), strict=True))

    def report(self) -> str:
        """One line: how many poses were matched and how many of each side were dropped.

        A row paired more than once (``method="evo"``) counts once as kept.
        """
        dropped_gt = self.num_gt - np.unique(self.gt_index).size
        dropped_pred = self.num_pred - np.unique(self.pred_index).size
        return (
            f"{self.num_matched} poses matched by {self.rule}; dropped {dropped_gt} of {self.num_gt} "
            f"ground-truth and {dropped_pred} of {self.num_pred} estimated poses"
        )

    def __repr__(self) -> str:
        return (
            f"Matching({self.num_matched} pairs of {self.num_gt} ground-truth and {self.num_pred} estimated "
            f"poses, by {self.rule})"
        )


def match_frames(gt_frames: Any, pred_frames: Any) -> Matching:
    """Pair poses with equal frame ids (KITTI).

    Args:
        gt_frames: (N,) integer ids, strictly increasing.
        pred_frames: (M,) integer ids, strictly increasing.

    Returns:
        A :class:`Matching` sorted by frame id.
    """
    gt_frames = np.asarray(gt_frames)
    pred_frames = np.asarray(pred_frames)
    _, gt_index, pred_index = np.intersect1d(gt_frames, pred_frames, return_indices=True)
    return Matching(gt_index, pred_index, len(gt_frames), len(pred_frames), "equal frame ids")


def _associate_unique(a: np.ndarray, b: np.ndarray, max_difference: float) -> tuple[np.ndarray, np.ndarray]:
    """TUM ``associate.py``: candidates ``|a_i - b_j| < max_difference``, closest first, each row once."""
    order_b = np.argsort(b, kind="stable")
    b_sorted = b[order_b]
    lo = np.searchsorted(b_sorted, a - max_difference, side="left")
    hi = np.searchsorted(b_sorted, a + max_difference, side="right")
    counts = hi - lo
    ia = np.repeat(np.arange(len(a)), counts)
    starts = np.repeat(lo, counts)
    within = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
    ib = order_b[starts + within]
    difference = np.abs(a[ia] - b[ib])
    keep = difference < max_difference
    ia, ib, difference = ia[keep], ib[keep], difference[keep]
    order = np.lexsort((ib, ia, difference))
    used_a = np.zeros(len(a), bool)
    used_b = np.zeros(len(b), bool)
    pairs = []
    for k in order:
        i, j = ia[k], ib[k]
        if not used_a[i] and not used_b[j]:
            used_a[i] = used_b[j] = True
            pairs.append((i, j))
    pairs.sort()
    return (np.array([p[0] for p in pairs], dtype=np.int64), np.array([p[1] for p in pairs], dtype=np.int64))


def _nearest_evo(
    driver: np.ndarray, other: np.ndarray, max_difference: float
) -> tuple[np.ndarray, np.ndarray]:
    """For each driver stamp, the row of ``other`` evo's ``matching_time_indices`` picks (see
    :func:`associate_timestamps`); returns ``(driver rows, other rows)`` in driver order."""
    n = len(other)
    if n == 0 or len(driver) == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    if not np.all(np.diff(other) >= 0):
        # unsorted stamps: nearest by exhaustive search, the first row on ties (argmin)
        chosen = np.empty(len(driver), dtype=np.int64)
        chunk = max(1, 2**22 // n)
        for start in range(0, len(driver), chunk):
            block = driver[start : start + chunk]
            chosen[start : start + chunk] = np.argmin(np.abs(other[None, :] - block[:, None]), axis=1)
        keep = np.abs(other[chosen] - driver) <= max_difference
        return np.flatnonzero(keep).astype(np.int64), chosen[keep]
    inside = ~((driver < other[0] - max_difference) | (driver > other[-1] + max_difference))
    upper = np.minimum(np.searchsorted(other, driver, side="right"), n - 1)
    above = other[upper] - driver  # signed: negative past the last stamp
    below = np.where(upper > 0, driver - other[np.maximum(upper - 1, 0)], np.inf)
    take_upper = (above <= max_difference) & (above < below)
    take_lower = ~take_upper & (below <= max_difference) & (below <= above)
    keep = inside & (take_upper | take_lower)
    chosen = np.where(take_upper, upper, upper - 1)
    return np.flatnonzero(keep).astype(np.int64), chosen[keep].astype(np.int64)


def associate_timestamps(
    gt_timestamps: Any,
    pred_timestamps: Any,
    max_difference: float | None = None,
    offset: float = 0.0,
    *,
    method: str = "unique",
) -> Matching:
    """Pair ground-truth and estimated timestamps.

    ``method="unique"`` (default) is the rule of TUM RGB-D's ``associate.py``: every pair (i, j) with
    ``|t_gt_i - (t_pred_j + offset)| < max_difference`` (strictly) is a candidate; candidates are taken in
    order of increasing difference (ties: lower ground-truth row, then lower estimated row) and a
    candidate is kept when neither of its rows is taken yet, so each row is used at most once. The
    result is sorted by ground-truth row. Default ``max_difference`` 0.02 s.

    ``method="evo"`` is evo's ``associate_trajectories`` (``--sync_method nearest_time``, evo 1.38), for
    numbers comparable with ``evo_ape`` / ``evo_rpe``. The side with fewer poses drives (the estimate when
    both have as many); each of its stamps t is paired with one stamp of the other side, whose stamps u
    are first shifted by the offset (estimate stamps ``+ offset``, or ground-truth stamps ``- offset``
    when the estimate drives). With u sorted, let k be the number of stamps ``<= t``, clipped to
    ``len(u) - 1``, ``d_up = u_k - t`` (signed) and ``d_low = t - u_(k-1)`` (``inf`` for k = 0): u_k is
    taken when ``d_up <= max_difference`` and ``d_up < d_low``, else u_(k-1) when
    ``d_low <= max_difference`` and ``d_low <= d_up``; stamps t below ``u_0 - max_difference`` or above
    ``u_last + max_difference`` get no pair. That is the nearest stamp, accepted at a difference *equal*
    to the tolerance; of two stamps equally far on either side the earlier, of repeated stamps equal to t
    the last (but the first of two repeated last stamps). With u not sorted, the nearest stamp is found
    by exhaustive search (the first row on ties), accepted when ``<= max_difference``. Each driving stamp
    is used at most once, but a stamp of the other side can be paired with several: one estimated pose
    can be paired with two ground-truth poses, or the reverse. Pairs come in the driver's order. Default
    ``max_difference`` 0.01 s (evo's ``--t_max_diff``).

    Args:
        gt_timestamps: (N,) seconds.
        pred_timestamps: (M,) seconds.
        max_difference: largest accepted difference (s); ``None`` takes the method's default
            (:data:`DEFAULT_MAX_DIFFERENCE`).
        offset: added to the estimated timestamps.
        method: ``"unique"`` or ``"evo"``.

    Returns:
        A :class:`Matching`.

    Example:
        >>> m = associate_timestamps([0.0, 1.0, 2.0], [0.005, 1.5, 2.01])
        >>> m.gt_index.tolist(), m.pred_index.tolist()
        ([0, 2], [0, 2])
        >>> m = associate_timestamps([1.0, 1.004], [0.5, 1.002, 1.5], method="evo")  # both to 1.002
        >>> m.gt_index.tolist(), m.pred_index.tolist()
        ([0, 1], [1, 1])
    """
    if method not in ASSOCIATIONS:
        raise ValueError(f"method must be one of {ASSOCIATIONS}, got {method!r}")
    if max_difference is None:
        max_difference = DEFAULT_MAX_DIFFERENCE[method]
    if not max_difference >= 0:
        raise ValueError(f"max_difference must be >= 0, got {max_difference}")
    a = np.asarray(gt_timestamps, dtype=np.float64).reshape(-1)
    b = np.asarray(pred_timestamps, dtype=np.float64).reshape(-1)
    if method == "unique":
        gt_index, pred_index = _associate_unique(a, b + offset, max_difference)
        rule = f"timestamps within {max_difference:g} s"
    elif len(b) > len(a):
        gt_index, pred_index = _nearest_evo(a, b + offset, max_difference)
        rule = f"nearest timestamps within {max_difference:g} s (evo)"
    else:
        pred_index, gt_index = _nearest_evo(b, a - offset, max_difference)
        rule = f"nearest timestamps within {max_difference:g} s (evo)"
    return Matching(gt_index, pred_index, len(a), len(b), rule)


def match_trajectories(
    gt: Trajectory, pred: Trajectory, max_difference: float | None = None, *, association: str = "unique"
) -> Matching:
    """Pair two trajectories by frame ids (both KITTI) or timestamps (both TUM).

    Args:
        gt: the ground truth.
        pred: the estimate.
        max_difference: timestamp tolerance (s); ``None`` is the association's default.
        association: ``"unique"`` or ``"evo"`` (see :func:`associate_timestamps`); frame ids are always
            paired by equality.

    Raises:
        ValueError: when one has frame ids and the other timestamps.
    """
    if association not in ASSOCIATIONS:
        raise ValueError(f"association must be one of {ASSOCIATIONS}, got {association!r}")
    if gt.frames is not None and pred.frames is not None:
        return match_frames(gt.frames, pred.frames)
    if gt.timestamps is not None and pred.timestamps is not None:
        return associate_timestamps(gt.timestamps, pred.timestamps, max_difference, method=association)
    raise ValueError(
        f"cannot pair {gt.path} ({gt.format}) with {pred.path} ({pred.format}): "
        "one has frame ids, the other timestamps"
    )
