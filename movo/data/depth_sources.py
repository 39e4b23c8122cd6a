"""Depth sources: stereo matching (OpenCV SGBM) and any monocular depth module, built by name.

A depth source yields metric z-depth ``(1, H, W)`` float32 of a frame, 0 where unknown, and exposes
``name`` and ``config()`` (recorded in the metadata of a ``movo prepare`` cache).
:class:`StereoSGBMDepth` matches a rectified stereo pair (depth = fx·baseline/disparity);
:class:`TorchDepth` wraps any ``nn.Module`` (movo never downloads weights). Sensor depth files are read
by the dataset readers.
"""

from __future__ import annotations

import math
import os
from typing import Any, Protocol, runtime_checkable

import numpy as np
import torch
from torch import nn

from movo.data._frontend import Parameters, call_module, load_weights, to_gray, to_uint8
from movo.data._opencv import cv2, missing_opencv

__all__ = ["DepthSource", "StereoSGBMDepth", "TorchDepth", "build_depth_source"]


@runtime_checkable
class DepthSource(Protocol):
    """Something that yields metric z-depth ``(1, H, W)`` (0 = unknown) for a frame."""

    name: str

    def config(self) -> dict[str, Any]: ...


class StereoSGBMDepth(Parameters):
    """Depth from a rectified stereo pair with OpenCV's semi-global block matching.

    .. math::
        \\text{depth} = f_x \\cdot \\text{baseline} / \\text{disparity}

    **Convention:** ``left`` is the reference camera (the depth is that camera's z-depth); disparity in
    pixels of the given images, so pass the ``focal_length`` of the same (possibly resized) images.
    Pixels without a disparity (occluded, textureless, the left border of width ``num_disparities``,
    disparity <= ``min_valid_disparity``) get depth 0. Needs the ``opencv`` extra.

    Args:
        num_disparities: disparity search range (multiple of 16).
        block_size: matching block size (odd).
        uniqueness_ratio, speckle_window_size, speckle_range, disp12_max_diff: OpenCV's filters.
        min_valid_disparity: smaller disparities are dropped (they give huge, unreliable depths).

    Example:
        >>> sgbm = StereoSGBMDepth(num_disparities=16)
        >>> sgbm(torch.rand(3, 32, 64), torch.rand(3, 32, 64), focal_length=50.0, baseline=0.5).shape
        torch.Size([1, 32, 64])
    """

    name = "stereo_sgbm"

    def __init__(
        self,
        num_disparities: int = 128,
        block_size: int = 5,
        uniqueness_ratio: int = 10,
        speckle_window_size: int = 100,
        speckle_range: int = 2,
        disp12_max_diff: int = 1,
        min_valid_disparity: float = 1.0,
    ) -> None:
        if cv2 is None:
            raise missing_opencv("StereoSGBMDepth")
        if num_disparities <= 0 or num_disparities % 16:
            raise ValueError(f"num_disparities must be a positive multiple of 16, got {num_disparities}")
        if block_size < 1 or block_size % 2 == 0:
            raise ValueError(f"block_size must be odd and positive, got {block_size}")
        self.num_disparities = int(num_disparities)
        self.block_size = int(block_size)
        self.uniqueness_ratio = int(uniqueness_ratio)
        self.speckle_window_size = int(speckle_window_size)
        self.speckle_range = int(speckle_range)
        self.disp12_max_diff = int(disp12_max_diff)
        self.min_valid_disparity = float(min_valid_disparity)

    @classmethod
    def for_width(cls, width: int) -> StereoSGBMDepth:
        """The readers' default matcher for images ``width`` pixels wide: a search range of 16·ceil(W / 160).

        About a tenth of the width: depths down to ~3 m for KITTI at any resolution.

        Example:
            >>> StereoSGBMDepth.for_width(320).num_disparities
            32
        """
        return cls(num_disparities=16 * max(1, math.ceil(width / 160)))

    def disparity(self, left: torch.Tensor | np.ndarray, right: torch.Tensor | np.ndarray) -> np.ndarray:
        """Disparity ``(H, W)`` float32 in pixels of the left image; NaN where unknown."""
        gray_left = to_uint8(to_gray(left, "left"))
        gray_right = to_uint8(to_gray(right, "right"))
        if gray_left.shape != gray_right.shape:
            raise ValueError(f"left {gray_left.shape} and right {gray_right.shape} differ in size")
        channels = 1
        matcher = cv2.StereoSGBM_create(
            minDisparity=0,
            numDisparities=self.num_disparities,
            blockSize=self.block_size,
            P1=8 * channels * self.block_size**2,
            P2=32 * channels * self.block_size**2,
            disp12MaxDiff=self.disp12_max_diff,
            uniquenessRatio=self.uniqueness_ratio,
            speckleWindowSize=self.speckle_window_size,
            speckleRange=self.speckle_range,
            mode=cv2.STEREO_SGBM_MODE_SGBM_3WAY,
        )
        # OpenCV returns fixed-point disparities with 4 fractional bits; invalid = minDisparity - 1.
        disparity = matcher.compute(gray_left, gray_right).astype(np.float32) / 16.0
        disparity[disparity < self.min_valid_disparity] = np.nan
        disparity[:, : self.num_disparities] = np.nan  # no full search range there
        return disparity

    def __call__(
        self,
        left: torch.Tensor | np.ndarray,
        right: torch.Tensor | np.ndarray,
        focal_length: float,
        baseline: float,
    ) -> torch.Tensor:
        """Depth ``(1, H, W)`` float32 of the left image, 0 where unknown."""
        if baseline <= 0 or focal_length <= 0:
            raise ValueError(f"focal_length and baseline must be positive, got {focal_length}, {baseline}")
        disparity = self.disparity(left, right)
        with np.errstate(invalid="ignore", divide="ignore"):
            depth = np.where(np.isfinite(disparity), focal_length * baseline / disparity, 0.0)
        return torch.from_numpy(depth.astype(np.float32))[None]


class TorchDepth:
    """Any monocular depth ``nn.Module`` as a depth source.

    ``module(image (B, 3, H, W) · input_scale)`` must return ``(B, 1, H, W)`` (or a list whose last
    element is); ``output`` says what it predicts: ``"depth"`` (metric z-depth · ``scale``) or
    ``"disparity"`` (inverse depth; depth = ``scale`` / value). Non-positive outputs become 0 (unknown).

    Args:
        module: the network.
        weights: optional state-dict path; a missing file raises (never downloaded).
        output: ``"depth"`` or ``"disparity"``.
        scale: metric scale factor.
        input_scale: factor applied to the [0, 1] image.
    """

    def __init__(
        self,
        module: nn.Module,
        weights: str | os.PathLike | None = None,
        output: str = "depth",
        scale: float = 1.0,
        input_scale: float = 1.0,
        name: str = "torch_depth",
    ) -> None:
        if not isinstance(module, nn.Module):
            raise TypeError(f"module must be a torch.nn.Module, got {type(module).__name__}")
        if output not in ("depth", "disparity"):
            raise ValueError(f"output must be 'depth' or 'disparity', got {output!r}")
        load_weights(module, weights)
        self.module = module.eval()
        self.weights = None if weights is None else str(weights)
        self.output = output
        self.scale = float(scale)
        self.input_scale = float(input_scale)
        self.name = name

    @torch.no_grad()
    def __call__(self, image: torch.Tensor) -> torch.Tensor:
        if image.ndim == 3:
            return self(image[None])[0]
        if image.ndim != 4 or image.shape[1] != 3:
            raise ValueError(f"image must have shape (3, H, W) or (B, 3, H, W), got {tuple(image.shape)}")
        device = next(iter(self.module.parameters()), image).device
        out = call_module(self.module, (image,), self.input_scale, device, channels=1, what="depth").float()
        positive = out > 0
        if self.output == "depth":
            depth = torch.where(positive, out * self.scale, torch.zeros_like(out))
        else:
            depth = torch.where(positive, self.scale / out.clamp_min(1e-12), torch.zeros_like(out))
        return depth.to(image.device)

    def config(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "module": type(self.module).__name__,
            "weights": self.weights,
            "output": self.output,
            "scale": self.scale,
            "input_scale": self.input_scale,
        }


def build_depth_source(name: str, **kwargs: Any) -> StereoSGBMDepth | None:
    """Build a depth source by name: ``"stereo"`` (:class:`StereoSGBMDepth`) or ``"files"`` (``None``:
    the reader's own depth files), names of :data:`movo.data.DEPTHS`.

    Example:
        >>> build_depth_source("stereo", num_disparities=32).num_disparities
        32
    """
    if name in ("stereo", "sgbm", "stereo_sgbm"):
        return StereoSGBMDepth(**kwargs)
    if name == "files":
        if kwargs:
            raise ValueError(f"depth source 'files' takes no parameters, got {sorted(kwargs)}")
        return None
    raise ValueError(f"unknown depth source {name!r}; choose 'stereo' or 'files'")
