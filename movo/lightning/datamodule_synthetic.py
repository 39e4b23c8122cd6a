"""The synthetic data module: scenes rendered on the fly by :class:`movo.data.SyntheticDataset`, built with
:func:`movo.data.sequence_source` as the modules over datasets on disk are."""

from __future__ import annotations

from typing import Any

from torch.utils.data import Dataset

from movo.data import sequence_source
from movo.data.synthetic.sequences import SCENE_TYPES
from movo.lightning.datamodule_base import SPLITS, VODataModule

__all__ = ["SyntheticDataModule"]


class SyntheticDataModule(VODataModule):
    """Synthetic scenes rendered on the fly by :class:`movo.data.SyntheticDataset` (exact flow and depth).

    Each split renders its own scenes: split ``i`` (train, val, test) uses seed ``seed + 1000 * i``, so
    validation and test scenes are never training scenes; ``predict`` renders the test scenes.

    Args:
        scene: "indoor" (DISCOMAN-like home-robot motion), "handheld" (a hand-held Kinect-like RGB-D
            camera) or "outdoor" (KITTI-like driving).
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
        if scene not in SCENE_TYPES:
            raise ValueError(f"data.scene must be one of {sorted(SCENE_TYPES)}, got {scene!r}")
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
        count = self.counts[split]
        if count == 0:
            return None
        index = SPLITS.index("test" if split == "predict" else split)
        kwargs = dict(self.dataset_kwargs)
        if self.image_size is not None:
            kwargs.setdefault("image_size", self.image_size)
        options = {
            "scene": self.scene,
            "num_sequences": count,
            "sequence_length": self.sequence_length,
            "seed": self.seed + 1000 * index,
            "stride": self.stride,
            "step": self.step(split),
            **kwargs,
        }
        return sequence_source("synthetic", options, depth="files")
