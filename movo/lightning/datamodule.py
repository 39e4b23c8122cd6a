"""Data modules: which ``movo.data`` datasets make the train / val / test / predict splits, and their loaders.

``VODataModule`` owns what every source shares (batch size, workers, seeds, the epoch-seeded shuffle that
makes a resumed run see the same batches as an uninterrupted one); each subclass says how to build the
dataset of one split: :class:`SyntheticDataModule` (rendered on the fly, the default),
:class:`KittiDataModule`, :class:`TumDataModule`, :class:`DiscomanDataModule`, :class:`FolderDataModule` (a
user's own frame folders).
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import torch
from lightning.pytorch import LightningDataModule
from torch.utils.data import DataLoader, Dataset, Sampler

__all__ = [
    "SPLITS",
    "DiscomanDataModule",
    "EpochShuffleSampler",
    "FolderDataModule",
    "InMemoryDataset",
    "KittiDataModule",
    "SyntheticDataModule",
    "TumDataModule",
    "VODataModule",
]

#: Split names, in the order ``setup`` builds them.
SPLITS: tuple[str, ...] = ("train", "val", "test", "predict")
_STAGE_SPLITS = {"fit": ("train", "val"), "validate": ("val",), "test": ("test",), "predict": ("predict",)}


class EpochShuffleSampler(Sampler[int]):
    """A random permutation per epoch that depends only on ``(seed, epoch)``.

    **Convention:** Lightning calls ``set_epoch`` before every training epoch, so an interrupted run resumed
    from a checkpoint draws the same order as a run that was never interrupted (a ``RandomSampler``'s
    generator state is not part of a checkpoint).

    Args:
        num_samples: length of the dataset.
        seed: base seed.
    """

    def __init__(self, num_samples: int, seed: int = 0) -> None:
        self.num_samples = int(num_samples)
        self.seed = int(seed)
        self.epoch = 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)

    def __iter__(self) -> Iterator[int]:
        generator = torch.Generator().manual_seed(self.seed * 1_000_003 + self.epoch)
        return iter(torch.randperm(self.num_samples, generator=generator).tolist())

    def __len__(self) -> int:
        return self.num_samples


class InMemoryDataset(Dataset):
    """A dataset whose samples are computed once and then kept in memory (per process).

    For synthetic data rendered on the fly: the first epoch renders, later epochs reuse the samples.
    Attributes of the wrapped dataset (``sequences``, ``pairs``, ``trajectory``) are passed through.

    Args:
        dataset: a map-style dataset.
    """

    def __init__(self, dataset: Dataset) -> None:
        self.dataset = dataset
        self._samples: dict[int, Any] = {}

    def __len__(self) -> int:
        return len(self.dataset)

    def __getitem__(self, index: int) -> Any:
        if index not in self._samples:
            self._samples[index] = self.dataset[index]
        return self._samples[index]

    def __getattr__(self, name: str) -> Any:
        if name in ("dataset", "_samples"):
            raise AttributeError(name)
        return getattr(self.dataset, name)


class VODataModule(LightningDataModule):
    """Frame-pair datasets of ``movo.data`` for training, validation, testing and prediction.

    **Convention:** every split yields DESIGN.md's sample schema; training batches are shuffled with
    :class:`EpochShuffleSampler`, the other splits keep the dataset order (pairs of a sequence in frame
    order, which is how the trajectory callbacks chain them). ``image_size`` is the size the datasets
    deliver; the task's representation resizes to the network's input size if it differs. The base class
    has no data: subclasses implement :meth:`build_dataset`.

    Args:
        image_size: (H, W) of the delivered images, depth and flow; ``None`` keeps the source's size.
        stride: frame step of a pair (t, t + stride); 2 is the paper's DISCOMAN protocol.
        batch_size: training batch size.
        eval_batch_size: batch size of the val / test / predict splits (default: ``batch_size``).
        num_workers: DataLoader worker processes.
        seed: seed of the training shuffle (and of the synthetic scenes).
        pin_memory: DataLoader ``pin_memory``.
        drop_last: drop the last incomplete training batch.
        train_step: frames between the first frames of successive training pairs (default ``stride``;
            1 trains on every overlapping pair). Evaluation splits always use ``step = stride``, so their
            pairs chain into a trajectory.
        cache_in_memory: keep every sample in memory after its first use (:class:`InMemoryDataset`);
            for synthetic data rendered on the fly and small images.
    """

    def __init__(
        self,
        image_size: tuple[int, int] | None = (96, 320),
        stride: int = 1,
        batch_size: int = 32,
        eval_batch_size: int | None = None,
        num_workers: int = 0,
        seed: int = 0,
        pin_memory: bool = False,
        drop_last: bool = False,
        train_step: int | None = None,
        cache_in_memory: bool = False,
    ) -> None:
        super().__init__()
        if image_size is not None:
            image_size = _check_pair("data.image_size", image_size)
        for name, value, low in (
            ("stride", stride, 1),
            ("batch_size", batch_size, 1),
            ("num_workers", num_workers, 0),
        ):
            if not isinstance(value, int) or isinstance(value, bool) or value < low:
                raise ValueError(f"data.{name} must be an integer >= {low}, got {value!r}")
        if eval_batch_size is not None and (not isinstance(eval_batch_size, int) or eval_batch_size < 1):
            raise ValueError(
                f"data.eval_batch_size must be a positive integer or null, got {eval_batch_size!r}"
            )
        self.image_size = image_size
        self.stride = stride
        self.batch_size = batch_size
        self.eval_batch_size = eval_batch_size or batch_size
        self.num_workers = num_workers
        self.seed = int(seed)
        self.pin_memory = pin_memory
        self.drop_last = drop_last
        if train_step is not None and (not isinstance(train_step, int) or train_step < 1):
            raise ValueError(f"data.train_step must be a positive integer or null, got {train_step!r}")
        self.train_step = train_step
        self.cache_in_memory = bool(cache_in_memory)
        self.datasets: dict[str, Dataset] = {}

    def step(self, split: str) -> int:
        """Gap between the first frames of successive pairs of ``split``."""
        if split == "train" and self.train_step is not None:
            return self.train_step
        return self.stride

    def build_dataset(self, split: str) -> Dataset | None:
        """The dataset of ``split`` ("train", "val", "test" or "predict"), or ``None`` if it has none."""
        raise NotImplementedError(f"{type(self).__name__} must implement build_dataset(split)")

    def setup(self, stage: str | None = None) -> None:
        splits = SPLITS if stage is None else _STAGE_SPLITS.get(stage, SPLITS)
        for split in splits:
            if split not in self.datasets:
                dataset = self.build_dataset(split)
                if dataset is not None:
                    self.datasets[split] = InMemoryDataset(dataset) if self.cache_in_memory else dataset

    def dataset(self, split: str) -> Dataset:
        """The built dataset of ``split``; raises a clear error when the configuration has none."""
        if split not in self.datasets:
            self.setup(None)
        if split not in self.datasets:
            raise ValueError(f"{type(self).__name__} has no {split!r} split in this configuration")
        return self.datasets[split]

    def _loader(self, split: str, train: bool) -> DataLoader:
        dataset = self.dataset(split)
        sampler = EpochShuffleSampler(len(dataset), self.seed) if train else None
        return DataLoader(
            dataset,
            batch_size=self.batch_size if train else self.eval_batch_size,
            sampler=sampler,
            shuffle=False,
            num_workers=self.num_workers,
            pin_memory=self.pin_memory,
            drop_last=self.drop_last if train else False,
            persistent_workers=self.num_workers > 0,
            worker_init_fn=_seed_worker,
        )

    def train_dataloader(self) -> DataLoader:
        return self._loader("train", train=True)

    def val_dataloader(self) -> DataLoader:
        return self._loader("val", train=False)

    def test_dataloader(self) -> DataLoader:
        return self._loader("test", train=False)

    def predict_dataloader(self) -> DataLoader:
        self.setup("predict")
        return self._loader("predict" if "predict" in self.datasets else "test", train=False)


class SyntheticDataModule(VODataModule):
    """Synthetic scenes rendered on the fly by :class:`movo.data.SyntheticDataset` (exact flow and depth).

    Each split renders its own scenes: split ``i`` (train, val, test) uses seed ``seed + 1000 * i``, so
    validation and test scenes are never training scenes; ``predict`` renders the test scenes.

    Args:
        scene: "indoor" (DISCOMAN-like home-robot motion) or "outdoor" (KITTI-like driving).
        train_sequences: number of training sequences.
        val_sequences: number of validation sequences.
        test_sequences: number of test (and predict) sequences.
        sequence_length: frames per sequence.
        dataset_kwargs: further keyword arguments of ``SyntheticDataset``.
        **kwargs: :class:`VODataModule`'s arguments (image_size, stride, batch_size, ...).

    Example:
        >>> dm = SyntheticDataModule(image_size=(32, 64), train_sequences=1, sequence_length=3)
        >>> dm.setup("fit"); sorted(dm.datasets)
        ['train', 'val']
    """

    def __init__(
        self,
        scene: str = "indoor",
        train_sequences: int = 8,
        val_sequences: int = 2,
        test_sequences: int = 2,
        sequence_length: int = 50,
        dataset_kwargs: dict[str, Any] | None = None,
        **kwargs: Any,
    ) -> None:
        super().__init__(**kwargs)
        if scene not in ("indoor", "outdoor"):
            raise ValueError(f"data.scene must be 'indoor' or 'outdoor', got {scene!r}")
        for name, value in (
            ("train_sequences", train_sequences),
            ("val_sequences", val_sequences),
            ("test_sequences", test_sequences),
        ):
            if not isinstance(value, int) or value < 0:
                raise ValueError(f"data.{name} must be a non-negative integer, got {value!r}")
        if not isinstance(sequence_length, int) or sequence_length < self.stride + 1:
            raise ValueError(
                f"data.sequence_length must be an integer > stride ({self.stride}), got {sequence_length!r}"
            )
        self.scene = scene
        self.counts = {
            "train": train_sequences,
            "val": val_sequences,
            "test": test_sequences,
            "predict": test_sequences,
        }
        self.sequence_length = sequence_length
        self.dataset_kwargs = dict(dataset_kwargs or {})

    def build_dataset(self, split: str) -> Dataset | None:
        from movo.data import SyntheticDataset

        count = self.counts[split]
        if count == 0:
            return None
        index = SPLITS.index("test" if split == "predict" else split)
        kwargs = dict(self.dataset_kwargs)
        if self.image_size is not None:
            kwargs.setdefault("image_size", self.image_size)
        return SyntheticDataset(
            scene=self.scene,
            num_sequences=count,
            sequence_length=self.sequence_length,
            seed=self.seed + 1000 * index,
            stride=self.stride,
            step=self.step(split),
            **kwargs,
        )


class _RealDataModule(VODataModule):
    """Shared part of the modules over datasets on disk: a root, sequence lists per split, flow source.

    Sequence names given as integers (YAML reads an unquoted ``00`` as 0) are KITTI's two-digit names
    (:func:`movo.data.pairs.sequence_name`). Reader arguments that are options of a subclass
    (``camera``, ``depth``, ...) may not be repeated in ``dataset_kwargs``.
    """

    dataset_name = ""

    def __init__(
        self,
        root: str | Path | None = None,
        train_sequences: Sequence[str | int] = (),
        val_sequences: Sequence[str | int] = (),
        test_sequences: Sequence[str | int] = (),
        predict_sequences: Sequence[str | int] | None = None,
        flow: str | None = None,
        flow_kwargs: dict[str, Any] | None = None,
        dataset_kwargs: dict[str, Any] | None = None,
        cache: str | Path | None = None,
        frames: dict[str, Sequence[int]] | None = None,
        **kwargs: Any,
    ) -> None:
        super().__init__(**kwargs)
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
            from movo.data import build_flow_estimator

            build_flow_estimator(flow, **self.flow_kwargs)  # fail now, naming the estimator, not mid-epoch
        self.dataset_kwargs = dict(dataset_kwargs or {})
        self.reader_options: dict[str, Any] = {}

    def _set_reader_options(self, **options: Any) -> None:
        """Reader keyword arguments that are options of this module (``data.camera``, ...)."""
        repeated = sorted(set(options) & set(self.dataset_kwargs))
        if repeated:
            options_text = ", ".join(f"data.{name}" for name in repeated)
            raise ValueError(
                f"data.dataset_kwargs sets {repeated}: {type(self).__name__} has an option for "
                f"{'it' if len(repeated) == 1 else 'them'}, use {options_text} instead"
            )
        self.reader_options = options

    def _cached(self, dataset: Dataset, split: str | None = None) -> Dataset:
        """``dataset`` with flow (and depth) read from the ``movo prepare`` cache, when there is one, and
        restricted to the split's ``frames`` range."""
        if self.cache is not None:
            from movo.data.cache import CachedDataset

            dataset = CachedDataset(dataset, self.cache)
        if split is None or split not in self.frames:
            return dataset
        first, last = self.frames[split]
        keep = [i for i, (_, t, t_next) in enumerate(dataset.pairs) if first <= t and t_next <= last]
        if not keep:
            raise ValueError(f"data.frames: no pair of the {split} split lies in frames {first}-{last}")
        return _Subset(dataset, keep)

    def _kwargs(self, split: str) -> dict[str, Any]:
        kwargs = {**self.dataset_kwargs, **self.reader_options}
        if self.image_size is not None:
            kwargs.setdefault("image_size", self.image_size)
        kwargs.setdefault("stride", self.stride)
        kwargs.setdefault("step", self.step(split))
        if self.flow == "files":
            kwargs.setdefault("flow", "files")
        elif self.flow is not None and self.cache is None:
            from movo.data import build_flow_estimator

            kwargs.setdefault("flow", build_flow_estimator(self.flow, **self.flow_kwargs))
        return kwargs


class KittiDataModule(_RealDataModule):
    """The KITTI odometry layout (also the synthetic generator's) via :class:`movo.data.KittiOdometry`.

    The paper's split is train 00, 01, 02, 08 and validate 03-07, 10 (the authors' code trained on 00, 02,
    08, 09); both are configuration. Depth comes from ``depth_2`` files or stereo (``KittiOdometry``'s
    ``depth="auto"``), flow from ``flow_2`` files (``flow: files``) or an estimator (``flow: dis``, ...).

    Args:
        root: the folder holding ``sequences/`` and ``poses/``.
        train_sequences, val_sequences, test_sequences: sequence names per split.
        predict_sequences: sequences of ``movo predict`` (default: the test sequences).
        flow: "files", the name of a ``movo.data.build_flow_estimator`` estimator, or ``None``.
        flow_kwargs: keyword arguments of the estimator.
        dataset_kwargs: further keyword arguments of ``KittiOdometry``.
        cache: a ``movo prepare`` cache folder to read flow (and depth) from, instead of ``flow``.
        frames: ``{split: [first, last]}``: keep the pairs (t, t + stride) of that split with
            ``first <= t`` and ``t + stride <= last`` (frame indices of the reader), e.g. adapt on the
            first frames of a sequence and test on the rest.
        camera: 0, 1 (grayscale left / right) or 2, 3 (colour left / right).
        depth: ``"auto"`` (``depth_<camera>`` files when present, else stereo), ``"stereo"``, ``"files"``
            or ``None`` (no depth).
        stereo_kwargs: arguments of the :class:`movo.data.StereoSGBMDepth` matcher (``num_disparities``,
            ``block_size``, ...); by default ``KittiOdometry``'s matcher for the image width.
        **kwargs: :class:`VODataModule`'s arguments (image_size, stride, batch_size, ...).
    """

    dataset_name = "KITTI odometry"

    def __init__(
        self,
        root: str | Path | None = None,
        train_sequences: Sequence[str | int] = ("00", "01", "02", "08"),
        val_sequences: Sequence[str | int] = ("03", "04", "05", "06", "07", "10"),
        test_sequences: Sequence[str | int] = ("09",),
        predict_sequences: Sequence[str | int] | None = None,
        flow: str | None = "files",
        flow_kwargs: dict[str, Any] | None = None,
        dataset_kwargs: dict[str, Any] | None = None,
        cache: str | None = None,
        frames: dict[str, Sequence[int]] | None = None,
        camera: int = 2,
        depth: str | None = "auto",
        stereo_kwargs: dict[str, Any] | None = None,
        **kwargs: Any,
    ) -> None:
        super().__init__(
            root,
            train_sequences,
            val_sequences,
            test_sequences,
            predict_sequences,
            flow,
            flow_kwargs,
            dataset_kwargs,
            cache,
            frames,
            **kwargs,
        )
        if camera not in (0, 1, 2, 3) or isinstance(camera, bool):
            raise ValueError(f"data.camera must be 0, 1 (grayscale) or 2, 3 (colour), got {camera!r}")
        if depth not in ("auto", "stereo", "files", None):
            raise ValueError(f"data.depth must be 'auto', 'stereo', 'files' or null, got {depth!r}")
        options: dict[str, Any] = {"camera": camera, "depth": depth}
        if stereo_kwargs is not None:
            from movo.data import StereoSGBMDepth

            options["stereo"] = StereoSGBMDepth(**stereo_kwargs)
        self._set_reader_options(**options)

    def build_dataset(self, split: str) -> Dataset | None:
        from movo.data import KittiOdometry

        if not self.sequences[split]:
            return None
        dataset = KittiOdometry(self.root, sequences=self.sequences[split], **self._kwargs(split))
        return self._cached(dataset, split)


class TumDataModule(_RealDataModule):
    """TUM RGB-D sequences via :class:`movo.data.TumRgbd`; ``root`` holds one folder per sequence.

    Args:
        root: the folder of the sequence folders (e.g. ``rgbd_dataset_freiburg1_desk``), or one of them.
        train_sequences, val_sequences, test_sequences, predict_sequences: sequence folder names per split.
        flow: the name of a ``movo.data.build_flow_estimator`` estimator (TUM has no flow), or ``None``.
        flow_kwargs: keyword arguments of the estimator.
        dataset_kwargs: further keyword arguments of ``TumRgbd``.
        cache: a ``movo prepare`` cache folder to read flow (and depth) from, instead of ``flow``.
        frames: ``{split: [first, last]}`` frame range of a split (see :class:`KittiDataModule`).
        camera: ``"freiburg1"|"freiburg2"|"freiburg3"|"ros"`` intrinsics; ``None``: from the folder name.
        camera_matrix: a 3x3 K overriding ``camera``'s (then no distortion unless ``distortion``).
        distortion: (k1, k2, p1, p2, k3) overriding the camera's.
        undistort: undistort the colour images (OpenCV).
        depth: ``"sensor"`` (the Kinect depth files) or ``None``.
        max_difference: rgb-depth association window (s).
        max_gt_gap: largest ground-truth gap (s) to interpolate across.
        depth_scale: raw depth units per metre.
        **kwargs: :class:`VODataModule`'s arguments (image_size, stride, batch_size, ...).
    """

    dataset_name = "TUM RGB-D"

    def __init__(
        self,
        root: str | Path | None = None,
        train_sequences: Sequence[str | int] = (),
        val_sequences: Sequence[str | int] = (),
        test_sequences: Sequence[str | int] = (),
        predict_sequences: Sequence[str | int] | None = None,
        flow: str | None = "dis",
        flow_kwargs: dict[str, Any] | None = None,
        dataset_kwargs: dict[str, Any] | None = None,
        cache: str | None = None,
        frames: dict[str, Sequence[int]] | None = None,
        camera: str | None = None,
        camera_matrix: list[list[float]] | None = None,
        distortion: list[float] | None = None,
        undistort: bool = False,
        depth: str | None = "sensor",
        max_difference: float = 0.02,
        max_gt_gap: float = 0.1,
        depth_scale: float = 5000.0,
        **kwargs: Any,
    ) -> None:
        super().__init__(
            root,
            train_sequences,
            val_sequences,
            test_sequences,
            predict_sequences,
            flow,
            flow_kwargs,
            dataset_kwargs,
            cache,
            frames,
            **kwargs,
        )
        from movo.data import TUM_CAMERAS

        if camera is not None and camera not in TUM_CAMERAS:
            raise ValueError(f"data.camera must be one of {sorted(TUM_CAMERAS)} or null, got {camera!r}")
        if depth not in ("sensor", None):
            raise ValueError(f"data.depth must be 'sensor' or null, got {depth!r}")
        self._set_reader_options(
            camera=camera,
            camera_matrix=camera_matrix,
            distortion=distortion,
            undistort=undistort,
            depth=depth,
            max_difference=max_difference,
            max_gt_gap=max_gt_gap,
            depth_scale=depth_scale,
        )

    def build_dataset(self, split: str) -> Dataset | None:
        from movo.data import TumRgbd

        if not self.sequences[split]:
            return None
        return self._cached(TumRgbd(self.root, sequences=self.sequences[split], **self._kwargs(split)), split)


class DiscomanDataModule(_RealDataModule):
    """DISCOMAN renderer output via :class:`movo.data.Discoman` (the paper: ``stride: 2``, 90x160).

    Args:
        root: the folder of the sequence folders (or one sequence folder).
        camera_matrix: the 3x3 K of the renderer (DISCOMAN files do not store it).
        train_sequences, val_sequences, test_sequences, predict_sequences: sequence folder names per split.
        flow: the name of a flow estimator, or ``None`` for the dataset's own flow.
        flow_kwargs: keyword arguments of the estimator.
        dataset_kwargs: further keyword arguments of ``Discoman``.
        cache: a ``movo prepare`` cache folder to read flow (and depth) from, instead of ``flow``.
        frame_step: JSON pose entries per image (5: 150 Hz poses, 30 Hz images).
        depth: ``"sensor"`` (the depth renders) or ``None``.
        depth_scale: raw depth units per metre.
        **kwargs: :class:`VODataModule`'s arguments (image_size, stride, batch_size, ...).
    """

    dataset_name = "DISCOMAN"

    def __init__(
        self,
        root: str | Path | None = None,
        camera_matrix: list[list[float]] | None = None,
        train_sequences: Sequence[str | int] = (),
        val_sequences: Sequence[str | int] = (),
        test_sequences: Sequence[str | int] = (),
        predict_sequences: Sequence[str | int] | None = None,
        flow: str | None = None,
        flow_kwargs: dict[str, Any] | None = None,
        dataset_kwargs: dict[str, Any] | None = None,
        cache: str | None = None,
        frame_step: int = 5,
        depth: str | None = "sensor",
        depth_scale: float = 1000.0,
        **kwargs: Any,
    ) -> None:
        super().__init__(
            root,
            train_sequences,
            val_sequences,
            test_sequences,
            predict_sequences,
            flow,
            flow_kwargs,
            dataset_kwargs,
            cache,
            **kwargs,
        )
        if camera_matrix is None:
            raise ValueError("data.camera_matrix: give the 3x3 K of the DISCOMAN renderer")
        matrix = torch.as_tensor(camera_matrix, dtype=torch.float64)
        if matrix.shape != (3, 3):
            raise ValueError(f"data.camera_matrix must be 3x3, got shape {tuple(matrix.shape)}")
        self.camera_matrix = matrix
        if not isinstance(frame_step, int) or isinstance(frame_step, bool) or frame_step < 1:
            raise ValueError(f"data.frame_step must be a positive integer, got {frame_step!r}")
        if depth not in ("sensor", None):
            raise ValueError(f"data.depth must be 'sensor' or null, got {depth!r}")
        self._set_reader_options(frame_step=frame_step, depth=depth, depth_scale=depth_scale)

    def build_dataset(self, split: str) -> Dataset | None:
        from movo.data import Discoman

        if not self.sequences[split]:
            return None
        dataset = Discoman(
            self.root, self.camera_matrix, sequences=self.sequences[split], **self._kwargs(split)
        )
        return self._cached(dataset)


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


class FolderDataModule(_RealDataModule):
    """A user's own footage in DESIGN.md's frame-folder layout via :class:`movo.data.FrameFolder`.

    ``root`` is one frame folder (its sequence is named after it) or a folder of them. Depth comes from
    ``depth/`` files or stereo (``FrameFolder``'s ``depth="auto"``; set ``dataset_kwargs: {depth: ...}``
    to choose), flow from an estimator. Sequences without ``poses.txt`` have no ground truth: use them
    for ``movo predict`` (or a self-supervised loss), not a supervised one.

    Args:
        root: a frame folder or a folder of frame folders.
        train_sequences, val_sequences, test_sequences: frame folder names per split.
        predict_sequences: sequences of ``movo predict`` (default: the test sequences).
        flow: the name of a ``movo.data.build_flow_estimator`` estimator (frame folders hold no flow), or
            ``None``.
        flow_kwargs: keyword arguments of the estimator.
        dataset_kwargs: further keyword arguments of ``FrameFolder`` (depth, stereo, ...).
        cache: a ``movo prepare`` cache folder to read flow (and depth) from, instead of ``flow``.
        **kwargs: :class:`VODataModule`'s arguments (image_size, stride, batch_size, ...).
    """

    dataset_name = "frame folder"

    def __init__(
        self,
        root: str | Path | None = None,
        train_sequences: Sequence[str] = (),
        val_sequences: Sequence[str] = (),
        test_sequences: Sequence[str] = (),
        predict_sequences: Sequence[str] | None = None,
        flow: str | None = "dis",
        flow_kwargs: dict[str, Any] | None = None,
        dataset_kwargs: dict[str, Any] | None = None,
        cache: str | None = None,
        **kwargs: Any,
    ) -> None:
        if flow == "files":
            raise ValueError("data.flow: frame folders hold no flow files; name an estimator ('dis', ...)")
        super().__init__(
            root,
            train_sequences,
            val_sequences,
            test_sequences,
            predict_sequences,
            flow,
            flow_kwargs,
            dataset_kwargs,
            cache,
            **kwargs,
        )

    def build_dataset(self, split: str) -> Dataset | None:
        from movo.data import FrameFolder

        if not self.sequences[split]:
            return None
        return self._cached(FrameFolder(self.root, sequences=self.sequences[split], **self._kwargs(split)))


def _seed_worker(worker_id: int) -> None:
    # Each worker's numpy / random state follows torch's per-worker seed (itself derived from the base seed).
    import random

    import numpy as np

    seed = torch.initial_seed() % 2**32
    np.random.seed(seed)
    random.seed(seed)


def _sequence_names(name: str, names: Sequence[str | int]) -> list[str]:
    from movo.data.pairs import sequence_name

    if isinstance(names, (str, int)):
        raise ValueError(f"{name} must be a list of sequence names, got {names!r}")
    try:
        return [sequence_name(s) for s in names]
    except (TypeError, ValueError) as error:
        raise ValueError(f"{name}: {error}") from None


def _check_pair(name: str, value: Sequence[int]) -> tuple[int, int]:
    try:
        height, width = (int(s) for s in value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be (H, W), got {value!r}") from None
    if height < 1 or width < 1:
        raise ValueError(f"{name} must be positive, got {value!r}")
    return height, width
