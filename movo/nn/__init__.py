"""Neural networks of movo: gated convolutions, the paper's pose regressor, baselines, input
representations, pose losses, the photometric (self-supervised) loss and the classical least-squares
reference."""

from movo._deprecated import deprecated_exports
from movo.nn.baselines import LSVO, FlowDepthFlowNet, RTNPose
from movo.nn.classical import LeastSquaresPose
from movo.nn.gated import GatedConv2d, gated_conv2d
from movo.nn.losses import LOSS_KINDS, PoseLoss, pose_loss
from movo.nn.photometric import PhotometricLoss, photometric_error, photometric_loss
from movo.nn.registry import NETWORKS, build_network
from movo.nn.regressor import ConvEncoder, PoseHead, PoseNetwork, PoseRegressor
from movo.nn.representations import (
    REPRESENTATIONS,
    FlowDepthFlowRepresentation,
    FlowDisparityRepresentation,
    FlowRepresentation,
    InputRepresentation,
    MotionMapRepresentation,
    RGBDRepresentation,
    build_representation,
)

__all__ = [
    "LOSS_KINDS",
    "LSVO",
    "NETWORKS",
    "REPRESENTATIONS",
    "ConvEncoder",
    "FlowDepthFlowNet",
    "FlowDepthFlowRepresentation",
    "FlowDisparityRepresentation",
    "FlowRepresentation",
    "GatedConv2d",
    "InputRepresentation",
    "LeastSquaresPose",
    "MotionMapRepresentation",
    "PhotometricLoss",
    "PoseHead",
    "PoseLoss",
    "PoseNetwork",
    "PoseRegressor",
    "RGBDRepresentation",
    "RTNPose",
    "build_network",
    "build_representation",
    "gated_conv2d",
    "photometric_error",
    "photometric_loss",
    "pose_loss",
]

# Internals and ops that moved out of movo.nn: the old attributes warn and name the new place.
__getattr__ = deprecated_exports(
    __name__,
    {
        "depth_flow": "movo.geometry:depth_flow",
        "disparity_from_depth": "movo.geometry:disparity_from_depth",
        "normalize_per_sample": "movo.nn.representations:normalize_per_sample",
        "pose_loss_terms": "movo.nn.losses:pose_loss_terms",
        "resize_batch": "movo.sample:resize_sample",
    },
)
