"""Data modules: which ``movo.data`` datasets make the train / val / test / predict splits, and their loaders.

The classes live in three modules, re-exported here (this is their documented import path):
:mod:`~movo.lightning.datamodule_base` (:class:`VODataModule`, what every source shares: batch size,
workers, seeds, the epoch-seeded shuffle that makes a resumed run see the same batches as an uninterrupted
one), :mod:`~movo.lightning.datamodule_synthetic` (:class:`SyntheticDataModule`, rendered on the fly, the
default) and :mod:`~movo.lightning.datamodule_real` (:class:`KittiDataModule`, :class:`TumDataModule`,
:class:`DiscomanDataModule`, :class:`FolderDataModule` for a user's own frame folders, all built by
:class:`RealDataModule` from their reader class).

Example:
    >>> dm = SyntheticDataModule(image_size=(32, 64), train_sequences=1, sequence_length=3)
    >>> dm.setup("fit"); sorted(dm.datasets)
    ['train', 'val']
"""

from __future__ import annotations

from movo.lightning.datamodule_base import SPLITS, EpochShuffleSampler, InMemoryDataset, VODataModule
from movo.lightning.datamodule_real import (
    DiscomanDataModule,
    FolderDataModule,
    KittiDataModule,
    RealDataModule,
    TumDataModule,
)
from movo.lightning.datamodule_synthetic import SyntheticDataModule

__all__ = [
    "SPLITS",
    "DiscomanDataModule",
    "EpochShuffleSampler",
    "FolderDataModule",
    "InMemoryDataset",
    "KittiDataModule",
    "RealDataModule",
    "SyntheticDataModule",
    "TumDataModule",
    "VODataModule",
]
