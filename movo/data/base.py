"""The common machinery of movo's frame-pair datasets: pairs, resizing, optional poses, times and flow.

A reader subclasses :class:`FramePairDataset` and implements a handful of per-frame loaders; the base
class turns them into the sample schema (docs/conventions.md, :mod:`movo.sample`), resizing images, depth
and flow to ``image_size`` with the intrinsics update of :func:`movo.geometry.resize_camera_matrix`.
Ground truth and timestamps are per sequence and optional: a sequence without poses yields samples
without ``T_rel`` / ``pose``, and ``trajectory`` raises :class:`MissingGroundTruthError`.
"""

from __future__ import annotations

import os
from collections import OrderedDict
from collections.abc import Callable
from typing import Any

import numpy as np
import torch
from torch.utils.data import Dataset

from movo._digest import sha256_value
from movo.data.depth_sources import StereoSGBMDepth
from movo.data.flow_estimators import FLOW_ESTIMATORS, build_flow_estimator
from movo.data.io import image_to_tensor
from movo.data.pairs import Pair, make_pairs
from movo.geometry import pose_to_vector, relative_pose, resize_camera_matrix
from movo.geometry._checks import check_image_size
from movo.sample import resize_depth, resize_flow, resize_image, valid_pixels

__all__ = [
    "FramePairDataset",
    "MissingGroundTruthError",
    "StereoFramePairDataset",
    "resolve_flow_estimator",
    "split_depth_argument",
]


class MissingGroundTruthError(ValueError):
    """A sequence has no ground-truth poses (e.g. KITTI 11-21, a recording without ``groundtruth.txt``).

    Example:
        >>> issubclass(MissingGroundTruthError, ValueError)
        True
    """


def resolve_flow_estimator(flow: Any, argument: str = "flow") -> Any:
    """A flow estimator from a name (``"dis"``, ``"tvl1"``, ``"ilk"``, ``"farneback"``), an estimator or None.

    Names go through :func:`movo.data.build_flow_estimator` with its defaults; pass an estimator
    object to set its parameters.

    Raises:
        ValueError: an unknown name (``"files"`` included: readers that have flow files handle it
            before calling this).
        TypeError: neither ``None``, a name nor a callable.

    Example:
        >>> type(resolve_flow_estimator("dis")).__name__
        'OpenCVDISFlow'
    """
    if flow is None:
        return None
    if isinstance(flow, str):
        if flow not in FLOW_ESTIMATORS:
            raise ValueError(
                f"{argument}={flow!r}: not a flow estimator of this reader; give one of "
                f"{sorted(FLOW_ESTIMATORS)}, a flow estimator object or None"
            )
        return build_flow_estimator(flow)
    if not callable(flow):
        raise TypeError(f"{argument} must be a name, a flow estimator or None, got {type(flow).__name__}")
    return flow


def split_depth_argument(depth: Any, modes: tuple[str, ...]) -> tuple[str | None, Any]:
    """A reader's ``depth`` argument as ``(mode, depth source)``: one of ``modes`` or ``None``, or a source.

    Args:
        depth: a mode name, ``None`` (no depth) or a depth source called on each image.
        modes: the names the reader knows (``("auto", "files")``, ``("auto", "files", "stereo")``), all of
            :data:`movo.data.DEPTHS`.

    Raises:
        ValueError: a string that is not one of ``modes``.

    Example:
        >>> split_depth_argument("files", ("auto", "files"))
        ('files', None)
        >>> split_depth_argument(None, ("auto", "files"))
        (None, None)
    """
    if depth is not None and not isinstance(depth, str):
        return None, depth
    if depth is not None and depth not in modes:
        names = ", ".join(repr(mode) for mode in modes)
        raise ValueError(f"depth must be {names}, None or a depth source, got {depth!r}")
    return depth, None


class FramePairDataset(Dataset):
    """Map-style dataset of frame pairs yielding the sample schema.

    Subclasses set ``self._num_frames`` (sequence -> frame count), ``self._poses`` (sequence ->
    ``(N, 4, 4)`` float64 ``T_w_c``, or ``None`` for a sequence without ground truth) and, where the
    source has times, ``self._times`` (sequence -> ``(N,)`` float64 seconds) and, where they check the
    frames' sizes, ``self._sizes`` (sequence -> native ``(H, W)``); they implement
    :meth:`load_image`, :meth:`native_camera_matrix` and, when they have them, :meth:`load_depth` and
    :meth:`load_flow`, then call ``_finish``.

    **Convention:** a sample has ``T_rel`` / ``pose`` only when its sequence has ground truth, and
    ``timestamp`` (0-dim float64, seconds: the time of frame t) only when it has times; absent keys
    are never zero-filled.

    Args:
        image_size: ``(H, W)`` of the samples; ``None`` keeps the native size.
        stride: gap inside a pair (see :func:`movo.data.make_pairs`).
        step: gap between successive pairs.
        flow_estimator: a flow estimator run on the (resized) images of each pair, or its name
            (``"dis"``, ``"tvl1"``, ``"ilk"``, ``"farneback"``: ``resolve_flow_estimator``); ``None``
            leaves ``flow`` to the reader's own files, or absent.
        depth_estimator: a depth source run on each (resized) image, e.g.
            :class:`~movo.data.TorchDepth`; ``None`` leaves ``depth`` to the reader.
    """

    def __init__(
        self,
        image_size: tuple[int, int] | None = None,
        stride: int = 1,
        step: int = 1,
        flow_estimator: Any = None,
        depth_estimator: Any = None,
    ) -> None:
        super().__init__()
        self.image_size = None if image_size is None else check_image_size(image_size)
        self.stride = stride
        self.step = step
        self.flow_estimator = resolve_flow_estimator(flow_estimator)
        self.depth_estimator = depth_estimator
        self._num_frames: dict[str, int] = {}
        self._poses: dict[str, np.ndarray | None] = {}
        self._times: dict[str, np.ndarray | None] = {}
        self._sizes: dict[str, tuple[int, int]] = {}
        self.pairs: list[Pair] = []

    # -- what subclasses provide ------------------------------------------------------------------
    def load_image(self, sequence: str, frame: int) -> np.ndarray:
        """``(H, W, 3)`` uint8 RGB of a frame at native resolution."""
        raise NotImplementedError

    def native_camera_matrix(self, sequence: str) -> np.ndarray:
        """``(3, 3)`` K of the native images of a sequence."""
        raise NotImplementedError

    def native_size(self, sequence: str) -> tuple[int, int]:
        """``(H, W)`` of the native images: the size a reader recorded in ``self._sizes`` when it checked
        the frames, or else that of frame 0 (read once)."""
        if sequence not in self._sizes:
            self._sizes[sequence] = tuple(self.load_image(sequence, 0).shape[:2])
        return self._sizes[sequence]

    def load_depth(self, sequence: str, frame: int) -> torch.Tensor | None:
        """``(1, H, W)`` float32 depth of the reader's own (files, stereo) at the output size, 0 = unknown,
        or ``None`` when the reader has none."""
        return None

    def frame_depth(
        self, sequence: str, frame: int, image: torch.Tensor | None = None
    ) -> torch.Tensor | None:
        """``(1, H, W)`` float32 depth of a frame at the output size, as its samples hold it: the depth
        source's (``depth=`` a callable) on the frame's image (``image``, when already read), else the
        reader's own (:meth:`load_depth`); ``None`` without depth."""
        if self.depth_estimator is None:
            return self.load_depth(sequence, frame)
        return self.depth_estimator(self.image(sequence, frame) if image is None else image).float()

    def load_flow(self, sequence: str, frame: int, frame_next: int) -> tuple[np.ndarray, np.ndarray] | None:
        """Native-resolution forward flow ``(2, H, W)`` and valid ``(H, W)`` of a pair, or ``None``."""
        return None

    def _depth_from_file(
        self,
        sequence: str,
        frame: int,
        path: os.PathLike,
        depth: np.ndarray,
        remap: Callable[[np.ndarray], np.ndarray] | None = None,
    ) -> torch.Tensor:
        """A native depth map read from ``path`` as a sample's ``(1, H, W)`` depth at the output size.

        Checked against the size of the sequence's frames; non-finite and negative values become 0
        (unknown); ``remap`` (e.g. an undistortion, nearest neighbour) runs on the native map; the resize
        is :func:`movo.sample.resize_depth`'s.
        """
        height, width = self.native_size(sequence)
        if depth.shape != (height, width):
            raise ValueError(
                f"{path}: depth of shape {depth.shape} for frame {frame}, its image is {width}x{height} "
                f"(shape {(height, width)})"
            )
        depth = np.nan_to_num(depth.astype(np.float32), nan=0.0, posinf=0.0, neginf=0.0)
        if remap is not None:
            depth = remap(np.ascontiguousarray(depth))
        return resize_depth(torch.from_numpy(depth).clamp_min(0.0)[None], self.output_size(sequence))

    # -- public API ---------------------------------------------------------------------------------
    def _finish(self) -> None:
        for sequence, count in self._num_frames.items():
            poses = self._poses.setdefault(sequence, None)
            if poses is not None and poses.shape != (count, 4, 4):
                raise ValueError(f"sequence {sequence!r}: {count} frames but poses of shape {poses.shape}")
            times = self._times.setdefault(sequence, None)
            if times is not None and times.shape != (count,):
                raise ValueError(
                    f"sequence {sequence!r}: {count} frames but timestamps of shape {times.shape}"
                )
        self.pairs = make_pairs(self._num_frames, stride=self.stride, step=self.step)

    @property
    def sequences(self) -> list[str]:
        """Sequence names, in pair order."""
        return list(self._num_frames)

    def num_frames(self, sequence: str) -> int:
        """Number of frames of a sequence (frame indices run 0 .. N-1)."""
        self._check_sequence(sequence)
        return self._num_frames[sequence]

    def has_ground_truth(self, sequence: str) -> bool:
        """Whether a sequence has ground-truth poses (then its samples have ``T_rel`` and ``pose``)."""
        self._check_sequence(sequence)
        return self._poses.get(sequence) is not None

    def fingerprint(self, sequence: str) -> dict[str, Any]:
        """What an estimate of a sequence depends on in the input, besides the caller's options: the frame
        count, the native intrinsics and a digest of the times. ``movo odometry`` records it and refuses
        to resume a run whose input changed; readers add their calibration and file names.
        """
        times = self._times.get(sequence)
        return {
            "frames": self.num_frames(sequence),
            "camera_matrix": np.asarray(self.native_camera_matrix(sequence), dtype=np.float64).tolist(),
            "times_sha256": None if times is None else sha256_value(times.tolist()),
        }

    def timestamps(self, sequence: str) -> np.ndarray | None:
        """``(N,)`` float64 seconds of every frame of a sequence (a copy), or ``None`` without times."""
        self._check_sequence(sequence)
        times = self._times.get(sequence)
        return None if times is None else times.copy()

    def trajectory(self, sequence: str) -> np.ndarray:
        """Ground-truth ``T_w_c`` of every frame of a sequence, ``(N, 4, 4)`` float64 (a copy).

        Raises:
            MissingGroundTruthError: the sequence has no ground truth.
        """
        return self._ground_truth(sequence).copy()

    def _ground_truth(self, sequence: str) -> np.ndarray:
        self._check_sequence(sequence)
        poses = self._poses.get(sequence)
        if poses is None:
            raise MissingGroundTruthError(
                f"sequence {sequence!r} of this {type(self).__name__} has no ground-truth poses"
            )
        return poses

    def _check_sequence(self, sequence: str) -> None:
        if sequence not in self._num_frames:
            raise KeyError(f"unknown sequence {sequence!r}; this dataset has {self.sequences}")

    def camera_matrix(self, sequence: str) -> torch.Tensor:
        """``(3, 3)`` float32 K of the samples of a sequence (after the resize to ``image_size``)."""
        K = torch.as_tensor(self.native_camera_matrix(sequence), dtype=torch.float64)
        size = self.output_size(sequence)
        height, width = self.native_size(sequence)
        if size != (height, width):
            K = resize_camera_matrix(K, size[1] / width, size[0] / height)
        return K.float()

    def output_size(self, sequence: str) -> tuple[int, int]:
        """``(H, W)`` of the samples of a sequence."""
        return self.image_size if self.image_size is not None else self.native_size(sequence)

    def image(self, sequence: str, frame: int) -> torch.Tensor:
        """``(3, H, W)`` float32 image of a frame at the output size."""
        return resize_image(image_to_tensor(self.load_image(sequence, frame)), self.output_size(sequence))

    def relative_pose(self, sequence: str, frame: int, frame_next: int) -> torch.Tensor:
        """``(4, 4)`` float64 ``T_rel = inv(T_w_t) @ T_w_t+stride``.

        Raises:
            MissingGroundTruthError: the sequence has no ground truth.
        """
        poses = torch.from_numpy(self._ground_truth(sequence))
        return relative_pose(poses[frame], poses[frame_next])

    def __len__(self) -> int:
        return len(self.pairs)

    def __getitem__(self, index: int) -> dict[str, Any]:
        if not -len(self.pairs) <= index < len(self.pairs):
            raise IndexError(f"index {index} out of range for {len(self.pairs)} pairs")
        sequence, frame, frame_next = self.pairs[index]
        return self.make_sample(sequence, frame, frame_next)

    def make_sample(self, sequence: str, frame: int, frame_next: int) -> dict[str, Any]:
        """The sample of any pair of frames of a sequence (not only those in ``pairs``)."""
        self._check_sequence(sequence)
        size = self.output_size(sequence)
        sample: dict[str, Any] = {
            "image": self.image(sequence, frame),
            "image_next": self.image(sequence, frame_next),
            "camera_matrix": self.camera_matrix(sequence),
        }
        T_rel = self.relative_pose(sequence, frame, frame_next) if self.has_ground_truth(sequence) else None
        if T_rel is not None and bool(torch.isfinite(T_rel).all()):  # NaN: a frame without a pose
            sample["T_rel"] = T_rel.float()
            sample["pose"] = pose_to_vector(T_rel).float()
        sample["sequence"] = sequence
        sample["frame"] = int(frame)
        times = self._times.get(sequence)
        if times is not None:
            sample["timestamp"] = torch.tensor(float(times[frame]), dtype=torch.float64)
        depth = self.frame_depth(sequence, frame, sample["image"])
        if depth is not None:
            sample["depth"] = depth
            sample["depth_next"] = self.frame_depth(sequence, frame_next, sample["image_next"])
        flow, valid = self._flow(sample, sequence, frame, frame_next, size)
        if flow is not None:
            sample["flow"] = flow
        if valid is not None:
            sample["valid"] = valid
        return sample

    def _flow(self, sample, sequence, frame, frame_next, size):
        valid = None
        flow = None
        if self.flow_estimator is not None:
            flow = self.flow_estimator(sample["image"], sample["image_next"]).float()
        else:
            loaded = self.load_flow(sequence, frame, frame_next)
            if loaded is not None:
                native, native_valid = loaded
                flow_t = torch.from_numpy(np.ascontiguousarray(native, dtype=np.float32))
                valid_t = torch.from_numpy(np.ascontiguousarray(native_valid))[None]
                flow, valid = resize_flow(flow_t, size, valid_t)
        # invalid flow is NaN in files; the sample keeps finite numbers and says so in ``valid``
        return valid_pixels(flow, sample.get("depth"), valid)


class StereoFramePairDataset(FramePairDataset):
    """A frame-pair dataset whose depth can come from a rectified stereo partner of its camera.

    **Convention:** the depth is the z-depth of the reference (the dataset's) camera, fx·baseline/disparity
    of :class:`~movo.data.depth_sources.StereoSGBMDepth` at the output size; when the reference is the
    right camera of the pair, both images are mirrored so that it becomes a left one. A frame is the second
    frame of one pair and the first of the next: the last few depths are kept, so that sequential access
    runs the matcher once per frame.

    Subclasses record each sequence's depth mode in ``self._depth_mode`` (``"stereo"``, ``"files"`` or
    ``None``) and implement :meth:`stereo_frames` and :meth:`load_depth_file`.

    Args:
        stereo: the matcher to use; by default :meth:`StereoSGBMDepth.for_width` of the output width.
        **kwargs: those of :class:`FramePairDataset`.
    """

    def __init__(self, *args: Any, stereo: StereoSGBMDepth | None = None, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._stereo = stereo
        self._depth_mode: dict[str, str | None] = {}
        self._depth_memo: OrderedDict[tuple[str, int, tuple[int, int]], torch.Tensor] = OrderedDict()

    def depth_mode(self, sequence: str) -> str | None:
        """Where this sequence's depth comes from: ``"stereo"``, ``"files"`` or ``None``."""
        self._check_sequence(sequence)
        return self._depth_mode[sequence]

    def load_depth(self, sequence: str, frame: int) -> torch.Tensor | None:
        mode = self.depth_mode(sequence)
        if mode == "stereo":
            return self.matched_depth(sequence, frame)
        return None if mode is None else self.load_depth_file(sequence, frame)

    def load_depth_file(self, sequence: str, frame: int) -> torch.Tensor:
        """``(1, H, W)`` depth of a frame at the output size from the reader's depth files."""
        raise NotImplementedError

    def stereo_frames(self, sequence: str, frame: int) -> tuple[np.ndarray, np.ndarray, float, bool]:
        """The native ``(H, W, 3)`` uint8 images of the camera and of its partner, the baseline (m), and
        whether the camera is the right one of the pair."""
        raise NotImplementedError

    def stereo_matcher(self, size: tuple[int, int]) -> StereoSGBMDepth:
        """The stereo matcher used for images of ``size`` (the one given, or a default made once)."""
        if self._stereo is None:
            self._stereo = StereoSGBMDepth.for_width(size[1])
        return self._stereo

    def matched_depth(self, sequence: str, frame: int) -> torch.Tensor:
        """``(1, H, W)`` stereo depth of a frame at the output size, 0 where unknown."""
        size = self.output_size(sequence)
        key = (sequence, frame, size)
        if key not in self._depth_memo:
            self._depth_memo[key] = self._match(sequence, frame, size)
            while len(self._depth_memo) > 4:
                self._depth_memo.popitem(last=False)
        return self._depth_memo[key].clone()

    def _match(self, sequence: str, frame: int, size: tuple[int, int]) -> torch.Tensor:
        matcher = self.stereo_matcher(size)
        own, other, baseline, mirrored = self.stereo_frames(sequence, frame)
        own, other = (resize_image(image_to_tensor(image), size) for image in (own, other))
        focal = float(self.camera_matrix(sequence)[0, 0])
        if not mirrored:
            return matcher(own, other, focal_length=focal, baseline=baseline)
        return matcher(own.flip(-1), other.flip(-1), focal_length=focal, baseline=baseline).flip(-1)
