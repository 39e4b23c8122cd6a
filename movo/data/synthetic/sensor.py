"""The sensor model of the synthetic generator: depth noise and holes, brightness and white-balance
changes, motion blur, their seeds.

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

__all__ = [
    "DEPTH_NOISE",
    "BRIGHTNESS",
    "frame_generator",
    "motion_blur",
    "projector_shadow",
    "sensor_depth",
    "sensor_image",
]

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


def projector_shadow(depth: torch.Tensor, focal: float, baseline: float) -> torch.Tensor:
    """Pixels a structured-light sensor cannot measure: those its projector does not light.

    A Kinect-like sensor projects its pattern from ``baseline`` metres to the right of the camera (along
    +x): a point of pixel column ``u`` at depth ``z`` lies in the projector's image at ``u + focal *
    baseline / z`` (rectified, same row). Scanning a row from the left, a pixel is lit where that column
    is not behind one already reached by a pixel to its left, i.e. where it is at least the running
    maximum; the others (a band on the right of every foreground edge) are in the shadow.

    Args:
        depth: (1, H, W) exact depth, 0 where nothing is hit (never lit, never casting a shadow).
        focal: the camera's fx in pixels.
        baseline: camera-projector distance (m); a Kinect's is 7.5 cm.

    Returns:
        (1, H, W) bool, True in the shadow.

    Example:
        >>> depth = torch.full((1, 1, 8), 4.0); depth[..., 2:4] = 1.0  # a near object at columns 2-3
        >>> # a band of focal * baseline * (1/1 - 1/4) = 2.25 px right of it: the pixel centres 4 and 5
        >>> projector_shadow(depth, focal=40.0, baseline=0.075)[0, 0].int().tolist()
        [0, 0, 0, 0, 1, 1, 0, 0]
    """
    height, width = depth.shape[-2:]
    u = torch.arange(width, dtype=torch.float64)
    hit = depth > 0
    lit_column = u + focal * baseline / depth.double().clamp_min(1e-9)
    column = torch.where(hit, lit_column, torch.full_like(lit_column, -1e18))
    reached = torch.cummax(column, dim=-1).values
    return hit & (column < reached - 1e-9)


def sensor_image(
    image: torch.Tensor, generator: torch.Generator, brightness: float = 0.0, white_balance: float = 0.0
) -> torch.Tensor:
    """An image under a brightness and a white-balance change: ``clamp(gain * g_c * image + bias, 0, 1)``.

    Args:
        image: (3, H, W) RGB in [0, 1].
        generator: the frame's :func:`frame_generator` (purpose :data:`BRIGHTNESS`).
        brightness: standard deviation of ``log gain``; ``bias`` has a quarter of it.
        white_balance: standard deviation of each channel's ``log g_c`` about their mean (the gains of
            the three channels relative to each other, as an automatic white balance shifts them; their
            geometric mean is 1, so the brightness is ``gain``'s alone).

    Returns:
        (3, H, W) RGB in [0, 1]; a copy of ``image`` when both are 0. The brightness change draws from
        ``generator`` first, so adding a white-balance change leaves it as it was.

    Example:
        >>> image = torch.full((3, 2, 2), 0.5)
        >>> out = sensor_image(image, frame_generator([0], 0, BRIGHTNESS), white_balance=0.1)
        >>> round(float(out[:, 0, 0].log().mean().exp()), 6)  # the channels' geometric mean is kept
        0.5
    """
    if brightness == 0 and white_balance == 0:
        return image.clone()
    gain, bias = 1.0, 0.0
    if brightness > 0:
        draw = torch.randn(2, generator=generator) * torch.tensor([1.0, 0.25]) * brightness
        log_gain, bias = draw.tolist()
        gain = math.exp(log_gain)
    channels = torch.ones(3, 1, 1, dtype=image.dtype)
    if white_balance > 0:
        log_channels = torch.randn(3, generator=generator).to(image.dtype) * white_balance
        channels = (log_channels - log_channels.mean()).exp().view(3, 1, 1)
    return (image * (gain * channels) + bias).clamp(0.0, 1.0)


def motion_blur(image: torch.Tensor, flow: torch.Tensor, exposure: float, samples: int = 8) -> torch.Tensor:
    """An image blurred by the camera's motion during its exposure.

    The shutter is open for ``exposure`` frame intervals, centred on the frame's time; a pixel ``p`` then
    collects the scene points that pass it, which are, to first order, those at ``p - s * flow(p)`` of the
    sharp image for ``s`` in ``[-exposure / 2, exposure / 2]`` (``flow``: where each pixel moves in one
    frame interval). The mean of ``samples`` bilinear samples at evenly spaced ``s`` (border pixels
    repeated).

    Args:
        image: (3, H, W) sharp image.
        flow: (2, H, W) pixels per frame interval, (u, v).
        exposure: exposure time over the frame interval, in [0, 1]; 0 returns a copy of ``image``.
        samples: samples along the motion (at least 2).

    Example:
        >>> image = torch.zeros(3, 1, 9); image[:, 0, 4] = 1.0  # one bright pixel
        >>> flow = torch.zeros(2, 1, 9); flow[0] = 4.0  # 4 px per frame interval to the right
        >>> out = motion_blur(image, flow, exposure=0.5, samples=5)  # smeared over 2 px, brightness kept
        >>> [round(float(x), 3) for x in out[0, 0, 3:6]], round(float(out[0].sum()), 3)
        ([0.3, 0.4, 0.3], 1.0)
    """
    if exposure == 0:
        return image.clone()
    height, width = image.shape[-2:]
    offsets = torch.linspace(-exposure / 2, exposure / 2, samples, dtype=image.dtype)
    v, u = torch.meshgrid(
        torch.arange(height, dtype=image.dtype), torch.arange(width, dtype=image.dtype), indexing="ij"
    )
    # sample positions (samples, H, W, 2) in grid_sample's [-1, 1] (align_corners=True: pixel centres)
    x = u - offsets.view(-1, 1, 1) * flow[0]
    y = v - offsets.view(-1, 1, 1) * flow[1]
    grid = torch.stack([2 * x / max(width - 1, 1) - 1, 2 * y / max(height - 1, 1) - 1], -1)
    sampled = F.grid_sample(
        image.expand(samples, *image.shape), grid, mode="bilinear", padding_mode="border", align_corners=True
    )
    return sampled.mean(0)
