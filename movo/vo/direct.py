"""The ``direct`` pose method: a flow solve as the start, direct RGB-D alignment against a keyframe.

Chaining frame-to-frame estimates accumulates every pair's error; a flow-based solve also inherits the
flow's biases. :class:`DirectMethod` starts each pair at the flow solve (:class:`LeastSquaresMethod`,
robust to large motion), aligns frame t with frame t+1 directly on intensities and depth
(:func:`movo.geometry.align_rgbd`), and aligns the *keyframe* with frame t+1 from there; the two
estimates of frame t+1's pose in the keyframe are fused by their information. While the keyframe is in
view the pose of every frame is so measured against the same reference (DVO's keyframe tracking). A new
keyframe is taken when the motion since the keyframe exceeds a rotation or a baseline relative to the
scene depth, or when the keyframe alignment fails (too few inlier pixels, or a result far from its
start): then the pair's own alignment is used. A pair whose start cannot be computed (too few pixels
with flow and depth) starts at the previous pair's motion (constant velocity). A new keyframe is also
aligned against the nearest earlier keyframes that still overlap it (``REVISIT_DISTANCE``, at most
``REVISIT_COUNT``), and the estimates of its pose are fused: the earlier keyframes' poses carry less of
the drift (a window of
keyframes in which the earlier poses stay fixed; no joint optimisation). Every alignment estimates a
gain and a bias between the two frames' intensities with the pose (``brightness``: auto exposure turns
into apparent motion otherwise). These events are counted in :attr:`DirectMethod.events`.

The thresholds (``KEYFRAME_ANGLE``, ``KEYFRAME_BASELINE``, ``MIN_INLIER_FRACTION``, ``MAX_CORRECTION``,
``REVISIT_DISTANCE``), the fusion, the brightness estimation (on for sensor depth, off for stereo
depth), the schedules (``STEREO_SETTINGS``, ``PAIR_ITERATIONS``,
``REVISIT_ITERATIONS``) and the alignment's defaults were chosen on synthetic validation sequences
(``SyntheticDataset`` indoor at 240x320, seeds 90000-90002, 10 frames/s, Kinect-like depth noise;
``"handheld"`` at 240x320, the same seeds, 150 frames; outdoor at 96x320, 1.5 m per frame), never on
the real frames that docs/odometry.md reports.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import torch

from movo.geometry import inverse_pose
from movo.geometry.direct import _grey, align_rgbd
from movo.geometry.pose_solver import _se3_exp, _se3_log_one
from movo.vo.methods import LeastSquaresMethod

__all__ = [
    "KEYFRAME_ANGLE",
    "KEYFRAME_BASELINE",
    "KEYFRAME_INTERVAL",
    "MAX_CORRECTION",
    "MIN_INLIER_FRACTION",
    "PAIR_ITERATIONS",
    "REVISIT_COUNT",
    "REVISIT_DISTANCE",
    "REVISIT_ITERATIONS",
    "START_SETTINGS",
    "STEREO_SETTINGS",
    "STEREO_START_SETTINGS",
    "DirectMethod",
]

#: a new keyframe when the rotation since the keyframe exceeds this (degrees).
KEYFRAME_ANGLE = 10.0
#: ... or when the translation since the keyframe exceeds this fraction of its median depth.
KEYFRAME_BASELINE = 0.1
#: a keyframe alignment with fewer inlier pixels than this share of the keyframe's has failed.
MIN_INLIER_FRACTION = 0.5
#: the settings of the start (:class:`LeastSquaresMethod`): the alignment refines it, so a coarser
#: solve does (the same accuracy on the validation sequences at a tenth of the solve's cost: 1000 and
#: 3000 pixels gave the same ATE to 1e-5 m on the hand-held and indoor ones).
START_SETTINGS = {"max_pixels": 1000, "tolerance": 1e-5}
#: ... and for stereo depth (driving), where the start's precision shows: with 1000 pixels the driving
#: validation sequences' ATE was 3 % higher.
STEREO_START_SETTINGS = {"max_pixels": 3000, "tolerance": 1e-5}
#: the settings of :class:`DirectMethod` for stereo depth (driving: larger motions between frames): a
#: 4-level pyramid with more Gauss-Newton steps per level (coarse to fine; sensor and file depth use
#: :func:`movo.geometry.align_rgbd`'s 3 levels and (5, 3, 2)), no revisits, no brightness estimation.
STEREO_SETTINGS: dict[str, Any] = {
    "levels": 4,
    "iterations": (10, 10, 6, 3),
    "revisit": False,
    "pair_iterations": None,
    "brightness": False,
}
#: every this many frames a keyframe is forced, so that a resumed run can rebuild its state by
#: recomputing at most this many pairs (and equal an uninterrupted run); the earlier keyframes that
#: revisits look for are forgotten there (on the validation sequences a reset every 100 frames raised the
#: ATE by 13 %; 300 bounds a resume's recomputation to about 20 s at 240x320 and the keyframes kept).
KEYFRAME_INTERVAL = 300
#: a new keyframe is also aligned against the nearest earlier keyframes (since the last forced one) that are
#: at most this far from it, in units of the keyframe thresholds (``DirectMethod(revisit=True)``).
REVISIT_DISTANCE = 3.0
#: ... and against at most this many of them, the nearest first, each estimate fused in turn.
REVISIT_COUNT = 3
#: Gauss-Newton steps per level of a pair's own alignment where the keyframe's alignment follows and
#: refines it (``DirectMethod(pair_iterations=)``): as accurate as the full schedule on the validation
#: sequences, and what pays for the revisits.
PAIR_ITERATIONS = (2, 2, 1)
#: Gauss-Newton steps per level of that alignment: it starts close (from the tracked pose), so the
#: coarsest level is skipped (as accurate as the full schedule on the validation sequences, a third of it).
REVISIT_ITERATIONS = (0, 2, 1)
#: an alignment that moves the pose further from its start than this (degrees; metres per metre of
#: median depth, or the start's own translation if larger) has diverged: the start is kept instead.
MAX_CORRECTION = (5.0, 0.05)


def _angle_deg(T: torch.Tensor) -> float:
    cosine = (float(torch.diagonal(T[:3, :3]).sum()) - 1.0) / 2.0
    return math.degrees(math.acos(max(-1.0, min(1.0, cosine))))


def _fuse(
    T_a: torch.Tensor, information_a: torch.Tensor, T_b: torch.Tensor, information_b: torch.Tensor
) -> torch.Tensor:
    """The information-weighted mean of two estimates of one pose (1, 4, 4), one Gauss-Newton step from
    ``T_b`` in the alignments' parametrisation (left se(3) increments of the inverse pose)."""
    G_a, G_b = inverse_pose(T_a), inverse_pose(T_b)
    difference = _se3_log_one(G_a @ inverse_pose(G_b))  # G_a = exp(difference) G_b
    total = information_a[0] + information_b[0]
    step, status = torch.linalg.solve_ex(total, information_a[0] @ difference)
    if int(status) != 0 or not bool(torch.isfinite(step).all()):
        return T_b
    return inverse_pose(_se3_exp(step[None]) @ G_b)


def _rigid(T: torch.Tensor) -> torch.Tensor:
    """``T`` (1, 4, 4) with its rotation projected onto SO(3) (the nearest rotation, by SVD): products of
    poses chained over many keyframes and their inverses (by transpose) would otherwise drift from it."""
    U, _, Vh = torch.linalg.svd(T[:, :3, :3])
    out = T.clone()
    out[:, :3, :3] = U @ Vh
    return out


def _check_alignment(settings: Mapping[str, Any]) -> None:
    """Raise :func:`~movo.geometry.direct.align_rgbd`'s own error for bad settings (on a 2x2 pair)."""
    zeros = torch.zeros(1, 1, 2, 2)
    align_rgbd(zeros, zeros, zeros, torch.eye(3)[None], **settings)


def _median_depth(depth: torch.Tensor) -> float:
    d = depth[torch.isfinite(depth) & (depth > 0)]
    return float(d.median()) if d.numel() else math.inf


class DirectMethod:
    """Flow solve, then direct RGB-D alignment (photometric + depth) against a keyframe.

    **Convention:** a method of :func:`movo.vo.relative_poses`: pairs need ``image``, ``image_next``,
    ``depth``, ``depth_next``, ``camera_matrix`` and (for the start) ``flow``; it is stateful (the
    keyframe) and processes the pairs of a batch in order, one at a time, so its poses do not depend on
    the batch size. A pair whose ``frame`` does not follow the previous one starts a new keyframe (a new
    sequence, or a gap). Keyframes are forced every ``KEYFRAME_INTERVAL`` (300) frames; a resumed run
    recomputes the pairs since the last forced keyframe (:meth:`resume_frame`) and so equals an
    uninterrupted run.

    Args:
        start: the method that gives each pair's starting pose (default: :class:`LeastSquaresMethod`
            with ``START_SETTINGS``).
        keyframes: track against keyframes (``False``: each pair on its own, frame t against t+1).
        keyframe_angle: rotation (deg) since the keyframe that triggers a new one.
        keyframe_baseline: translation since the keyframe, as a fraction of its median depth, that
            triggers a new one.
        min_inlier_fraction: below it a keyframe alignment counts as failed.
        keyframe_interval: frames between two forced keyframes.
        fuse: with keyframes, also align each pair on its own and fuse the two estimates of frame t+1's
            pose in the keyframe by their information (``False``: the keyframe's alignment alone).
        revisit: with keyframes, align each new keyframe also against the nearest earlier keyframes
            within ``REVISIT_DISTANCE`` (since the last forced keyframe; at most ``REVISIT_COUNT``) and
            fuse those estimates of its pose by their information (a window of keyframes whose earlier
            poses stay fixed).
        pair_iterations: with fusion, Gauss-Newton steps per level of the pair's own alignment where the
            keyframe's alignment follows it (``None``: the alignment's ``iterations``).
        brightness: estimate a gain and bias between the intensities of the frames of every alignment
            (:func:`movo.geometry.align_rgbd`'s ``brightness``: cameras with auto exposure).
        **alignment: settings of :func:`movo.geometry.align_rgbd` (``levels``, ``iterations``,
            ``geometric_weight``, ``max_pixels``, ...).

    Example:
        >>> from movo.data import SyntheticDataset
        >>> import movo
        >>> ds = SyntheticDataset("indoor", sequence_length=4, image_size=(48, 64))
        >>> trajectory = movo.odometry(ds, DirectMethod(), flow=None)
        >>> bool(abs(trajectory.poses - ds.trajectory(ds.sequences[0])).max() < 1e-2)
        True
    """

    name = "direct"
    needs_depth = True
    image_size: tuple[int, int] | None = None  # runs at any size

    def __init__(
        self,
        start: Any = None,
        *,
        keyframes: bool = True,
        keyframe_angle: float = KEYFRAME_ANGLE,
        keyframe_baseline: float = KEYFRAME_BASELINE,
        min_inlier_fraction: float = MIN_INLIER_FRACTION,
        keyframe_interval: int = KEYFRAME_INTERVAL,
        fuse: bool = True,
        revisit: bool = True,
        pair_iterations: Any = PAIR_ITERATIONS,
        brightness: bool = True,
        **alignment: Any,
    ) -> None:
        for name, value in (("keyframe_angle", keyframe_angle), ("keyframe_baseline", keyframe_baseline)):
            if not value > 0:
                raise ValueError(f"{name} must be positive, got {value!r}")
        if not 0 <= min_inlier_fraction <= 1:
            raise ValueError(f"min_inlier_fraction must be in [0, 1], got {min_inlier_fraction!r}")
        if not isinstance(keyframe_interval, int) or keyframe_interval < 1:
            raise ValueError(f"keyframe_interval must be a positive integer, got {keyframe_interval!r}")
        self.start = LeastSquaresMethod(**START_SETTINGS) if start is None else start
        self.keyframes = bool(keyframes)
        self.keyframe_angle = float(keyframe_angle)
        self.keyframe_baseline = float(keyframe_baseline)
        self.min_inlier_fraction = float(min_inlier_fraction)
        self.keyframe_interval = int(keyframe_interval)
        self.fuse = bool(fuse)
        self.revisit = bool(revisit)
        if isinstance(pair_iterations, (list, tuple)):
            pair_iterations = tuple(pair_iterations)
        self.pair_iterations = pair_iterations
        alignment = {**alignment, "brightness": bool(brightness)}
        # validated now, with the alignment's own errors
        _check_alignment({**alignment, "iterations": 0})
        if pair_iterations is not None:
            try:
                _check_alignment({**alignment, "iterations": pair_iterations})
            except (TypeError, ValueError) as error:
                raise ValueError(f"pair_iterations: {error}") from None
        self.alignment = dict(alignment)
        self.events = {
            "keyframes": 0,
            "failed_keyframe_alignments": 0,
            "implausible_alignments": 0,
            "constant_velocity_starts": 0,
            "revisits": 0,
        }
        # the keyframe: image, depth, median depth, its frame, and T_kf_t (the pose of the latest frame in it)
        self._keyframe: tuple[torch.Tensor, torch.Tensor, float, int | None, torch.Tensor] | None = None
        # the pyramids of the keyframe (every pair) and of frame t+1 (both alignments of a pair)
        self._frame_cache: dict = {}
        self._last_frame: int | None = None
        # the keyframes left since the last forced one: (image, depth, median depth, T_w_kf), and the
        # pose of the current keyframe in the frame of that forced one
        self._past: list[tuple[torch.Tensor, torch.Tensor, float, torch.Tensor]] = []
        self._T_w_kf = torch.eye(4, dtype=torch.float64)[None]
        self._information: torch.Tensor | None = None  # of the latest estimate of frame t+1's pose
        self._last_T_rel = torch.eye(4, dtype=torch.float64)[None]
        self._previous: tuple[torch.Tensor, torch.Tensor] | None = None  # the last pair's frame t+1

    # -- resuming ----------------------------------------------------------------------------------
    def resume_frame(self, done: int) -> int:
        """The frame from which a run that has ``done`` pairs must recompute to rebuild its state."""
        if not self.keyframes:
            return done
        return (done // self.keyframe_interval) * self.keyframe_interval

    # -- estimation --------------------------------------------------------------------------------
    def _align(self, image, depth, image_next, depth_next, camera_matrix, initial, **override):
        return align_rgbd(
            image,
            image_next,
            depth,
            camera_matrix,
            depth_next=depth_next,
            initial_T_rel=initial,
            frame_cache=self._frame_cache,
            **{**self.alignment, **override},
        )

    def _new_keyframe(self, image: torch.Tensor, depth: torch.Tensor, frame: int | None) -> None:
        self._keyframe = (image, depth, _median_depth(depth), frame, torch.eye(4, dtype=torch.float64)[None])
        self.events["keyframes"] += 1

    def _start(self, pair: Mapping[str, Any]) -> torch.Tensor:
        T = self.start(pair).detach().double()
        if not bool(torch.isfinite(T).all()) or torch.equal(
            T, torch.eye(4, dtype=T.dtype)[None].expand_as(T)
        ):
            # the start returns the identity exactly when it cannot solve (too few usable pixels)
            self.events["constant_velocity_starts"] += 1
            return self._last_T_rel.clone()
        return T

    def _plausible(self, T_rel: torch.Tensor, start: torch.Tensor, median_depth: float) -> bool:
        """Whether an alignment stayed near its start: the refinement corrects a start's error, it does
        not find another motion (a diverged alignment can keep many pixels as inliers)."""
        if not bool(torch.isfinite(T_rel).all()):
            return False
        change = (inverse_pose(start) @ T_rel)[0]
        scale = max(float(start[0, :3, 3].norm()), MAX_CORRECTION[1] * median_depth)
        return _angle_deg(change) <= MAX_CORRECTION[0] and float(change[:3, 3].norm()) <= scale

    def _distance(self, T_kf_t: torch.Tensor, median_depth: float | None = None) -> float:
        """How far a pose is from a keyframe (default: the current one), in units of the thresholds (> 1:
        a new keyframe)."""
        T = T_kf_t[0]
        median = self._keyframe[2] if median_depth is None else median_depth
        return max(
            _angle_deg(T) / self.keyframe_angle,
            float(T[:3, 3].norm()) / median / self.keyframe_baseline,
        )

    def _revisited(self, pair: Mapping[str, Any], T_w_next: torch.Tensor) -> torch.Tensor | None:
        """Frame t+1's pose ``T_w_next`` fused with its measurements against the nearest earlier keyframes
        that still overlap it (a place seen before: its pose carries less drift); ``None`` where there is
        none or every such alignment fails."""
        if not self._past:
            return None
        distances = [self._distance(inverse_pose(T_w) @ T_w_next, median) for _, _, median, T_w in self._past]
        order = sorted(range(len(distances)), key=distances.__getitem__)
        fused, information = None, self._information
        for nearest in [i for i in order if distances[i] <= REVISIT_DISTANCE][:REVISIT_COUNT]:
            image, depth, median, T_w = self._past[nearest]
            current = T_w_next if fused is None else fused
            start = inverse_pose(T_w) @ current
            aligned = self._align(
                image,
                depth,
                pair["image_next"],
                pair["depth_next"],
                pair["camera_matrix"],
                start,
                iterations=REVISIT_ITERATIONS,
            )
            if float(aligned.inlier_fraction[0]) < self.min_inlier_fraction or not self._plausible(
                aligned.T_rel, start, median
            ):
                continue
            self.events["revisits"] += 1
            fused = _rigid(_fuse(current, information, T_w @ aligned.T_rel, aligned.information))
            information = information + aligned.information
        return fused

    def _pair(
        self, pair: Mapping[str, Any], start: torch.Tensor, median_depth: float, **override: Any
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Frame t against t+1 from the start, and the alignment's information; the start itself (and no
        information) where the alignment is implausible."""
        alignment = self._align(
            pair["image"],
            pair["depth"],
            pair["image_next"],
            pair.get("depth_next"),
            pair["camera_matrix"],
            start,
            **override,
        )
        if not self._plausible(alignment.T_rel, start, median_depth):
            self.events["implausible_alignments"] += 1
            return start, torch.zeros_like(alignment.information)
        return alignment.T_rel, alignment.information

    def _one(self, pair: Mapping[str, Any]) -> torch.Tensor:
        frame = int(pair["frame"][0]) if "frame" in pair else None
        follows = frame is not None and self._last_frame is not None and frame == self._last_frame + 1
        if follows and self._previous is not None:
            # frame t is the previous pair's frame t+1: its tensors, whose pyramids are cached
            image, depth = self._previous
            if torch.equal(pair["image"], image) and torch.equal(pair["depth"], depth):
                pair = {**pair, "image": image, "depth": depth}
        self._previous = (pair["image_next"], pair["depth_next"]) if "depth_next" in pair else None
        forced = self.keyframes and frame is not None and frame % self.keyframe_interval == 0
        if not follows or forced:  # a resumed run starts here with no memory: neither has this one
            self._last_T_rel = torch.eye(4, dtype=torch.float64)[None]
            self._keyframe = None
            self._past = []
            self._T_w_kf = torch.eye(4, dtype=torch.float64)[None]
        if self.keyframes and self._keyframe is None:
            self._new_keyframe(pair["image"], pair["depth"], frame)
        self._last_frame = frame
        depth_next = pair.get("depth_next")
        start = self._start(pair)
        if not self.keyframes:
            T_rel, _ = self._pair(pair, start, _median_depth(pair["depth"]))
            self._last_T_rel = T_rel.detach()
            return T_rel
        # two measurements of frame t+1's pose in the keyframe: the pair's own alignment chained after
        # T_kf_t, and the keyframe's alignment started there; fused by their information (or, without
        # fusion, the keyframe's alignment alone, started from the pair's start)
        image_kf, depth_kf, median_kf, frame_kf, T_kf_t = self._keyframe
        # the keyframe's median depth stands for frame t's: the camera is within 10 % of it from there
        refined = frame_kf != frame and self.pair_iterations is not None  # the keyframe's alignment follows
        override = {"iterations": self.pair_iterations} if refined else {}
        T_pair, information_pair = (
            self._pair(pair, start, median_kf, **override) if self.fuse else (start, None)
        )
        chained = T_kf_t @ T_pair
        if self.fuse and frame_kf == frame:  # the keyframe is frame t: nothing to fuse
            T_kf_next, ok = chained, True
            self._information = information_pair
        else:
            aligned = self._align(
                image_kf, depth_kf, pair["image_next"], depth_next, pair["camera_matrix"], chained
            )
            ok = float(aligned.inlier_fraction[0]) >= self.min_inlier_fraction
            ok = ok and self._plausible(aligned.T_rel, chained, median_kf)
            if ok:
                T_kf_next = aligned.T_rel
                self._information = aligned.information
                if information_pair is not None:
                    T_kf_next = _fuse(chained, information_pair, aligned.T_rel, aligned.information)
                    self._information = information_pair + aligned.information
            else:
                self.events["failed_keyframe_alignments"] += 1
                if not self.fuse:
                    T_pair, _ = self._pair(pair, start, _median_depth(pair["depth"]))
                T_kf_next = T_kf_t @ T_pair
        if not ok:
            self._information = information_pair
        # each pair's alignment starts from the previous pose in the keyframe: without re-orthonormalising,
        # its rounding error would grow with every pair of a long-lived keyframe (about 2.4 times per pair)
        T_kf_next = _rigid(T_kf_next)
        new_keyframe = not ok or self._distance(T_kf_next) > 1
        if new_keyframe:
            T_w_next = _rigid(self._T_w_kf @ T_kf_next)  # the new keyframe's pose
            if self.revisit and depth_next is not None and self._information is not None:
                revisited = self._revisited(pair, T_w_next)
                if revisited is not None:  # measured again against an earlier keyframe
                    T_kf_next, T_w_next = _rigid(inverse_pose(self._T_w_kf) @ revisited), revisited
        T_rel = inverse_pose(T_kf_t) @ T_kf_next
        self._keyframe = (*self._keyframe[:4], T_kf_next)
        if new_keyframe:
            if self.revisit:
                # its grey image only: what the alignment uses of it, a third of the memory of colour
                self._past.append((_grey(image_kf), depth_kf, median_kf, self._T_w_kf))
            self._T_w_kf = T_w_next
            if depth_next is not None:
                self._new_keyframe(pair["image_next"], depth_next, None if frame is None else frame + 1)
            else:
                self._keyframe = None
        self._last_T_rel = T_rel.detach()
        return T_rel

    def __call__(self, batch: Mapping[str, Any]) -> torch.Tensor:
        missing = [k for k in ("image", "image_next", "depth", "camera_matrix") if k not in batch]
        if missing:
            raise KeyError(f"the direct method needs the pair keys {missing}")
        poses = []
        for b in range(batch["image"].shape[0]):
            pair = {k: v[b : b + 1] for k, v in batch.items()}  # tensors and lists alike
            poses.append(self._one(pair))
        return torch.cat(poses)

    def config(self) -> dict[str, Any]:
        return {
            "solver": "movo.geometry.align_rgbd",
            "start": {
                "method": getattr(self.start, "name", type(self.start).__name__),
                **self.start.config(),
            },
            "keyframes": self.keyframes,
            "keyframe_angle": self.keyframe_angle,
            "keyframe_baseline": self.keyframe_baseline,
            "min_inlier_fraction": self.min_inlier_fraction,
            "keyframe_interval": self.keyframe_interval,
            "fuse": self.fuse,
            "revisit": self.revisit,
            "pair_iterations": (list(pair) if isinstance(pair := self.pair_iterations, tuple) else pair),
            "max_correction": list(MAX_CORRECTION),
            "alignment": dict(self.alignment),
        }
