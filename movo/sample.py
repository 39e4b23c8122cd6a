"""The sample schema of movo's frame pairs (docs/conventions.md): keys and shapes, their checks, the resize.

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
reader without an estimator) are absent, never zero-filled. A DataLoader adds a leading batch dimension.

This module is shared by :mod:`movo.data` (the readers deliver samples) and :mod:`movo.nn` (the input
representations and losses read batches): :func:`validate_sample` checks a dataset's samples,
:func:`check_batch` the keys a module reads from a batch, and :func:`resize_sample` is the one resize of a
sample, whoever does it (a reader delivering its ``image_size``, a representation resizing to its network's
``input_size``, a loss building a pyramid), so that one pair gets the same numbers wherever it is resized.
It depends on torch and :mod:`movo.geometry` only.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import torch
import torch.nn.functional as F

from movo.geometry._checks import check_image_size
from movo.geometry.camera import resize_camera_matrix, valid_depth

__all__ = [
    "OPTIONAL_KEYS",
    "REQUIRED_KEYS",
    "SAMPLE_SHAPES",
    "SPATIAL_KEYS",
    "check_batch",
    "resize_depth",
    "resize_flow",
    "resize_image",
    "resize_sample",
    "valid_pixels",
    "validate_sample",
]

#: key -> shape of one sample; ``"H"``/``"W"`` must agree across keys.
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
#: keys of (C, H, W) maps, the ones a resize changes (with ``camera_matrix``).
SPATIAL_KEYS = ("image", "image_next", "depth", "depth_next", "flow", "valid")


def _check_shapes(sample: Mapping[str, Any], keys: Sequence[str], lead: int, label: str) -> None:
    """Shapes of ``keys`` against :data:`SAMPLE_SHAPES` with ``lead`` batch dimensions, one B, one (H, W)."""
    first: dict[str, tuple[str, Any]] = {}  # "batch size" / "spatial size" -> (key, size) of the first key
    for key in keys:
        value, pattern = sample[key], SAMPLE_SHAPES[key]
        if not isinstance(value, torch.Tensor):
            raise TypeError(f"{label}[{key!r}] must be a tensor, got {type(value).__name__}")
        shape = tuple(value.shape)
        fixed_ok = all(isinstance(p, str) or s == p for s, p in zip(shape[lead:], pattern))
        if len(shape) != lead + len(pattern) or not fixed_ok:
            wanted = ", ".join(["B"] * lead + [str(p) for p in pattern])
            raise ValueError(f"{label}[{key!r}] must have shape ({wanted}), got {shape}")
        sizes = [("batch size", shape[0])] if lead else []
        if key in SPATIAL_KEYS:
            sizes.append(("spatial size", shape[-2:]))
        for what, size in sizes:
            reference, expected = first.setdefault(what, (key, size))
            if size != expected:
                raise ValueError(f"{label}[{key!r}] has {what} {size}, {label}[{reference!r}] has {expected}")


def validate_sample(sample: Mapping[str, Any], batched: bool = False) -> None:
    """Check a sample (or a batch of samples) against the schema.

    Args:
        sample: the dict to check.
        batched: expect a leading batch dimension on every tensor (``sequence``/``frame`` then lists
            or a tensor of frames).

    Raises:
        KeyError: a required key is missing.
        TypeError: a schema key holds something other than a tensor.
        ValueError: a tensor has the wrong shape, dtype or range, or B, H and W disagree between keys.

    Example:
        >>> s = {"image": torch.zeros(3, 4, 5), "image_next": torch.zeros(3, 4, 5),
        ...      "camera_matrix": torch.eye(3), "T_rel": torch.eye(4), "pose": torch.zeros(6),
        ...      "sequence": "00", "frame": 0}
        >>> validate_sample(s)
    """
    missing = [key for key in REQUIRED_KEYS if key not in sample]
    if missing:
        raise KeyError(f"sample lacks the required keys {missing}")
    lead = 1 if batched else 0
    present = [key for key in SAMPLE_SHAPES if key in sample]
    _check_shapes(sample, present, lead, "sample")
    for key in present:
        value = sample[key]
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


def check_batch(batch: Mapping[str, Any], keys: Sequence[str], owner: str = "the module") -> None:
    """Check that a batch has ``keys`` with the schema's shapes, one batch size and one (H, W).

    What a module reading a batch checks before it computes (any floating dtype, any device, no range
    check: a flow network's output is a valid ``flow``); :func:`validate_sample` is the full check of a
    dataset's samples.

    Args:
        batch: batched sample dict, e.g. ``{"flow": (B, 2, H, W), "camera_matrix": (B, 3, 3)}``.
        keys: the keys the module reads, all of :data:`SAMPLE_SHAPES`.
        owner: who reads them, for the messages (e.g. the module's class name).

    Raises:
        TypeError: ``batch`` is not a mapping, or a key holds something other than a tensor.
        KeyError: a key is missing (the message lists the missing and the present keys).
        ValueError: a shape differs from the schema's, or B or (H, W) differ between keys.

    Example:
        >>> check_batch({"flow": torch.zeros(2, 2, 4, 5)}, ["flow"], "FlowRepresentation")
        >>> check_batch({"flow": torch.zeros(2, 4, 5)}, ["flow"])
        Traceback (most recent call last):
        ...
        ValueError: batch['flow'] must have shape (B, 2, H, W), got (2, 4, 5)
    """
    if not isinstance(batch, Mapping):
        raise TypeError(f"{owner} expects a batch dict, got {type(batch).__name__}")
    missing = [key for key in keys if key not in batch]
    if missing:
        raise KeyError(f"{owner} needs batch keys {list(keys)}; missing {missing} (present: {sorted(batch)})")
    _check_shapes(batch, keys, 1, "batch")


def valid_pixels(
    flow: torch.Tensor | None, depth: torch.Tensor | None = None, valid: torch.Tensor | None = None
) -> tuple[torch.Tensor | None, torch.Tensor | None]:
    """The ``flow`` and ``valid`` of a sample: the one valid-pixel rule of movo (docs/conventions.md).

    **Convention:** a pixel is valid where its flow is finite and not marked invalid by the flow's source
    (``valid``: the generator's occlusion mask, a flow file's NaN entries) and, when ``depth`` is given, its
    depth is a measurement (:func:`movo.geometry.valid_depth`). The flow is set to 0 where the flow itself
    is invalid, so every value of a sample is finite; a pixel that only lacks depth keeps its flow (it is
    still a measured displacement, and the rotation motion maps use it). Every reader, cache and stream of
    pairs builds ``valid`` with this function, so a pair gets the same mask wherever it comes from.

    Args:
        flow: ``(2, H, W)`` or ``(B, 2, H, W)`` forward flow, or ``None`` (a source without flow).
        depth: ``(1, H, W)`` / ``(B, 1, H, W)`` depth of frame t, or ``None``.
        valid: ``(1, H, W)`` / ``(B, 1, H, W)`` bool mask of the flow's source, or ``None``.

    Returns:
        ``(flow, valid)``: the flow with its invalid entries 0 (``None`` without flow) and the bool mask
        (``None`` when there is neither flow nor depth).

    Example:
        >>> flow = torch.tensor([[[1.0, float("nan"), 3.0]], [[0.0, 0.0, 0.0]]])
        >>> flow, valid = valid_pixels(flow, depth=torch.tensor([[[2.0, 2.0, 0.0]]]))
        >>> flow[0].tolist(), valid.tolist()
        ([[1.0, 0.0, 3.0]], [[[True, False, False]]])
    """
    if flow is not None:
        usable = torch.isfinite(flow).all(dim=-3, keepdim=True)
        if valid is not None:
            usable = usable & valid.to(torch.bool)
        flow = torch.where(usable, flow, torch.zeros_like(flow))
        valid = usable
    elif valid is not None:
        valid = valid.to(torch.bool)
    if depth is not None:
        measured = valid_depth(depth)
        valid = measured if valid is None else valid & measured
    return flow, valid


def _as_batch(x: torch.Tensor, name: str) -> tuple[torch.Tensor, bool]:
    """``x`` as (B, C, H, W), and whether it came without the batch dimension."""
    if not isinstance(x, torch.Tensor) or x.ndim not in (3, 4):
        shape = tuple(x.shape) if isinstance(x, torch.Tensor) else type(x).__name__
        raise ValueError(f"{name} must be (C, H, W) or (B, C, H, W), got {shape}")
    return (x[None], True) if x.ndim == 3 else (x, False)


def _centres(size_in: int, size_out: int, device: torch.device) -> torch.Tensor:
    """Input index of each output pixel: the one containing its centre, floor((i + 0.5) · in / out)."""
    i = torch.arange(size_out, device=device)
    # exact in integers; a centre on a boundary between two input pixels (a tie) goes to the later one
    return torch.div((2 * i + 1) * size_in, 2 * size_out, rounding_mode="floor")


def _nearest(x: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    """Nearest neighbour at pixel centres of (B, C, H, W), any dtype (bool too), by index selection.

    The pixels of F.interpolate's ``"nearest-exact"`` (the same rule; PyTorch computes it in floating
    point, which can break a tie the other way), but differentiable as a gather and exportable to ONNX,
    which has no nearest-exact resize.
    """
    rows = _centres(x.shape[-2], size[0], x.device)
    columns = _centres(x.shape[-1], size[1], x.device)
    return x.index_select(-2, rows).index_select(-1, columns)


def resize_image(image: torch.Tensor, size: Sequence[int], antialias: bool = True) -> torch.Tensor:
    """Resize ``(C, H, W)`` or ``(B, C, H, W)`` images bilinearly, antialiased when shrinking.

    **Convention:** ``align_corners=False``, i.e. pixel centres follow the pixel-centre rule of
    docs/conventions.md u' = (u + 0.5)·s − 0.5, the rule of :func:`movo.geometry.resize_camera_matrix`;
    the result is clamped to [0, 1] (the filter's weights are non-negative, so this removes rounding
    only). Floating dtypes are kept (float16 / bfloat16 are filtered in float32), integer images become
    float32.

    Args:
        image: ``(C, H, W)`` or ``(B, C, H, W)`` in [0, 1].
        size: ``(H', W')``.
        antialias: low-pass before shrinking (PyTorch's ``antialias``; ONNX has none, exports turn it off).

    Returns:
        ``(C, H', W')`` or ``(B, C, H', W')``; ``image`` itself when it has that size already.
    """
    size = check_image_size(size, "size")
    if tuple(image.shape[-2:]) == size:
        return image
    x, unbatched = _as_batch(image, "image")
    dtype = x.dtype if x.is_floating_point() else torch.float32
    # half precision is filtered in float32 and cast back: PyTorch's CPU kernels of the antialiased
    # bilinear resize have no float16 / bfloat16 version, and float32 keeps the filter's sums exact enough
    work = torch.float32 if dtype in (torch.float16, torch.bfloat16) else dtype
    antialias = bool(antialias) and (size[0] < x.shape[-2] or size[1] < x.shape[-1])
    out = F.interpolate(x.to(work), size=size, mode="bilinear", align_corners=False, antialias=antialias)
    out = out.clamp(0.0, 1.0).to(dtype)
    return out[0] if unbatched else out


def resize_depth(depth: torch.Tensor, size: Sequence[int]) -> torch.Tensor:
    """Resize ``(1, H, W)`` / ``(B, 1, H, W)`` depth by nearest neighbour at pixel centres.

    Every output pixel holds the depth of one input pixel (0, NaN and inf stay unknown): see
    :func:`resize_sample` for why depth is not interpolated.

    Example:
        >>> resize_depth(torch.tensor([[[1.0, 2.0, 0.0, 4.0]]]), (1, 2))
        tensor([[[2., 4.]]])
    """
    size = check_image_size(size, "size")
    if tuple(depth.shape[-2:]) == size:
        return depth
    x, unbatched = _as_batch(depth, "depth")
    out = _nearest(x if x.is_floating_point() else x.float(), size)
    return out[0] if unbatched else out


def resize_flow(
    flow: torch.Tensor, size: Sequence[int], valid: torch.Tensor | None = None
) -> torch.Tensor | tuple[torch.Tensor, torch.Tensor]:
    """Resize ``(2, H, W)`` / ``(B, 2, H, W)`` flow; displacements scale with the image.

    **Convention:** a displacement du becomes du·s_x (s_x = W'/W), dv becomes dv·s_y: under
    u' = (u + 0.5)·s − 0.5 the offset cancels in a difference. Sampling is nearest at pixel centres, like
    depth and ``valid`` (see :func:`resize_sample`), so non-finite (unknown) flow stays where it was.

    Returns:
        The resized flow, and the resized ``valid`` mask (bool) when one is given.

    Example:
        >>> flow = torch.tensor([4.0, 2.0]).view(2, 1, 1).expand(2, 2, 4)
        >>> resize_flow(flow, (1, 2))[:, 0, 0]  # du x 2/4, dv x 1/2
        tensor([2., 1.])
    """
    size = check_image_size(size, "size")
    x, unbatched = _as_batch(flow, "flow")
    height, width = x.shape[-2:]
    if (height, width) != size:
        scale = torch.tensor([size[1] / width, size[0] / height], dtype=x.dtype, device=x.device)
        x = _nearest(x, size) * scale.view(1, 2, 1, 1)
    out = x[0] if unbatched else x
    if valid is None:
        return out
    return out, _resize_valid(valid, size)


def _resize_valid(valid: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    """``valid`` (bool, (1, H, W) or (B, 1, H, W)) resized by nearest neighbour at pixel centres."""
    if tuple(valid.shape[-2:]) == size:
        return valid
    v, unbatched = _as_batch(valid, "valid")
    v = _nearest(v, size).to(torch.bool)
    return v[0] if unbatched else v


def resize_sample(sample: Mapping[str, Any], size: Sequence[int], antialias: bool = True) -> dict[str, Any]:
    """Resize a sample or a batch of samples: images, depths, flow, ``valid`` and ``camera_matrix`` together.

    The one resize policy of movo (readers delivering ``image_size``, input representations resizing to
    their network's ``input_size``, the photometric loss's pyramid):

    - ``image``, ``image_next``: bilinear, antialiased when shrinking (:func:`resize_image`). Images are
      signals; averaging neighbours is what a smaller camera would have seen.
    - ``depth``, ``depth_next``, ``flow``, ``valid``: nearest neighbour at pixel centres, one input pixel
      per output pixel, the same pixel for all four. They are measurements of a scene point, not signals:
      interpolating depth across an occlusion edge invents a point on neither surface, and flow and depth
      interpolated separately are no longer the flow of that depth, so a rigid scene's motion maps lose
      their defining property at every edge (t_x = -d·Δx of a mix of two pixels is not the mix of their
      t_x). Nearest keeps every resized pixel a real (flow, depth, valid) triple, so the geometry ops hold
      on resized samples exactly as on native ones, unknown values (0 depth, NaN flow) neither spread into
      known ones nor get filled, and invalid pixels stay invalid. Flow is scaled by the size ratio
      (:func:`resize_flow`).
    - ``camera_matrix``: :func:`movo.geometry.resize_camera_matrix` with s_x = W'/W, s_y = H'/H.
    - every other key (poses, names, timestamps) is passed on unchanged.

    **Convention:** the pixel-centre rule of docs/conventions.md u' = (u + 0.5)·s − 0.5 throughout. The
    mapping is differentiable for floating inputs: a flow or depth network before a resizing representation
    gets the gradient of the pixels it sampled.

    Args:
        sample: one sample (``(C, H, W)`` maps, ``(3, 3)`` K) or a batch (``(B, C, H, W)``, ``(B, 3, 3)``).
        size: ``(H', W')``.
        antialias: low-pass images before shrinking (off for ONNX exports; depth, flow and ``valid`` are
            never filtered).

    Returns:
        A new dict; entries that do not change are the same tensors.

    Raises:
        ValueError: ``size`` is not (H, W), the sample has no map to resize, or its maps disagree in (H, W).

    Example:
        >>> K = torch.tensor([[100.0, 0.0, 49.5], [0.0, 100.0, 24.5], [0.0, 0.0, 1.0]])
        >>> sample = {"flow": torch.ones(2, 50, 100), "camera_matrix": K}
        >>> half = resize_sample(sample, (25, 50))
        >>> half["flow"][:, 0, 0], half["camera_matrix"][0]
        (tensor([0.5000, 0.5000]), tensor([50.0000,  0.0000, 24.5000]))
    """
    size = check_image_size(size, "size")
    present = [key for key in SPATIAL_KEYS if key in sample]
    if not present:
        raise ValueError(f"the sample has none of the keys {list(SPATIAL_KEYS)} to resize")
    in_size = tuple(sample[present[0]].shape[-2:])
    for key in present[1:]:
        if tuple(sample[key].shape[-2:]) != in_size:
            raise ValueError(
                f"sample[{key!r}] is {tuple(sample[key].shape[-2:])} (H, W) but "
                f"sample[{present[0]!r}] is {in_size}"
            )
    out = dict(sample)
    if in_size == size:
        return out
    for key in ("image", "image_next"):
        if key in sample:
            out[key] = resize_image(sample[key], size, antialias)
    for key in ("depth", "depth_next"):
        if key in sample:
            out[key] = resize_depth(sample[key], size)
    if "flow" in sample:
        out["flow"] = resize_flow(sample["flow"], size)
    if "valid" in sample:
        out["valid"] = _resize_valid(sample["valid"], size)
    if "camera_matrix" in sample:
        out["camera_matrix"] = resize_camera_matrix(
            sample["camera_matrix"], size[1] / in_size[1], size[0] / in_size[0]
        )
    return out
