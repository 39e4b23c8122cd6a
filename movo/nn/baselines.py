"""Baseline pose networks of the paper's tables: LS-VO, 3D-Flow / L-VO and RTN's pose network.

They are rebuilt from the structure their papers describe (what goes in, which branches exist, what is
fused where, which losses are trained); layer counts and widths are movo's choices where the papers leave
them open or where the original was tied to another input size, and each class says so.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn
from torch.nn import functional as F

from movo.nn.regressor import (
    DEFAULT_INPUT_SIZE,
    PAPER_KERNELS,
    PAPER_STRIDES,
    ConvEncoder,
    PoseHead,
    PoseNetwork,
)

__all__ = ["LSVO", "FlowDepthFlowNet", "RTNPose"]


class LSVO(PoseNetwork):
    """LS-VO: a pose estimator on optical flow, helped by the latent code of a flow auto-encoder.

    Source: G. Costante and T. A. Ciarfuglia, "LS-VO: Learning Dense Optical Subspace for Robust Visual
    Odometry Estimation", IEEE RA-L 2018. Structure kept: a convolutional estimator regresses the motion
    from the optical flow; an auto-encoder, trained jointly with a flow reconstruction loss added to the
    pose loss, learns a low-dimensional latent representation of the flow, and its latent code is
    concatenated with the estimator's features before the fully connected translation and rotation
    branches (so the estimator grows by only the latent features). With ``autoencoder=False`` the
    auto-encoder is dropped and the model is the bare flow estimator, the paper's baseline.
    Simplifications (layer sizes are not the original's): estimator and auto-encoder encoder are four
    strided plain convolutions each (kernels 7, 5, 3, 3, stride 2; 32, 64, 64, 64 channels for the
    estimator, 32, 64, 64, ``latent_channels`` for the encoder), the decoder four transposed
    convolutions (resized to the input size at the end), the head :class:`PoseHead`, and the
    reconstruction loss the mean squared error in the units of the input (pixels for flow).

    Args:
        in_channels: channels of the flow input (2).
        input_size: (H, W) of the input.
        autoencoder: build the auto-encoder branch and return its loss from :meth:`forward_train`.
        reconstruction_weight: factor of the reconstruction loss.
        latent_channels: channels of the latent code (at 1/16 of the input resolution).

    Example:
        >>> net = LSVO(2, input_size=(32, 64))
        >>> pose, aux = net.forward_train(torch.zeros(2, 2, 32, 64))
        >>> pose.shape, aux.shape
        (torch.Size([2, 6]), torch.Size([]))
    """

    def __init__(
        self,
        in_channels: int = 2,
        input_size: Sequence[int] = DEFAULT_INPUT_SIZE,
        autoencoder: bool = True,
        reconstruction_weight: float = 1.0,
        latent_channels: int = 16,
    ) -> None:
        super().__init__(in_channels, input_size)
        self.autoencoder = bool(autoencoder)
        self.reconstruction_weight = float(reconstruction_weight)
        kernels, strides = (7, 5, 3, 3), (2, 2, 2, 2)
        self.estimator = ConvEncoder(in_channels, (32, 64, 64, 64), kernels, strides, gated=False)
        self.num_features = self.estimator.num_features(self.input_size)
        if self.autoencoder:
            self.encoder = ConvEncoder(
                in_channels, (32, 64, 64, latent_channels), kernels, strides, gated=False
            )
            self.decoder = nn.Sequential(
                nn.ConvTranspose2d(latent_channels, 64, 4, stride=2, padding=1),
                nn.ReLU(inplace=True),
                nn.ConvTranspose2d(64, 64, 4, stride=2, padding=1),
                nn.ReLU(inplace=True),
                nn.ConvTranspose2d(64, 32, 4, stride=2, padding=1),
                nn.ReLU(inplace=True),
                nn.ConvTranspose2d(32, in_channels, 4, stride=2, padding=1),
            )
            self.num_features += self.encoder.num_features(self.input_size)
        else:
            self.encoder = None
            self.decoder = None
        self.head = PoseHead(self.num_features)

    def reconstruct(self, latent: torch.Tensor) -> torch.Tensor:
        """Decode a latent code to a flow of the input size, (B, in_channels, H, W)."""
        if self.decoder is None:
            raise RuntimeError("LSVO was built with autoencoder=False: it has no decoder")
        flow = self.decoder(latent)
        if tuple(flow.shape[-2:]) != self.input_size:
            flow = F.interpolate(flow, size=self.input_size, mode="bilinear", align_corners=False)
        return flow

    def _pose_and_latent(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
        self.check_input(x)
        features = self.estimator(x).flatten(1)  # B x F
        if self.encoder is None:
            return self.head(features), None
        latent = self.encoder(x)  # B x C_latent x H/16 x W/16
        return self.head(torch.cat([features, latent.flatten(1)], dim=1)), latent

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self._pose_and_latent(x)[0]

    def forward_train(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
        """Pose and ``reconstruction_weight`` x MSE(decoded flow, x) (``None`` without auto-encoder)."""
        pose, latent = self._pose_and_latent(x)
        if latent is None:
            return pose, None
        return pose, self.reconstruction_weight * F.mse_loss(self.reconstruct(latent), x)


class FlowDepthFlowNet(PoseNetwork):
    """3D-Flow / L-VO: two convolutional branches, optical flow and depth flow, fused before regression.

    Source: C. Zhao, L. Sun, P. Purkait, T. Duckett and R. Stolkin, "Learning monocular visual odometry
    with dense 3D mapping from dense 3D flow", IROS 2018. Structure kept: the 2D flow (du, dv) and the
    depth flow (depth of t+1 at p + flow minus depth of t, see
    :class:`movo.nn.representations.FlowDepthFlowRepresentation`) are encoded by separate convolutional
    streams whose features are concatenated and regressed to the 6-DoF pose by fully connected layers.
    Simplifications: each stream is the paper's convolution stack of movo (kernels 7, 5, 3, 3, 3, 3,
    strides 2, 1, 4, 1, 2, 1) with plain convolutions and ``branch_channels`` channels, and the head is
    :class:`PoseHead`.

    Args:
        in_channels: channels of the input (3: du, dv, depth flow).
        input_size: (H, W) of the input.
        flow_channels: how many leading channels are the 2D flow (2).
        branch_channels: channels of each stream.
        batch_norm: batch normalization in the streams.

    Example:
        >>> FlowDepthFlowNet(3, input_size=(96, 320))(torch.zeros(1, 3, 96, 320)).shape
        torch.Size([1, 6])
    """

    def __init__(
        self,
        in_channels: int = 3,
        input_size: Sequence[int] = DEFAULT_INPUT_SIZE,
        flow_channels: int = 2,
        branch_channels: int = 32,
        batch_norm: bool = False,
    ) -> None:
        super().__init__(in_channels, input_size)
        if not 0 < flow_channels < in_channels:
            raise ValueError(
                f"flow_channels must be in 1..{in_channels - 1} (in_channels - 1), got {flow_channels}"
            )
        self.flow_channels = flow_channels
        channels = (branch_channels,) * len(PAPER_KERNELS)
        self.flow_branch = ConvEncoder(
            flow_channels, channels, PAPER_KERNELS, PAPER_STRIDES, False, batch_norm
        )
        self.depth_branch = ConvEncoder(
            in_channels - flow_channels, channels, PAPER_KERNELS, PAPER_STRIDES, False, batch_norm
        )
        self.num_features = self.flow_branch.num_features(self.input_size) + self.depth_branch.num_features(
            self.input_size
        )
        self.head = PoseHead(self.num_features)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        self.check_input(x)
        flow_features = self.flow_branch(x[:, : self.flow_channels]).flatten(1)
        depth_features = self.depth_branch(x[:, self.flow_channels :]).flatten(1)
        return self.head(torch.cat([flow_features, depth_features], dim=1))


class RTNPose(PoseNetwork):
    """RTN's pose network: a convolutional encoder over RGB-D of both frames with coordinate grids.

    The paper compares against RTN on DISCOMAN, a network regressing the relative pose from the RGB-D
    images of both frames; movo feeds it :class:`movo.nn.representations.RGBDRepresentation` (both
    images, both depths and the normalized camera coordinate grids, CoordConv-style so that the
    intrinsics reach the network). Simplifications: the encoder is six plain convolutions with batch
    normalization (32, 64, 128, 128, 128, 64 channels, kernels 7, 5, 3, 3, 3, 3, strides 2, 2, 2, 1, 2, 1)
    and the head is :class:`PoseHead`; the original's recurrent and refinement parts are not reproduced.

    Args:
        in_channels: channels of the input (10 for the default RGB-D representation).
        input_size: (H, W) of the input.
        channels: encoder channels.
        batch_norm: batch normalization in the encoder.

    Example:
        >>> RTNPose(10, input_size=(90, 160))(torch.zeros(1, 10, 90, 160)).shape
        torch.Size([1, 6])
    """

    def __init__(
        self,
        in_channels: int = 10,
        input_size: Sequence[int] = (90, 160),
        channels: Sequence[int] = (32, 64, 128, 128, 128, 64),
        batch_norm: bool = True,
    ) -> None:
        super().__init__(in_channels, input_size)
        self.encoder = ConvEncoder(
            in_channels, channels, (7, 5, 3, 3, 3, 3), (2, 2, 2, 1, 2, 1), False, batch_norm
        )
        self.num_features = self.encoder.num_features(self.input_size)
        self.head = PoseHead(self.num_features)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        self.check_input(x)
        return self.head(self.encoder(x))
