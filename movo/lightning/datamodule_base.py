"""The base data module: splits, loaders and the epoch-seeded training shuffle shared by every source.

:class:`VODataModule` owns what every source shares (batch size, workers, seeds, the epoch-seeded shuffle
that makes a resumed run see the same batches as an uninterrupted one); a subclass says how to build the
dataset of one split (:mod:`movo.lightning.datamodule_synthetic`, :mod:`movo.lightning.datamodule_real`).
"""

from __future__ import annotations

import random
from collections.abc import Iterator
from typing import Any

import numpy as np
import torch
from lightning.pytorch import LightningDataModule
from torch.utils.data import DataLoader, Dataset, Sampler

from movo.geometry._checks import check_image_size
from movo.nn.regressor import DEFAULT_INPUT_SIZE

__all__ = ["SPLITS", "DataConfigError", "EpochShuffleSampler", "InMemoryDataset", "VODataModule"]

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

    Example:
        >>> sampler = EpochShuffleSampler(5, seed=0)
        >>> sampler.set_epoch(3); order = list(sampler)
        >>> sampler.set_epoch(3); list(sampler) == order, sorted(order)
        (True, [0, 1, 2, 3, 4])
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


class DataConfigError(ValueError):
    """The data as configured cannot be read (a missing folder or file, an unknown sequence, a damaged
    calibration, a frame range beyond a sequence): ``movo fit|validate|test|predict`` print its message
    alone, without a traceback.

    Example:
        >>> issubclass(DataConfigError, ValueError)
        True
    """


class VODataModule(LightningDataModule):
    """Frame-pair datasets of ``movo.data`` for training, validation, testing and prediction.

    **Convention:** every split yields the sample schema of docs/conventions.md; training batches are shuffled
    with ``EpochShuffleSampler``, the other splits keep the dataset order (pairs of a sequence in frame
    order, which is how the trajectory callbacks chain them). ``image_size`` is the size the datasets deliver,
    and in ``movo fit`` also the network's input size (the CLI links ``model.input_size`` to it); the task's
    representation resizes batches of another size. The base class has no data: subclasses implement
    :meth:`build_dataset`.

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
        cache_in_memory: keep every sample in memory after its first use (``InMemoryDataset``);
            for synthetic data rendered on the fly and small images.
    """

    def __init__(
        self,
        image_size: tuple[int, int] | None = DEFAULT_INPUT_SIZE,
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
            image_size = check_image_size(image_size, "data.image_size")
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
                try:
                    dataset = self.build_dataset(split)
                except (FileNotFoundError, ValueError, KeyError) as error:  # the data as configured
                    message = error.args[0] if isinstance(error, KeyError) and error.args else error
                    raise DataConfigError(f"data ({split} split): {message}") from error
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


def _seed_worker(worker_id: int) -> None:
    # Each worker's numpy / random state follows torch's per-worker seed (itself derived from the base seed).
    seed = torch.initial_seed() % 2**32
    np.random.seed(seed)
    random.seed(seed)
