"""Training with Lightning: the task, the data modules, the callbacks and the ``movo`` training CLI."""

from movo._lazy import lazy_exports

#: public name -> the module defining it; imported on first use (PEP 562), so that ``movo export --help``
#: and the modules that need only part of the package do not import Lightning. The data modules' sampler
#: and in-memory dataset are not user API: import them from ``movo.lightning.datamodule`` if needed.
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
        ["DiscomanDataModule", "FolderDataModule", "KittiDataModule", "RealDataModule", "TumDataModule"],
        "movo.lightning.datamodule_real",
    ),
    **dict.fromkeys(["SyntheticDataModule"], "movo.lightning.datamodule_synthetic"),
    **dict.fromkeys(["VODataModule"], "movo.lightning.datamodule_base"),
    **dict.fromkeys(["VisualOdometryTask"], "movo.lightning.task"),
}


__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS, globals())

__all__ = [
    "DiscomanDataModule",
    "FolderDataModule",
    "KittiDataModule",
    "PredictionWriter",
    "RealDataModule",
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
