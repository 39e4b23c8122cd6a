"""The paper's pose regressor (Slinko et al. 2019, section 4) and the base class of every pose network."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from movo.geometry._checks import check_image_size
from movo.nn.gated import GatedConv2d

__all__ = [
    "DEFAULT_INPUT_SIZE",
    "PAPER_CHANNELS",
    "PAPER_KERNELS",
    "PAPER_STRIDES",
    "PoseNetwork",
    "PoseRegressor",
    "ConvEncoder",
    "PoseHead",
]

#: Channels, kernels and strides of the six convolutions of the paper's network.
PAPER_CHANNELS: tuple[int, ...] = (64, 64, 64, 64, 64, 64)
PAPER_KERNELS: tuple[int, ...] = (7, 5, 3, 3, 3, 3)
PAPER_STRIDES: tuple[int, ...] = (2, 1, 4, 1, 2, 1)
#: (H, W) of a network's input unless a configuration says otherwise: the paper's KITTI input, which its
#: encoder turns into 6 x 20 x 64 = 7680 features. The one default of movo's networks, the training task
#: and its data modules (the CLI reads it here to tell a configured ``input_size`` from the default).
DEFAULT_INPUT_SIZE: tuple[int, int] = (96, 320)


class PoseNetwork(nn.Module):
    """Base class of movo's pose networks: (B, C, H, W) network input -> (B, 6) relative pose.

    **Convention:** the output is the 6-DoF vector of docs/conventions.md, (t_x, t_y, t_z, r_x, r_y, r_z) of
    ``T_rel`` (pose of camera t+1 in camera t), metres and radians. Subclasses set ``in_channels`` and
    ``input_size`` and call :meth:`check_input` first in ``forward``; ``forward_train`` returns the pose
    and an auxiliary loss (a scalar tensor, e.g. LS-VO's flow reconstruction loss) or ``None``.

    Args:
        in_channels: channels C of the input.
        input_size: (H, W) of the input.
    """

    def __init__(self, in_channels: int, input_size: Sequence[int]) -> None:
        super().__init__()
        if not isinstance(in_channels, int) or isinstance(in_channels, bool) or in_channels < 1:
            raise ValueError(f"in_channels must be a positive integer, got {in_channels!r}")
        self.in_channels = in_channels
        self.input_size = check_image_size(input_size, "input_size")

    def check_input(self, x: torch.Tensor) -> None:
        """Raise a ``ValueError`` naming ``x`` when its shape is not ``(B, in_channels, *input_size)``."""
        if not isinstance(x, torch.Tensor):
            raise TypeError(f"x must be a tensor, got {type(x).__name__}")
        if x.ndim != 4:
            raise ValueError(f"x must have shape (B, C, H, W), got {tuple(x.shape)}")
        if x.shape[1] != self.in_channels:
            raise ValueError(
                f"x has {x.shape[1]} channels but {type(self).__name__} was built with "
                f"in_channels={self.in_channels} (does the input representation match the network?)"
            )
        if tuple(x.shape[-2:]) != self.input_size:
            raise ValueError(
                f"x has spatial size {tuple(x.shape[-2:])} but {type(self).__name__} was built with "
                f"input_size={self.input_size} (resize the inputs, e.g. with the representation's input_size)"
            )

    def forward_train(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
        """Pose and auxiliary training loss; the base class has no auxiliary loss."""
        return self(x), None


class ConvEncoder(nn.Sequential):
    """A stack of :class:`GatedConv2d` layers (the paper's feature extractor by default).

    Args:
        in_channels: channels of the input.
        channels: output channels of each layer.
        kernels: kernel size of each layer.
        strides: stride of each layer.
        gated: gated or plain convolutions.
        batch_norm: batch normalization after each convolution.
    """

    def __init__(
        self,
        in_channels: int,
        channels: Sequence[int] = PAPER_CHANNELS,
        kernels: Sequence[int] = PAPER_KERNELS,
        strides: Sequence[int] = PAPER_STRIDES,
        gated: bool = True,
        batch_norm: bool = False,
    ) -> None:
        if not len(channels) == len(kernels) == len(strides):
            raise ValueError(
                f"channels, kernels and strides must have the same length, got {len(channels)}, "
                f"{len(kernels)}, {len(strides)}"
            )
        layers = []
        previous = in_channels
        for out, kernel, stride in zip(channels, kernels, strides):
            layers.append(GatedConv2d(previous, int(out), int(kernel), int(stride), gated, batch_norm))
            previous = int(out)
        super().__init__(*layers)
        self.out_channels = previous

    def output_size(self, size: Sequence[int]) -> tuple[int, int]:
        """Spatial size (H, W) of the encoder output for an input of spatial size ``size``."""
        out = check_image_size(size, "size")
        for layer in self:
            out = layer.output_size(out)
        return out

    def num_features(self, size: Sequence[int]) -> int:
        """Number of flattened output features for an input of spatial size ``size``."""
        height, width = self.output_size(size)
        return self.out_channels * height * width


class PoseHead(nn.Module):
    """Two fully connected branches, translation and rotation, concatenated to a (B, 6) pose.

    Each branch is ``Linear(in, h_1) - ReLU - ... - Linear(h_k, 3)``; the paper uses hidden sizes (500, 500).

    Args:
        in_features: flattened input features.
        hidden: hidden layer sizes of each branch.
    """

    def __init__(self, in_features: int, hidden: Sequence[int] = (500, 500)) -> None:
        super().__init__()
        self.in_features = in_features
        self.translation = self._branch(in_features, hidden)
        self.rotation = self._branch(in_features, hidden)

    @staticmethod
    def _branch(in_features: int, hidden: Sequence[int]) -> nn.Sequential:
        layers: list[nn.Module] = []
        previous = in_features
        for size in hidden:
            layers += [nn.Linear(previous, int(size)), nn.ReLU(inplace=True)]
            previous = int(size)
        layers.append(nn.Linear(previous, 3))
        return nn.Sequential(*layers)

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        features = features.flatten(1)  # B x F
        return torch.cat([self.translation(features), self.rotation(features)], dim=1)  # B x 6


class PoseRegressor(PoseNetwork):
    """The paper's pose network: six gated convolutions and two 3-layer fully connected branches.

    Layers (Slinko et al. 2019, section 4): :class:`GatedConv2d` with 64 channels, kernels 7, 5, 3, 3, 3, 3,
    strides 2, 1, 4, 1, 2, 1, padding ``kernel // 2``; flatten; translation and rotation branches
    ``FC(500) - ReLU - FC(500) - ReLU - FC(3)``; output (t_x, t_y, t_z, r_x, r_y, r_z).

    **Convention:** the number of flattened features follows from ``input_size``: 96 x 320 gives
    6 x 20 x 64 = 7680, 90 x 160 gives 6 x 10 x 64 = 3840. Inputs of another size or channel count are
    rejected with a ``ValueError``.

    Args:
        in_channels: channels of the input representation (2 flow, 3 flow + disparity, 7 or 4 motion maps).
        input_size: (H, W) of the input.
        gated: gated (paper) or plain convolutions.
        batch_norm: batch normalization after each convolution.
        hidden: hidden sizes of each fully connected branch.

    Example:
        >>> net = PoseRegressor(7, input_size=(96, 320))
        >>> net.num_features
        7680
        >>> net(torch.zeros(2, 7, 96, 320)).shape
        torch.Size([2, 6])
    """

    def __init__(
        self,
        in_channels: int,
        input_size: Sequence[int] = DEFAULT_INPUT_SIZE,
        gated: bool = True,
        batch_norm: bool = False,
        hidden: Sequence[int] = (500, 500),
    ) -> None:
        super().__init__(in_channels, input_size)
        self.gated = bool(gated)
        self.batch_norm = bool(batch_norm)
        self.encoder = ConvEncoder(in_channels, gated=gated, batch_norm=batch_norm)
        self.num_features = self.encoder.num_features(self.input_size)
        self.head = PoseHead(self.num_features, hidden)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        self.check_input(x)
        return self.head(self.encoder(x))  # B x 6
