"""The sensor model of the synthetic generator: depth noise and holes, brightness changes, their seeds.

A rendered frame is exact; :func:`sensor_depth` and :func:`sensor_image` turn it into what a sensor
would deliver. Their randomness comes from :func:`frame_generator`, a generator per (dataset seed, scene,
sequence, frame, purpose), so a frame always reads the same whichever pair it is in and whichever
DataLoader worker renders it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import torch
import torch.nn.functional as F

__all__ = ["DEPTH_NOISE", "BRIGHTNESS", "frame_generator", "sensor_depth", "sensor_image"]

DEPTH_NOISE = 1  # purpose of the generator of a frame's depth noise and holes
BRIGHTNESS = 2  # purpose of the generator of a frame's brightness change


def frame_generator(key: Sequence[int], frame: int, purpose: int) -> torch.Generator:
    """A torch generator of its own for one frame and purpose.

    Args:
        key: the integers that name the sequence (e.g. dataset seed, scene type, sequence index).
        frame: frame index.
        purpose: :data:`DEPTH_NOISE` or :data:`BRIGHTNESS` (independent streams for the same frame).

    Example:
        >>> a = torch.rand(2, generator=frame_generator([0, 1, 2], 5, DEPTH_NOISE))
        >>> b = torch.rand(2, generator=frame_generator([0, 1, 2], 5, DEPTH_NOISE))
        >>> bool((a == b).all())
        True
    """
    seed = np.random.SeedSequence([*key, frame, purpose])
    return torch.Generator().manual_seed(int(seed.generate_state(1, dtype=np.uint64)[0] >> 1))


def sensor_depth(
    depth: torch.Tensor, generator: torch.Generator, noise: float = 0.0, holes: float = 0.0
) -> torch.Tensor:
    """Depth as a stereo sensor delivers it: distance-squared noise and missing 4x4 blocks.

    Args:
        depth: (1, H, W) exact depth, 0 where nothing is hit.
        generator: the frame's :func:`frame_generator` (purpose :data:`DEPTH_NOISE`).
        noise: Gaussian noise of standard deviation ``noise * depth**2`` metres.
        holes: fraction of the image set to 0, in 4x4 blocks.

    Returns:
        (1, H, W) depth, 0 where unknown (sky, holes, and noise that made the depth non-positive); a copy
        of ``depth`` when ``noise`` and ``holes`` are 0 (the generator is then not drawn from).
    """
    if noise == 0 and holes == 0:
        return depth.clone()
    height, width = depth.shape[-2:]
    noisy = depth + noise * depth.square() * torch.randn(depth.shape, generator=generator)
    noisy = torch.where((depth > 0) & (noisy > 0), noisy, torch.zeros(()))
    if holes > 0:
        blocks = torch.rand(1, 1, -(-height // 4), -(-width // 4), generator=generator) < holes
        missing = F.interpolate(blocks.float(), scale_factor=4, mode="nearest")[0, :, :height, :width] > 0
        noisy = noisy.masked_fill(missing, 0.0)
    return noisy


def sensor_image(image: torch.Tensor, generator: torch.Generator, brightness: float = 0.0) -> torch.Tensor:
    """An image under a brightness change: ``clamp(gain * image + bias, 0, 1)``.

    Args:
        image: (3, H, W) RGB in [0, 1].
        generator: the frame's :func:`frame_generator` (purpose :data:`BRIGHTNESS`).
        brightness: standard deviation of ``log gain``; ``bias`` has a quarter of it.

    Returns:
        (3, H, W) RGB in [0, 1]; a copy of ``image`` when ``brightness`` is 0.
    """
    if brightness == 0:
        return image.clone()
    log_gain, bias = (torch.randn(2, generator=generator) * torch.tensor([1.0, 0.25]) * brightness).tolist()
    return (image * math.exp(log_gain) + bias).clamp(0.0, 1.0)
