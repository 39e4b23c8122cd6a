"""Inference copies of pose networks with each gated convolution fused into one convolution.

A :class:`~movo.nn.GatedConv2d` runs two convolutions of the same input (features and gate). For
inference, :func:`fuse_gated_convolutions` folds each batch norm (in evaluation mode, an affine map) into
its convolution and stacks the two kernels into one convolution with twice the output channels: one
larger matrix product instead of two, the same numbers up to float rounding. The trained module is left
untouched.
"""

from __future__ import annotations

import copy

import torch
from torch import nn

from movo.nn.gated import GatedConv2d

__all__ = ["FusedGatedConv2d", "fuse_gated_convolutions"]


def _folded(conv: nn.Conv2d, norm: nn.Module) -> tuple[torch.Tensor, torch.Tensor]:
    """Weight and bias of ``norm(conv(x))`` as one convolution (``norm`` an eval BatchNorm2d or Identity)."""
    weight = conv.weight.detach()
    bias = conv.bias.detach() if conv.bias is not None else torch.zeros(conv.out_channels, dtype=weight.dtype)
    if isinstance(norm, nn.BatchNorm2d):
        scale = norm.weight.detach() / torch.sqrt(norm.running_var + norm.eps)
        weight = weight * scale[:, None, None, None]
        bias = (bias - norm.running_mean) * scale + norm.bias.detach()
    elif not isinstance(norm, nn.Identity):
        raise TypeError(f"cannot fold a {type(norm).__name__} into a convolution")
    return weight, bias


class FusedGatedConv2d(nn.Module):
    """``ReLU(W_f * x) · sigmoid(W_g * x)`` as one convolution with stacked kernels (inference only).

    Args:
        layer: the :class:`~movo.nn.GatedConv2d` to fuse (its batch norms are taken in evaluation mode).

    Example:
        >>> layer = GatedConv2d(2, 8, kernel_size=3).eval()
        >>> x = torch.randn(1, 2, 6, 10)
        >>> torch.allclose(FusedGatedConv2d(layer)(x), layer(x), atol=1e-6)
        True
    """

    def __init__(self, layer: GatedConv2d) -> None:
        super().__init__()
        self.out_channels = layer.out_channels
        self.gated = layer.gate is not None
        weight, bias = _folded(layer.conv, layer.norm)
        if self.gated:
            gate_weight, gate_bias = _folded(layer.gate, layer.gate_norm)
            weight, bias = torch.cat([weight, gate_weight]), torch.cat([bias, gate_bias])
        conv = layer.conv
        self.conv = nn.Conv2d(conv.in_channels, weight.shape[0], conv.kernel_size, conv.stride, conv.padding)
        with torch.no_grad():
            self.conv.weight.copy_(weight)
            self.conv.bias.copy_(bias)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = self.conv(x)
        if not self.gated:
            return torch.relu(y)
        return torch.relu(y[:, : self.out_channels]) * torch.sigmoid(y[:, self.out_channels :])


def fuse_gated_convolutions(module: nn.Module) -> nn.Module:
    """A copy of ``module`` in evaluation mode with every :class:`~movo.nn.GatedConv2d` fused.

    Example:
        >>> from movo.nn import PoseRegressor
        >>> net = PoseRegressor(7, input_size=(24, 80)).eval()
        >>> x = torch.randn(2, 7, 24, 80)
        >>> torch.allclose(fuse_gated_convolutions(net)(x), net(x), atol=1e-5)
        True
    """
    fused = copy.deepcopy(module).eval()
    if isinstance(fused, GatedConv2d):
        return FusedGatedConv2d(fused)
    for parent in list(fused.modules()):
        for name, child in list(parent.named_children()):
            if isinstance(child, GatedConv2d):
                setattr(parent, name, FusedGatedConv2d(child))
    return fused
