"""The sample schema of movo's frame-pair datasets (DESIGN.md), its validation and resizing.

One frame pair is a dict of tensors:

======================  ==================  =====================================================
key                     shape               meaning
======================  ==================  =====================================================
``image``/``image_next``  (3, H, W) float32   frames t and t + stride, in [0, 1]
``depth``/``depth_next``  (1, H, W) float32   metric z-depth, 0 where unknown
``flow``                (2, H, W) float32   forward flow t -> t + stride in pixels (du, dv)
``valid``               (1, H, W) bool      pixels whose flow and depth are trustworthy
``camera_matrix``       (3, 3) float32      K of these images (after any resize)
``T_rel``               (4, 4) float32      pose of camera t + stride in camera t (ground truth)
``pose``                (6,) float32        ``T_rel`` as (t_x, t_y, t_z, r_x, r_y, r_z)
``sequence``/``frame``  str / int           where the pair comes from (frame = index of frame t)
``timestamp``           () float64          time of frame t in seconds, where the source has times
======================  ==================  =====================================================

Keys a source cannot provide (``T_rel`` / ``pose`` of a sequence without ground truth, ``flow`` of a
reader without an estimator) are absent, never zero-filled.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import torch
import torch.nn.functional as F

__all__ = [
    "OPTIONAL_KEYS",
    "REQUIRED_KEYS",
    "SAMPLE_SHAPES",
    "resize_depth",
    "resize_flow",
    "resize_image",
    "validate_sample",
]

#: key -> shape with ``None`` for H and W (``"H"``/``"W"`` must agree across keys).
SAMPLE_SHAPES: dict[str, tuple[Any, ...]] = {
    "image": (3, "H", "W"),
    "image_next": (3, "H", "W"),
    "depth": (1, "H", "W"),
    "depth_next": (1, "H", "W"),
    "flow": (2, "H", "W"),
    "valid": (1, "H", "W"),
    "camera_matrix": (3, 3),
    "T_rel": (4, 4),
    "pose": (6,),
}
#: keys every sample has.
REQUIRED_KEYS = ("image", "image_next", "camera_matrix", "sequence", "frame")
#: keys present only when the source provides them.
OPTIONAL_KEYS = ("depth", "depth_next", "flow", "valid", "T_rel", "pose", "timestamp")


def validate_sample(sample: Mapping[str, Any], batched: bool = False) -> None:
    """Check a sample (or a batch of samples) against the schema.

    Args:
        sample: the dict to check.
        batched: expect a leading batch dimension on every tensor (``sequence``/``frame`` then lists
            or a tensor of frames).

    Raises:
        KeyError: a required key is missing.
        ValueError: a tensor has the wrong shape, dtype or range, or H and W disagree between keys.

    Example:
        >>> import torch
        >>> s = {"image": torch.zeros(3, 4, 5), "image_next": torch.zeros(3, 4, 5),
        ...      "camera_matrix": torch.eye(3), "T_rel": torch.eye(4), "pose": torch.zeros(6),
        ...      "sequence": "00", "frame": 0}
        >>> validate_sample(s)
    """
    missing = [key for key in REQUIRED_KEYS if key not in sample]
    if missing:
        raise KeyError(f"sample lacks the required keys {missing}")
    sizes: dict[str, int] = {}
    lead = 1 if batched else 0
    for key, pattern in SAMPLE_SHAPES.items():
        if key not in sample:
            continue
        value = sample[key]
        if not isinstance(value, torch.Tensor):
            raise ValueError(f"sample[{key!r}] must be a tensor, got {type(value).__name__}")
        shape = tuple(value.shape[lead:])
        if len(shape) != len(pattern):
            raise ValueError(f"sample[{key!r}] has shape {tuple(value.shape)}, expected {pattern}")
        for dim, want in zip(shape, pattern):
            if isinstance(want, str):
                if sizes.setdefault(want, dim) != dim:
                    raise ValueError(f"sample[{key!r}] has {want}={dim}, other keys have {sizes[want]}")
            elif dim != want:
                raise ValueError(f"sample[{key!r}] has shape {tuple(value.shape)}, expected {pattern}")
        if key == "valid":
            if value.dtype != torch.bool:
                raise ValueError(f"sample['valid'] must be bool, got {value.dtype}")
        elif value.dtype != torch.float32:
            raise ValueError(f"sample[{key!r}] must be float32, got {value.dtype}")
    if ("T_rel" in sample) != ("pose" in sample):
        raise KeyError("sample has one of 'T_rel' and 'pose' without the other")
    if "timestamp" in sample:
        value = sample["timestamp"]
        if not isinstance(value, torch.Tensor) or value.dtype != torch.float64 or value.ndim != lead:
            shape = "(B,)" if batched else "0-dim"
            raise ValueError(f"sample['timestamp'] must be a {shape} float64 tensor, got {value!r}")
    for key in ("image", "image_next"):
        value = sample[key]
        if value.numel() and (value.min() < 0 or value.max() > 1):
            raise ValueError(f"sample[{key!r}] must lie in [0, 1]")
    if not batched:
        if not isinstance(sample["sequence"], str):
            raise ValueError(f"sample['sequence'] must be a str, got {type(sample['sequence']).__name__}")
        if not isinstance(sample["frame"], int):
            raise ValueError(f"sample['frame'] must be an int, got {type(sample['frame']).__name__}")


def _check_size(size: tuple[int, int]) -> tuple[int, int]:
    if len(size) != 2 or any(int(s) <= 0 for s in size):
        raise ValueError(f"size must be (height, width) with positive entries, got {size}")
    return int(size[0]), int(size[1])


def resize_image(image: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    """Resize ``(C, H, W)`` or ``(B, C, H, W)`` images bilinearly with antialiasing.

    **Convention:** ``align_corners=False``, i.e. pixel centres follow DESIGN's rule
    u' = (u + 0.5)·s − 0.5, the rule of :func:`movo.geometry.resize_camera_matrix`.
    """
    size = _check_size(size)
    if tuple(image.shape[-2:]) == size:
        return image
    batched = image.ndim == 4
    x = image if batched else image[None]
    antialias = size[0] < x.shape[-2] or size[1] < x.shape[-1]
    out = F.interpolate(x.float(), size=size, mode="bilinear", align_corners=False, antialias=antialias)
    out = out.clamp_(0.0, 1.0)
    return out if batched else out[0]


def resize_depth(depth: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    """Resize ``(1, H, W)`` / ``(B, 1, H, W)`` depth by nearest neighbour at pixel centres.

    Nearest (``"nearest-exact"``, centre-aligned) rather than bilinear: averaging across a depth edge
    invents depths that belong to neither surface, and averaging with 0 (unknown) invents near points.
    """
    size = _check_size(size)
    if tuple(depth.shape[-2:]) == size:
        return depth
    batched = depth.ndim == 4
    x = depth if batched else depth[None]
    out = F.interpolate(x.float(), size=size, mode="nearest-exact")
    return out if batched else out[0]


def resize_flow(flow: torch.Tensor, size: tuple[int, int], valid: torch.Tensor | None = None):
    """Resize ``(2, H, W)`` / ``(B, 2, H, W)`` flow; displacements scale with the image.

    **Convention:** a displacement du becomes du·s_x (s_x = W'/W), dv becomes dv·s_y: under
    u' = (u + 0.5)·s − 0.5 the offset cancels in a difference. Sampling is nearest at pixel centres so
    that invalid (NaN) entries do not spread.

    Returns:
        The resized flow, and the resized ``valid`` mask when one is given.
    """
    size = _check_size(size)
    height, width = flow.shape[-2:]
    scale = torch.tensor([size[1] / width, size[0] / height], dtype=flow.dtype, device=flow.device)
    batched = flow.ndim == 4
    x = flow if batched else flow[None]
    out = x if tuple(x.shape[-2:]) == size else F.interpolate(x, size=size, mode="nearest-exact")
    out = out * scale.view(1, 2, 1, 1)
    out = out if batched else out[0]
    if valid is None:
        return out
    v = valid if batched else valid[None]
    if tuple(v.shape[-2:]) != size:
        v = F.interpolate(v.float(), size=size, mode="nearest-exact") > 0.5
    return out, (v if batched else v[0])
