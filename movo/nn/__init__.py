"""Neural networks of movo: gated convolutions, the paper's pose regressor, baselines, input
representations, pose losses, the photometric (self-supervised) loss and the classical least-squares
reference."""

from movo.nn.baselines import LSVO, FlowDepthFlowNet, RTNPose
from movo.nn.classical import LeastSquaresPose
from movo.nn.gated import GatedConv2d, gated_conv2d
from movo.nn.losses import LOSS_KINDS, PoseLoss, pose_loss
from movo.nn.photometric import PhotometricLoss, photometric_error, photometric_loss
from movo.nn.registry import NETWORKS, build_network
from movo.nn.regressor import DEFAULT_INPUT_SIZE, ConvEncoder, PoseHead, PoseNetwork, PoseRegressor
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
    "DEFAULT_INPUT_SIZE",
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
