"""Data of movo: frame-pair datasets in DESIGN.md's sample schema, flow and depth front ends, caches.

Readers of real datasets (KITTI odometry, TUM RGB-D, DISCOMAN) and of a user's own frame folders
(:class:`FrameFolder`), with or without ground truth, the synthetic scene generator, the flow
estimators and depth sources that fill ``flow``/``depth``, and the ``movo prepare`` cache. See
docs/data.md.
"""

from movo.data.base import FramePairDataset, MissingGroundTruthError
from movo.data.cache import CachedDataset, open_cache
from movo.data.discoman import Discoman
from movo.data.folder import FrameFolder
from movo.data.frontends import (
    DepthSource,
    FlowEstimator,
    OpenCVDISFlow,
    OpenCVFarnebackFlow,
    SkimageILKFlow,
    SkimageTVL1Flow,
    StereoSGBMDepth,
    TorchDepth,
    TorchFlow,
    build_depth_source,
    build_flow_estimator,
)
from movo.data.kitti import KITTI_TRAIN_SEQUENCES, KITTI_VAL_SEQUENCES, KittiOdometry
from movo.data.pairs import EVERY_SECOND_FRAME, make_pairs, sequence_name
from movo.data.sample import validate_sample
from movo.data.synthesized import SynthesizedPairs
from movo.data.synthetic import KITTI_PAPER_INTRINSICS, SyntheticDataset, write_kitti
from movo.data.tum import TUM_CAMERAS, TumRgbd

__all__ = [
    "EVERY_SECOND_FRAME",
    "KITTI_PAPER_INTRINSICS",
    "KITTI_TRAIN_SEQUENCES",
    "KITTI_VAL_SEQUENCES",
    "TUM_CAMERAS",
    "CachedDataset",
    "DepthSource",
    "Discoman",
    "FlowEstimator",
    "FrameFolder",
    "FramePairDataset",
    "KittiOdometry",
    "MissingGroundTruthError",
    "OpenCVDISFlow",
    "OpenCVFarnebackFlow",
    "SkimageILKFlow",
    "SkimageTVL1Flow",
    "StereoSGBMDepth",
    "SynthesizedPairs",
    "SyntheticDataset",
    "TorchDepth",
    "TorchFlow",
    "TumRgbd",
    "build_depth_source",
    "build_flow_estimator",
    "make_pairs",
    "open_cache",
    "sequence_name",
    "validate_sample",
    "write_kitti",
]
