"""Visual odometry of whole frame sequences, with or without ground truth: ``movo.odometry`` and
``movo odometry``.

- :func:`odometry`: one sequence of a dataset -> a :class:`~movo.metrics.Trajectory`.
- methods: :class:`LeastSquaresMethod` (the robust solver), :class:`NetworkMethod` (a trained
  :class:`~movo.lightning.VisualOdometryTask`), :class:`HybridMethod` (the network's pose as start and
  prior of the solver, with :func:`calibrate_prior` choosing the prior on synthetic validation data).
- :class:`PairStream`: the pairs of a sequence, each frame read once, flow computed ahead in a thread.

See docs/odometry.md.
"""

from movo.vo.frames import PairStream, collate_pairs
from movo.vo.hybrid import HybridMethod, PriorCalibration, calibrate_prior, prior_information
from movo.vo.methods import LeastSquaresMethod, NetworkMethod, auto_stride, load_checkpoint
from movo.vo.pipeline import METHODS, build_method, chain_relative_poses, odometry, relative_poses, to_trajectory

__all__ = [
    "METHODS",
    "HybridMethod",
    "LeastSquaresMethod",
    "NetworkMethod",
    "PairStream",
    "PriorCalibration",
    "auto_stride",
    "build_method",
    "calibrate_prior",
    "chain_relative_poses",
    "collate_pairs",
    "load_checkpoint",
    "odometry",
    "prior_information",
    "relative_poses",
    "to_trajectory",
]
