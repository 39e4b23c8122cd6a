"""Training with Lightning: the task, the data modules, the callbacks and the ``movo`` training CLI."""

from typing import Any

#: public name -> the module defining it; imported on first use (PEP 562), so that ``movo export --help``
#: and the modules that need only part of the package do not import Lightning.
_EXPORTS: dict[str, str] = {
    **dict.fromkeys(
        [
            "PredictionWriter",
            "StopOnLowLR",
            "Trajectory",
            "TrajectoryMetrics",
            "TrajectoryPlots",
            "chain_predictions",
            "sequence_metrics",
        ],
        "movo.lightning.callbacks",
    ),
    **dict.fromkeys(
        [
            "DiscomanDataModule",
            "EpochShuffleSampler",
            "FolderDataModule",
            "InMemoryDataset",
            "KittiDataModule",
            "SyntheticDataModule",
            "TumDataModule",
            "VODataModule",
        ],
        "movo.lightning.datamodule",
    ),
    **dict.fromkeys(["VisualOdometryTask"], "movo.lightning.task"),
}


def __getattr__(name: str) -> Any:
    if name not in _EXPORTS:
        raise AttributeError(f"module 'movo.lightning' has no attribute {name!r}")
    import importlib

    value = getattr(importlib.import_module(_EXPORTS[name]), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_EXPORTS})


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
