"""Training with Lightning: the task, the data modules, the callbacks and the ``movo`` training CLI."""

from movo.lightning.callbacks import (
    PredictionWriter,
    StopOnLowLR,
    Trajectory,
    TrajectoryMetrics,
    TrajectoryPlots,
    chain_predictions,
    sequence_metrics,
)
from movo.lightning.datamodule import (
    DiscomanDataModule,
    EpochShuffleSampler,
    FolderDataModule,
    InMemoryDataset,
    KittiDataModule,
    SyntheticDataModule,
    TumDataModule,
    VODataModule,
)
from movo.lightning.task import VisualOdometryTask

__all__ = [
    "DiscomanDataModule",
    "EpochShuffleSampler",
    "FolderDataModule",
    "InMemoryDataset",
    "KittiDataModule",
    "PredictionWriter",
    "StopOnLowLR",
    "SyntheticDataModule",
    "Trajectory",
    "TrajectoryMetrics",
    "TrajectoryPlots",
    "TumDataModule",
    "VODataModule",
    "VisualOdometryTask",
    "chain_predictions",
    "sequence_metrics",
]
