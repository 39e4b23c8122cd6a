"""What the flow estimators and the depth sources share: image conversions, parameters, torch modules.

:mod:`movo.data.flow_estimators` and :mod:`movo.data.depth_sources` build on these; users do not.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

__all__ = ["Parameters", "call_module", "load_weights", "to_gray", "to_uint8"]

#: ITU-R BT.601 luma weights of (R, G, B).
_LUMA = np.array([0.299, 0.587, 0.114], dtype=np.float32)


def to_gray(image: torch.Tensor | np.ndarray, name: str) -> np.ndarray:
    """``(3, H, W)`` / ``(1, H, W)`` / ``(H, W)`` float in [0, 1] (or uint8 HxWx3) -> ``(H, W)`` float32."""
    if isinstance(image, torch.Tensor):
        image = image.detach().cpu().float().numpy()
    image = np.asarray(image)
    if image.dtype == np.uint8:
        image = image.astype(np.float32) / 255.0
        if image.ndim == 3 and image.shape[-1] in (1, 3):
            image = image.transpose(2, 0, 1)
    if image.ndim == 2:
        return image.astype(np.float32)
    if image.ndim != 3 or image.shape[0] not in (1, 3):
        raise ValueError(f"{name} must have shape (3, H, W), (1, H, W) or (H, W), got {image.shape}")
    if image.shape[0] == 1:
        return image[0].astype(np.float32)
    return np.tensordot(_LUMA, image.astype(np.float32), axes=1)


def to_uint8(gray: np.ndarray) -> np.ndarray:
    """``(H, W)`` float in [0, 1] -> uint8, rounded and clipped (what OpenCV's matchers take)."""
    return np.clip(np.rint(gray * 255.0), 0, 255).astype(np.uint8)


class Parameters:
    """``config()`` and ``repr`` of a front end whose instance attributes are exactly its parameters."""

    name = "frontend"

    def config(self) -> dict[str, Any]:
        """``{"name": ..., <parameter>: <value>, ...}``, JSON-able (recorded in cache metadata)."""
        return {"name": self.name, **self.__dict__}

    def __repr__(self) -> str:
        params = ", ".join(f"{k}={v!r}" for k, v in self.__dict__.items())
        return f"{type(self).__name__}({params})"


def load_weights(module: nn.Module, weights: str | os.PathLike | None, argument: str = "weights") -> None:
    """Load a state dict file into ``module`` (a Lightning checkpoint's ``state_dict`` too); ``None``: no-op.

    Raises:
        FileNotFoundError: the file does not exist (movo never downloads weights).
    """
    if weights is None:
        return
    path = Path(weights)
    if not path.is_file():
        raise FileNotFoundError(f"{argument}: weights file not found: {path} (movo never downloads weights)")
    state = torch.load(path, map_location="cpu", weights_only=True)
    if isinstance(state, dict) and "state_dict" in state and isinstance(state["state_dict"], dict):
        state = state["state_dict"]
    module.load_state_dict(state)


def call_module(
    module: nn.Module,
    images: tuple[torch.Tensor, ...],
    scale: float,
    device: torch.device,
    channels: int,
    what: str,
) -> torch.Tensor:
    """``module(*images · scale)`` on ``device``, checked to be ``(B, channels, H, W)`` like ``images[0]``.

    A list or tuple output (iterative refinements, as RAFT returns) yields its last element.

    Raises:
        ValueError: the output is not a tensor of that shape; the message starts with ``what``.
    """
    out = module(*(image.to(device) * scale for image in images))
    if isinstance(out, list | tuple):
        out = out[-1]
    first = images[0]
    expected = (first.shape[0], channels, *first.shape[-2:])
    if not isinstance(out, torch.Tensor) or tuple(out.shape) != expected:
        got = tuple(out.shape) if isinstance(out, torch.Tensor) else type(out).__name__
        raise ValueError(f"{what} module returned {got}, expected {expected}")
    return out
