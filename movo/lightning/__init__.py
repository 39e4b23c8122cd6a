"""Training with Lightning: the task, the data modules, the callbacks and the ``movo`` training CLI."""

from movo._lazy import lazy_exports

#: public name -> the module defining it; imported on first use (PEP 562), so that ``movo export --help``
#: and the modules that need only part of the package do not import Lightning. The data modules' sampler
#: and in-memory dataset are not user API: import them from ``movo.lightning.datamodule`` if needed.
#: ``Trajectory`` (renamed ``PredictedTrajectory``; warns) and ``sequence_metrics`` (now in movo.metrics)
#: still resolve here but are not listed in ``__all__``.
_EXPORTS: dict[str, str] = {
    **dict.fromkeys(
        ["PredictionWriter", "StopOnLowLR", "Trajectory", "TrajectoryMetrics", "TrajectoryPlots"],
        "movo.lightning.callbacks",
    ),
    **dict.fromkeys(["PredictedTrajectory", "chain_predictions"], "movo.lightning.predictions"),
    **dict.fromkeys(["build_trainer"], "movo.lightning.trainer"),
    **dict.fromkeys(["sequence_metrics"], "movo.metrics.sequence"),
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
    "PredictedTrajectory",
    "PredictionWriter",
    "RealDataModule",
    "StopOnLowLR",
    "SyntheticDataModule",
    "TrajectoryMetrics",
    "TrajectoryPlots",
    "TumDataModule",
    "VODataModule",
    "VisualOdometryTask",
    "build_trainer",
    "chain_predictions",
]
