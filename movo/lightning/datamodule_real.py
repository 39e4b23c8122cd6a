"""Data modules over datasets on disk: KITTI odometry, TUM RGB-D, DISCOMAN and a user's frame folders.

:class:`RealDataModule` owns what they share (a root, sequence lists per split, the depth and flow sources,
a ``movo prepare`` cache, frame ranges) and builds every split with :func:`movo.data.sequence_source`, as
``movo prepare`` and ``movo odometry`` do; each subclass only names its source, its defaults and the reader
options it exposes (``data.camera``, ...).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any, ClassVar

import torch
from torch.utils.data import Dataset

from movo.data import (
    KITTI_TRAIN_SEQUENCES,
    KITTI_VAL_SEQUENCES,
    SOURCE_DEPTHS,
    TUM_CAMERAS,
    CachedDataset,
    StereoSGBMDepth,
    build_flow_estimator,
    sequence_name,
    sequence_source,
)
from movo.lightning.datamodule_base import SPLITS, InMemoryDataset, VODataModule

__all__ = ["DiscomanDataModule", "FolderDataModule", "KittiDataModule", "RealDataModule", "TumDataModule"]


class RealDataModule(VODataModule):
    """The shared part of the modules over datasets on disk; a subclass sets ``source``.

    **Convention:** split ``s`` is ``movo.data.sequence_source(source, {"root": root, "sequences":
    <s>_sequences, **options}, depth)``, where the options are ``dataset_kwargs``, the subclass's reader
    options, ``image_size``, ``stride``, the split's ``step`` and the flow source; then read through the
    ``cache`` and cut to ``frames[s]`` when given. A split without sequences has no dataset. Sequence names
    given as integers (YAML reads an unquoted ``00`` as 0) are KITTI's two-digit names
    (:func:`movo.data.sequence_name`). Reader arguments that are options of a module (``depth``,
    ``camera``, ...) may not be repeated in ``dataset_kwargs``.

    Args:
        root: the dataset folder.
        train_sequences, val_sequences, test_sequences: sequence names per split.
        predict_sequences: sequences of ``movo predict`` (default: the test sequences).
        flow: "files" (where the layout has flow files), the name of a ``movo.data.build_flow_estimator``
            estimator ("dis", ...), or ``None`` (no flow, or the dataset's own).
        flow_kwargs: keyword arguments of the estimator.
        depth: a depth of :data:`movo.data.DEPTHS` that the source has (:data:`movo.data.SOURCE_DEPTHS`):
            ``"files"``, ``"stereo"``, ``"auto"`` (the reader's default) or ``None`` (no depth).
        dataset_kwargs: further keyword arguments of the reader.
        cache: a ``movo prepare`` cache folder to read flow (and depth) from, instead of ``flow``.
        frames: ``{split: [first, last]}``: keep the pairs (t, t + stride) of that split with
            ``first <= t`` and ``t + stride <= last`` (frame indices of the reader), e.g. adapt on the
            first frames of a sequence and test on the rest.
        **kwargs: :class:`VODataModule`'s arguments (image_size, stride, batch_size, ...).
    """

    #: the :func:`movo.data.sequence_source` name of this layout (a layout that is none overrides
    #: :meth:`open_reader`).
    source: ClassVar[str] = ""
    #: the dataset's name in error messages.
    dataset_name: ClassVar[str] = ""
    #: whether the layout has flow files (``flow: files``).
    has_flow_files: ClassVar[bool] = False

    def __init__(
        self,
        root: str | Path | None = None,
        train_sequences: Sequence[str | int] = (),
        val_sequences: Sequence[str | int] = (),
        test_sequences: Sequence[str | int] = (),
        predict_sequences: Sequence[str | int] | None = None,
        flow: str | None = None,
        flow_kwargs: dict[str, Any] | None = None,
        depth: str | None = "auto",
        dataset_kwargs: dict[str, Any] | None = None,
        cache: str | None = None,
        frames: dict[str, Sequence[int]] | None = None,
        **kwargs: Any,
    ) -> None:
        super().__init__(**kwargs)
        if flow == "files" and not self.has_flow_files:
            raise ValueError(
                f"data.flow: the {self.dataset_name} layout holds no flow files; "
                "name an estimator ('dis', ...)"
            )
        self.frames = _check_frames(frames)
        if cache is not None and not Path(cache).expanduser().is_dir():
            raise FileNotFoundError(f"data.cache: no 'movo prepare' cache folder {str(cache)!r}")
        self.cache = None if cache is None else Path(cache).expanduser()
        if root is None or str(root) == "":
            raise ValueError(f"data.root: give the folder of the {self.dataset_name} dataset")
        root = Path(root).expanduser()
        if not root.is_dir():
            raise FileNotFoundError(f"data.root: the {self.dataset_name} folder {str(root)!r} does not exist")
        self.root = root
        lists = {
            "train": train_sequences,
            "val": val_sequences,
            "test": test_sequences,
            "predict": test_sequences if predict_sequences is None else predict_sequences,
        }
        self.sequences = {
            split: _sequence_names(f"data.{split}_sequences", names) for split, names in lists.items()
        }
        self.flow = flow
        self.flow_kwargs = dict(flow_kwargs or {})
        if flow not in (None, "files"):
            build_flow_estimator(flow, **self.flow_kwargs)  # fail now, naming the estimator, not mid-epoch
        depths = SOURCE_DEPTHS.get(self.source, ("auto", "files", "stereo", None))
        if depth not in depths:
            names = ", ".join("null" if d is None else repr(d) for d in depths)
            raise ValueError(
                f"data.depth must be one of {names} for the {self.dataset_name} layout, got {depth!r}"
            )
        self.depth = depth
        self.dataset_kwargs = dict(dataset_kwargs or {})
        self.reader_options: dict[str, Any] = {}
        self._set_reader_options()

    def _set_reader_options(self, **options: Any) -> None:
        """Reader keyword arguments that are options of this module (``data.camera``, ...)."""
        repeated = sorted(({"depth", *options}) & set(self.dataset_kwargs))
        if repeated:
            options_text = ", ".join(f"data.{name}" for name in repeated)
            raise ValueError(
                f"data.dataset_kwargs sets {repeated}: {type(self).__name__} has an option for "
                f"{'it' if len(repeated) == 1 else 'them'}, use {options_text} instead"
            )
        self.reader_options = options

    def build_dataset(self, split: str) -> Dataset | None:
        if not self.sequences[split]:
            return None
        dataset = self.open_reader(
            {"root": self.root, "sequences": self.sequences[split], **self._kwargs(split)}
        )
        if split in self.frames:
            _check_range(split, self.frames[split], dataset)
        if self.cache is not None:
            dataset = CachedDataset(dataset, self.cache)
        if split not in self.frames:
            return dataset
        first, last = self.frames[split]
        keep = [i for i, (_, t, t_next) in enumerate(dataset.pairs) if first <= t and t_next <= last]
        if not keep:
            raise ValueError(f"data.frames: no pair of the {split} split lies in frames {first}-{last}")
        return _Subset(dataset, keep)

    def open_reader(self, options: dict[str, Any]) -> Dataset:
        """The reader of a split: :func:`movo.data.sequence_source` of ``source`` with ``depth``."""
        return sequence_source(self.source, options, depth=self.depth)

    def _kwargs(self, split: str) -> dict[str, Any]:
        kwargs = {**self.dataset_kwargs, **self.reader_options}
        if self.image_size is not None:
            kwargs.setdefault("image_size", self.image_size)
        kwargs.setdefault("stride", self.stride)
        kwargs.setdefault("step", self.step(split))
        if self.flow == "files":
            kwargs.setdefault("flow", "files")
        elif self.flow is not None and self.cache is None:
            kwargs.setdefault("flow", build_flow_estimator(self.flow, **self.flow_kwargs))
        return kwargs


class KittiDataModule(RealDataModule):
    """The KITTI odometry layout (also the synthetic generator's) via :class:`movo.data.KittiOdometry`.

    The paper's split is train 00, 01, 02, 08 and validate 03-07, 10 (the authors' code trained on 00, 02,
    08, 09); both are configuration. Depth comes from ``depth_2`` files or stereo (``KittiOdometry``'s
    ``depth="auto"``), flow from ``flow_2`` files (``flow: files``) or an estimator (``flow: dis``, ...).

    Args:
        root: the folder holding ``sequences/`` and ``poses/``.
        train_sequences, val_sequences, test_sequences: sequence names per split.
        flow: "files", the name of a ``movo.data.build_flow_estimator`` estimator, or ``None``.
        camera: 0, 1 (grayscale left / right) or 2, 3 (colour left / right).
        depth: ``"auto"`` (``depth_<camera>`` files when present, else stereo), ``"stereo"``, ``"files"``
            or ``None`` (no depth).
        stereo_kwargs: arguments of the :class:`movo.data.StereoSGBMDepth` matcher (``num_disparities``,
            ``block_size``, ...); by default ``KittiOdometry``'s matcher for the image width.
        **kwargs: :class:`RealDataModule`'s arguments (predict_sequences, flow_kwargs, dataset_kwargs,
            cache, frames) and :class:`VODataModule`'s (image_size, stride, batch_size, ...).
    """

    source = "kitti"
    dataset_name = "KITTI odometry"
    has_flow_files = True

    def __init__(
        self,
        root: str | Path | None = None,
        train_sequences: Sequence[str | int] = KITTI_TRAIN_SEQUENCES,
        val_sequences: Sequence[str | int] = KITTI_VAL_SEQUENCES,
        test_sequences: Sequence[str | int] = ("09",),
        *,
        flow: str | None = "files",
        camera: int = 2,
        depth: str | None = "auto",
        stereo_kwargs: dict[str, Any] | None = None,
        **kwargs: Any,
    ) -> None:
        super().__init__(
            root, train_sequences, val_sequences, test_sequences, flow=flow, depth=depth, **kwargs
        )
        if camera not in (0, 1, 2, 3) or isinstance(camera, bool):
            raise ValueError(f"data.camera must be 0, 1 (grayscale) or 2, 3 (colour), got {camera!r}")
        options: dict[str, Any] = {"camera": camera}
        if stereo_kwargs is not None:
            options["stereo"] = StereoSGBMDepth(**stereo_kwargs)
        self._set_reader_options(**options)


class TumDataModule(RealDataModule):
    """TUM RGB-D sequences via :class:`movo.data.TumRgbd`; ``root`` holds one folder per sequence.

    Args:
        root: the folder of the sequence folders (e.g. ``rgbd_dataset_freiburg1_desk``), or one of them.
        flow: the name of a ``movo.data.build_flow_estimator`` estimator (TUM has no flow), or ``None``.
        camera: ``"freiburg1"|"freiburg2"|"freiburg3"|"ros"`` intrinsics; ``None``: from the folder name.
        camera_matrix: a 3x3 K overriding ``camera``'s (then no distortion unless ``distortion``).
        distortion: (k1, k2, p1, p2, k3) overriding the camera's.
        undistort: undistort the colour images (OpenCV).
        depth: ``"files"`` (the Kinect depth images) or ``None``.
        max_difference: rgb-depth association window (s).
        max_gt_gap: largest ground-truth gap (s) to interpolate across.
        depth_scale: raw depth units per metre.
        **kwargs: :class:`RealDataModule`'s arguments (the sequence lists, flow_kwargs, dataset_kwargs,
            cache, frames) and :class:`VODataModule`'s (image_size, stride, batch_size, ...).
    """

    source = "tum"
    dataset_name = "TUM RGB-D"

    def __init__(
        self,
        root: str | Path | None = None,
        *,
        flow: str | None = "dis",
        camera: str | None = None,
        camera_matrix: list[list[float]] | None = None,
        distortion: list[float] | None = None,
        undistort: bool = False,
        depth: str | None = "files",
        max_difference: float = 0.02,
        max_gt_gap: float = 0.1,
        depth_scale: float = 5000.0,
        **kwargs: Any,
    ) -> None:
        super().__init__(root=root, flow=flow, depth=depth, **kwargs)
        if camera is not None and camera not in TUM_CAMERAS:
            raise ValueError(f"data.camera must be one of {sorted(TUM_CAMERAS)} or null, got {camera!r}")
        self._set_reader_options(
            camera=camera,
            camera_matrix=camera_matrix,
            distortion=distortion,
            undistort=undistort,
            max_difference=max_difference,
            max_gt_gap=max_gt_gap,
            depth_scale=depth_scale,
        )


class DiscomanDataModule(RealDataModule):
    """DISCOMAN renderer output via :class:`movo.data.Discoman` (the paper: ``stride: 2``, 90x160).

    Args:
        root: the folder of the sequence folders (or one sequence folder).
        camera_matrix: the 3x3 K of the renderer (DISCOMAN files do not store it).
        flow: the name of a flow estimator, or ``None`` for the dataset's own flow.
        frame_step: JSON pose entries per image (5: 150 Hz poses, 30 Hz images).
        depth: ``"files"`` (the depth renders) or ``None``.
        depth_scale: raw depth units per metre.
        **kwargs: :class:`RealDataModule`'s arguments (the sequence lists, flow_kwargs, dataset_kwargs,
            cache, frames) and :class:`VODataModule`'s (image_size, stride, batch_size, ...).
    """

    source = "discoman"
    dataset_name = "DISCOMAN"

    def __init__(
        self,
        root: str | Path | None = None,
        camera_matrix: list[list[float]] | None = None,
        *,
        flow: str | None = None,
        frame_step: int = 5,
        depth: str | None = "files",
        depth_scale: float = 1000.0,
        **kwargs: Any,
    ) -> None:
        super().__init__(root=root, flow=flow, depth=depth, **kwargs)
        if camera_matrix is None:
            raise ValueError("data.camera_matrix: give the 3x3 K of the DISCOMAN renderer")
        matrix = torch.as_tensor(camera_matrix, dtype=torch.float64)
        if matrix.shape != (3, 3):
            raise ValueError(f"data.camera_matrix must be 3x3, got shape {tuple(matrix.shape)}")
        self.camera_matrix = matrix
        if not isinstance(frame_step, int) or isinstance(frame_step, bool) or frame_step < 1:
            raise ValueError(f"data.frame_step must be a positive integer, got {frame_step!r}")
        self._set_reader_options(camera_matrix=matrix, frame_step=frame_step, depth_scale=depth_scale)


class FolderDataModule(RealDataModule):
    """A user's own footage in frame folders (docs/conventions.md) via :class:`movo.data.FrameFolder`.

    ``root`` is one frame folder (its sequence is named after it) or a folder of them. Depth comes from
    ``depth/`` files or stereo (``depth: auto``, ``FrameFolder``'s default; or ``files``, ``stereo``), flow
    from an estimator. Sequences without ``poses.txt`` have no ground truth: use them
    for ``movo predict`` (or a self-supervised loss), not a supervised one.

    Args:
        root: a frame folder or a folder of frame folders.
        flow: the name of a ``movo.data.build_flow_estimator`` estimator (frame folders hold no flow), or
            ``None``.
        **kwargs: :class:`RealDataModule`'s arguments (the sequence lists, depth, flow_kwargs,
            dataset_kwargs (stereo, ...), cache, frames) and :class:`VODataModule`'s (image_size, ...).
    """

    source = "folder"
    dataset_name = "frame folder"

    def __init__(self, root: str | Path | None = None, *, flow: str | None = "dis", **kwargs: Any) -> None:
        super().__init__(root=root, flow=flow, **kwargs)


class _Subset(InMemoryDataset):
    """Some pairs of a dataset, in order; other attributes (``trajectory``, ...) pass through."""

    def __init__(self, dataset: Dataset, indices: Sequence[int]) -> None:
        super().__init__(dataset)
        self.indices = list(indices)
        self.pairs = [dataset.pairs[i] for i in self.indices]

    def __len__(self) -> int:
        return len(self.indices)

    def __getitem__(self, index: int) -> Any:
        return self.dataset[self.indices[index]]


def _check_range(split: str, frames: tuple[int, int], dataset: Any) -> None:
    """Refuse a ``data.frames`` range that reaches beyond a sequence of the split (it would be cut)."""
    first, last = frames
    for sequence in dataset.sequences:
        count = dataset.num_frames(sequence)
        if last > count - 1:
            raise ValueError(
                f"data.frames.{split} [{first}, {last}] reaches beyond sequence {sequence}, which has "
                f"{count} frames (0-{count - 1})"
            )


def _check_frames(frames: dict[str, Sequence[int]] | None) -> dict[str, tuple[int, int]]:
    checked = {}
    for split, value in dict(frames or {}).items():
        if split not in SPLITS:
            raise ValueError(f"data.frames: unknown split {split!r}; splits: {', '.join(SPLITS)}")
        try:
            first, last = (int(v) for v in value)
        except (TypeError, ValueError):
            raise ValueError(f"data.frames.{split} must be [first, last], got {value!r}") from None
        if not 0 <= first < last:
            raise ValueError(f"data.frames.{split} must satisfy 0 <= first < last, got {value!r}")
        checked[split] = (first, last)
    return checked


def _sequence_names(name: str, names: Sequence[str | int]) -> list[str]:
    if isinstance(names, (str, int)):
        raise ValueError(f"{name} must be a list of sequence names, got {names!r}")
    try:
        return [sequence_name(s) for s in names]
    except (TypeError, ValueError) as error:
        raise ValueError(f"{name}: {error}") from None
