"""Visual odometry of whole frame sequences, with or without ground truth: ``movo.odometry`` and
``movo odometry``.

- :func:`odometry`: one sequence of a dataset -> a :class:`~movo.metrics.Trajectory`.
- methods: :class:`DirectMethod` (the flow solve refined by direct RGB-D alignment against keyframes),
  :class:`LeastSquaresMethod` (the robust solver on flow and depth), :class:`NetworkMethod` (a trained
  :class:`~movo.lightning.VisualOdometryTask`), :class:`HybridMethod` (the network's pose as start and
  prior of the solver, with :func:`calibrate_prior` choosing the prior on synthetic validation data).
- :class:`PairStream`: the pairs of a sequence, each frame read once, flow computed ahead in a thread.
- :class:`RerunRecording`: a recording of a run for the Rerun viewer (``movo odometry --rerun``).

See docs/odometry.md.
"""

from movo._lazy import lazy_exports

#: public name -> defining module; imported on first use so that ``movo odometry --help`` starts fast.
_MODULES = {
    "DirectMethod": "direct",
    "PairStream": "frames",
    "collate_pairs": "frames",
    "FusedGatedConv2d": "fusion",
    "fuse_gated_convolutions": "fusion",
    "HybridMethod": "hybrid",
    "PriorCalibration": "hybrid",
    "calibrate_prior": "hybrid",
    "prior_information": "hybrid",
    "LeastSquaresMethod": "methods",
    "NetworkMethod": "methods",
    "load_checkpoint": "methods",
    "METHODS": "pipeline",
    "PairError": "pipeline",
    "build_method": "pipeline",
    "odometry": "pipeline",
    "recommended_method": "pipeline",
    "uses_stereo_depth": "pipeline",
    "relative_poses": "pipeline",
    "to_trajectory": "pipeline",
    "RerunRecording": "rerun_log",
}

__all__ = [
    "METHODS",
    "DirectMethod",
    "FusedGatedConv2d",
    "HybridMethod",
    "LeastSquaresMethod",
    "NetworkMethod",
    "PairError",
    "PairStream",
    "PriorCalibration",
    "RerunRecording",
    "build_method",
    "calibrate_prior",
    "collate_pairs",
    "fuse_gated_convolutions",
    "load_checkpoint",
    "odometry",
    "prior_information",
    "recommended_method",
    "relative_poses",
    "to_trajectory",
    "uses_stereo_depth",
]


_EXPORTS = {name: f"movo.vo.{module}" for name, module in _MODULES.items()}
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS, globals())
