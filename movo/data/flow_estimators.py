"""Flow estimators: classical ones (scikit-image, OpenCV) and any torch module, built by name.

A flow estimator is any callable ``estimator(image, image_next) -> flow`` on ``(3, H, W)`` or
``(B, 3, H, W)`` float images in [0, 1], returning forward flow in pixels with the same leading shape
(``(2, H, W)`` / ``(B, 2, H, W)``; channel 0 = du, channel 1 = dv; pixel p of ``image`` is seen at
p + flow(p) in ``image_next``). Estimators also expose ``name`` and ``config()`` (a JSON-able dict of
their parameters, recorded in the metadata of a ``movo prepare`` cache).

Classical estimators (scikit-image TV-L1 and ILK, always available; OpenCV DIS and Farneback with the
``opencv`` extra) run on the grayscale images on the CPU. :class:`TorchFlow` wraps any ``nn.Module``
(for instance a RAFT the user has weights for): movo never downloads weights.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import Any, Protocol, runtime_checkable

import numpy as np
import torch
from skimage.registration import optical_flow_ilk, optical_flow_tvl1
from torch import nn

from movo.data._frontend import Parameters, call_module, load_weights, to_gray, to_uint8
from movo.data._opencv import cv2, missing_opencv

__all__ = [
    "FLOW_ESTIMATORS",
    "FlowEstimator",
    "OpenCVDISFlow",
    "OpenCVFarnebackFlow",
    "SkimageILKFlow",
    "SkimageTVL1Flow",
    "TorchFlow",
    "build_flow_estimator",
]


@runtime_checkable
class FlowEstimator(Protocol):
    """Two images -> forward flow in pixels (see the module docstring for shapes and conventions)."""

    name: str

    def __call__(self, image: torch.Tensor, image_next: torch.Tensor) -> torch.Tensor: ...

    def config(self) -> dict[str, Any]: ...


def _require_cv2(what: str) -> None:
    if cv2 is None:
        raise missing_opencv(what, instead="use a scikit-image estimator ('tvl1', 'ilk')")


def _check_pair(image: torch.Tensor, image_next: torch.Tensor) -> None:
    if image.shape != image_next.shape:
        raise ValueError(f"image {tuple(image.shape)} and image_next {tuple(image_next.shape)} differ")


class _ClassicalFlow(Parameters):
    """Batching and conversion around a per-pair numpy estimator ``_estimate(gray, gray_next)``."""

    name = "classical"
    #: fewest pixels on each side of an image the estimator works on (smaller images are refused).
    min_size = 2

    def __call__(self, image: torch.Tensor, image_next: torch.Tensor) -> torch.Tensor:
        if not isinstance(image, torch.Tensor) or not isinstance(image_next, torch.Tensor):
            raise TypeError("image and image_next must be tensors")
        _check_pair(image, image_next)
        if image.ndim == 3:
            return self(image[None], image_next[None])[0]
        if image.ndim != 4:
            raise ValueError(f"image must have shape (3, H, W) or (B, 3, H, W), got {tuple(image.shape)}")
        height, width = image.shape[-2:]
        if min(height, width) < self.min_size:
            raise ValueError(
                f"{self.name} flow needs images of at least {self.min_size} pixels on each side, got "
                f"{height}x{width}"
            )
        flows = [
            torch.from_numpy(self._estimate(to_gray(a, "image"), to_gray(b, "image_next")))
            for a, b in zip(image, image_next)
        ]
        return torch.stack(flows).to(device=image.device, dtype=torch.float32)

    def _estimate(self, gray: np.ndarray, gray_next: np.ndarray) -> np.ndarray:  # pragma: no cover
        raise NotImplementedError


class _SkimageFlow(_ClassicalFlow):
    """A scikit-image estimator called with the instance's parameters as its keyword arguments."""

    _function: Callable[..., np.ndarray]

    def _estimate(self, gray: np.ndarray, gray_next: np.ndarray) -> np.ndarray:
        flow_vu = type(self)._function(gray, gray_next, **self.__dict__, dtype=np.float32)
        # scikit-image returns (v, u) = (row, column) displacements such that the moving image (frame t+1)
        # sampled at p + flow(p) reproduces the reference image (frame t): that is forward flow already,
        # only the channel order differs from movo's (du, dv).
        return np.ascontiguousarray(flow_vu[::-1]).astype(np.float32)


class SkimageTVL1Flow(_SkimageFlow):
    """TV-L1 optical flow of scikit-image (``skimage.registration.optical_flow_tvl1``).

    Dense and robust, slow on large images (tens of seconds at KITTI resolution on one core): downscale.

    **Convention:** forward flow t -> t+1, channel 0 = du (columns), channel 1 = dv (rows).

    Args:
        attachment: data-term weight (larger = less smooth).
        tightness: coupling of the two TV-L1 sub-problems.
        num_warp: warps per pyramid level.
        num_iter: fixed-point iterations.
        tol: convergence tolerance.
        prefilter: median-filter the flow between warps.

    Example:
        >>> est = SkimageTVL1Flow()
        >>> est(torch.rand(3, 32, 32), torch.rand(3, 32, 32)).shape
        torch.Size([2, 32, 32])
    """

    name = "tvl1"
    _function = optical_flow_tvl1

    def __init__(
        self,
        attachment: float = 15.0,
        tightness: float = 0.3,
        num_warp: int = 5,
        num_iter: int = 10,
        tol: float = 1e-4,
        prefilter: bool = False,
    ) -> None:
        self.attachment = float(attachment)
        self.tightness = float(tightness)
        self.num_warp = int(num_warp)
        self.num_iter = int(num_iter)
        self.tol = float(tol)
        self.prefilter = bool(prefilter)


class SkimageILKFlow(_SkimageFlow):
    """Iterative Lucas-Kanade flow of scikit-image (``skimage.registration.optical_flow_ilk``).

    **Convention:** forward flow t -> t+1, channel 0 = du, channel 1 = dv.

    Args:
        radius: half size of the Lucas-Kanade window.
        num_warp: warps per pyramid level.
        gaussian: Gaussian instead of box window.
        prefilter: median-filter the flow between warps.
    """

    name = "ilk"
    _function = optical_flow_ilk

    def __init__(self, radius: int = 7, num_warp: int = 10, gaussian: bool = False, prefilter: bool = False):
        self.radius = int(radius)
        self.num_warp = int(num_warp)
        self.gaussian = bool(gaussian)
        self.prefilter = bool(prefilter)


class OpenCVDISFlow(_ClassicalFlow):
    """Dense Inverse Search flow of OpenCV (``cv2.DISOpticalFlow``), fast; needs the ``opencv`` extra.

    **Convention:** forward flow t -> t+1 (OpenCV's ``calc(prev, next)``), channel 0 = du, 1 = dv.

    Args:
        preset: ``"ultrafast"``, ``"fast"`` or ``"medium"``.

    Raises:
        ImportError: OpenCV is not installed.
        ValueError: unknown preset.
    """

    name = "dis"
    PRESETS = ("ultrafast", "fast", "medium")
    # OpenCV 5.1's DIS fails, or crashes the process (a segmentation fault), on most images with a side
    # below 16 (heights 12-15 from a width of 40 on, smaller heights at most widths, widths below 8); the
    # few small sizes that work sit among ones that crash. Every size with both sides in 16 .. 1300 works.
    min_size = 16

    def __init__(self, preset: str = "medium") -> None:
        _require_cv2("OpenCVDISFlow")
        if preset not in self.PRESETS:
            raise ValueError(f"preset must be one of {self.PRESETS}, got {preset!r}")
        self.preset = preset

    def _estimate(self, gray: np.ndarray, gray_next: np.ndarray) -> np.ndarray:
        code = getattr(cv2, f"DISOPTICAL_FLOW_PRESET_{self.preset.upper()}")
        dis = cv2.DISOpticalFlow_create(code)
        flow = dis.calc(to_uint8(gray), to_uint8(gray_next), None)
        return np.ascontiguousarray(flow.transpose(2, 0, 1)).astype(np.float32)


class OpenCVFarnebackFlow(_ClassicalFlow):
    """Farneback polynomial-expansion flow of OpenCV; needs the ``opencv`` extra.

    **Convention:** forward flow t -> t+1, channel 0 = du, channel 1 = dv. Parameters are OpenCV's.
    """

    name = "farneback"
    min_size = 1

    def __init__(
        self,
        pyr_scale: float = 0.5,
        levels: int = 5,
        winsize: int = 15,
        iterations: int = 3,
        poly_n: int = 5,
        poly_sigma: float = 1.2,
    ) -> None:
        _require_cv2("OpenCVFarnebackFlow")
        self.pyr_scale = float(pyr_scale)
        self.levels = int(levels)
        self.winsize = int(winsize)
        self.iterations = int(iterations)
        self.poly_n = int(poly_n)
        self.poly_sigma = float(poly_sigma)

    def _estimate(self, gray: np.ndarray, gray_next: np.ndarray) -> np.ndarray:
        flow = cv2.calcOpticalFlowFarneback(
            to_uint8(gray),
            to_uint8(gray_next),
            None,
            self.pyr_scale,
            self.levels,
            self.winsize,
            self.iterations,
            self.poly_n,
            self.poly_sigma,
            0,
        )
        return np.ascontiguousarray(flow.transpose(2, 0, 1)).astype(np.float32)


class TorchFlow:
    """Any ``nn.Module`` flow network as a flow estimator (e.g. a RAFT the user has weights for).

    The module is called as ``module(image, image_next)`` on ``(B, 3, H, W)`` batches scaled by
    ``input_scale`` (1 for [0, 1] inputs, 255 for networks trained on [0, 255]) and must return forward
    flow ``(B, 2, H, W)`` in pixels; a list or tuple output (iterative refinements, as RAFT returns)
    yields its last element.

    Args:
        module: the network.
        weights: optional path of a state dict loaded into ``module``; a missing file raises.
        input_scale: factor applied to the images before the call.
        device: where to run; default the module's device.
        name: recorded in cache metadata.

    Example:
        >>> class Zero(nn.Module):
        ...     def forward(self, a, b):
        ...         return a[:, :2] * 0
        >>> TorchFlow(Zero())(torch.rand(3, 8, 8), torch.rand(3, 8, 8)).shape
        torch.Size([2, 8, 8])
    """

    def __init__(
        self,
        module: nn.Module,
        weights: str | os.PathLike | None = None,
        input_scale: float = 1.0,
        device: str | torch.device | None = None,
        name: str = "torch",
    ) -> None:
        if not isinstance(module, nn.Module):
            raise TypeError(f"module must be a torch.nn.Module, got {type(module).__name__}")
        load_weights(module, weights)
        self.module = module.eval()
        self.weights = None if weights is None else str(weights)
        self.input_scale = float(input_scale)
        self.device = torch.device(device) if device is not None else None
        self.name = name

    @torch.no_grad()
    def __call__(self, image: torch.Tensor, image_next: torch.Tensor) -> torch.Tensor:
        _check_pair(image, image_next)
        if image.ndim == 3:
            return self(image[None], image_next[None])[0]
        if image.ndim != 4 or image.shape[1] != 3:
            raise ValueError(f"image must have shape (3, H, W) or (B, 3, H, W), got {tuple(image.shape)}")
        device = self.device or next(iter(self.module.parameters()), image).device
        out = call_module(self.module, (image, image_next), self.input_scale, device, channels=2, what="flow")
        return out.to(device=image.device, dtype=torch.float32)

    def config(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "module": type(self.module).__name__,
            "weights": self.weights,
            "input_scale": self.input_scale,
        }


#: name -> flow estimator class, for ``build_flow_estimator`` and ``movo prepare --flow``.
FLOW_ESTIMATORS: dict[str, Callable[..., Any]] = {
    "tvl1": SkimageTVL1Flow,
    "ilk": SkimageILKFlow,
    "dis": OpenCVDISFlow,
    "farneback": OpenCVFarnebackFlow,
}


def build_flow_estimator(name: str, **kwargs: Any) -> FlowEstimator:
    """Build a classical flow estimator by name: ``"tvl1"``, ``"ilk"``, ``"dis"``, ``"farneback"``.

    Example:
        >>> build_flow_estimator("dis", preset="fast").preset
        'fast'
    """
    if name not in FLOW_ESTIMATORS:
        raise ValueError(f"unknown flow estimator {name!r}; choose one of {sorted(FLOW_ESTIMATORS)}")
    return FLOW_ESTIMATORS[name](**kwargs)
