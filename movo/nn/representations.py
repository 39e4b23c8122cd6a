"""Input representations: modules turning a batch of frame pairs into the network input (B, C, H, W).

Each representation reads the batched sample-schema keys of docs/conventions.md (``flow``, ``depth``,
``depth_next``, ``image``, ``image_next``, ``camera_matrix``, ``valid``) and exposes ``out_channels``. They
are ``nn.Module``s without parameters, differentiable with respect to their float inputs, so a flow or depth
network placed before them trains end to end. The registry :data:`REPRESENTATIONS` names them for
:func:`build_representation` (and the Lightning task's ``input``). The ops they are made of live in
:mod:`movo.geometry` (motion maps, disparity, depth flow, grids) and :mod:`movo.sample` (batch checks and the
resize).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import torch
from torch import nn

from movo import sample as schema
from movo.geometry import (
    PAPER_4_CHANNELS,
    MotionMapLayer,
    depth_flow,
    disparity_from_depth,
    motion_maps,
    normalized_grid,
    resolve_channels,
    valid_depth,
)
from movo.geometry._checks import check_image_size

__all__ = [
    "REPRESENTATIONS",
    "InputRepresentation",
    "FlowRepresentation",
    "FlowDisparityRepresentation",
    "MotionMapRepresentation",
    "RGBDRepresentation",
    "FlowDepthFlowRepresentation",
    "build_representation",
    "normalize_per_sample",
]


def _finite_or_zero(x: torch.Tensor) -> torch.Tensor:
    return torch.where(torch.isfinite(x), x, torch.zeros_like(x))


def normalize_per_sample(x: torch.Tensor, eps: float = 1e-6) -> torch.Tensor:
    r"""Divide each channel of each sample by its root mean square over the image.

    .. math:: \hat{x}_{b,c} = x_{b,c} / \sqrt{\operatorname{mean}_{h,w} x_{b,c}^2 + \epsilon}

    **Convention:** the scale is not subtracted or learnt; a channel that is zero stays zero. This removes
    the absolute magnitude of each channel (e.g. flow magnitude, hence translation speed), so use it for
    inputs whose scale the network must not rely on, or together with a loss that ignores scale.

    Args:
        x: (B, C, H, W).
        eps: added under the square root.

    Returns:
        (B, C, H, W).
    """
    rms = x.square().mean(dim=(-2, -1), keepdim=True).add(eps).sqrt()  # B x C x 1 x 1
    return x / rms


class InputRepresentation(nn.Module):
    """Base class: check and optionally resize the batch, compute channels, scale them.

    Subclasses set ``required_keys`` and ``out_channels`` and implement ``compute``.

    **Convention:** with ``input_size`` set, batches of another size are resized first, the keys the
    representation reads only, by ``movo.sample.resize_sample`` (bilinear images; nearest depth, flow
    and ``valid``; rescaled flow and K: the resize of every sample in movo); without it the batch must
    already be at the network's size (the network checks).
    ``scale`` multiplies the channels by constants (one per channel, or one for all); ``normalize=True``
    then divides each channel of each sample by its RMS (``normalize_per_sample``). ``mask_invalid``
    sets the output to 0 where the batch's ``valid`` is False.

    Args:
        input_size: (H, W) of the network, or ``None`` for no resizing.
        normalize: per-sample, per-channel RMS scaling.
        scale: constant per-channel factors, or ``None``.
        mask_invalid: zero the output where ``batch["valid"]`` is False.
        antialias: antialiased resizing of images (depth, flow and ``valid`` are never filtered); the
            attribute can be switched off before an ONNX export (ONNX has no antialiased resize), which
            changes resized images slightly.
    """

    required_keys: tuple[str, ...] = ()
    out_channels: int = 0

    def __init__(
        self,
        input_size: Sequence[int] | None = None,
        normalize: bool = False,
        scale: float | Sequence[float] | None = None,
        mask_invalid: bool = False,
        antialias: bool = True,
    ) -> None:
        super().__init__()
        self.input_size = None if input_size is None else check_image_size(input_size, "input_size")
        self.normalize = bool(normalize)
        self.mask_invalid = bool(mask_invalid)
        self.antialias = bool(antialias)
        if scale is None:
            self.register_buffer("scale", None, persistent=False)
        else:
            values = [float(scale)] if isinstance(scale, int | float) else [float(s) for s in scale]
            if len(values) not in (1, self.out_channels):
                raise ValueError(
                    f"scale must be one number or {self.out_channels} numbers (one per channel), "
                    f"got {len(values)}"
                )
            self.register_buffer("scale", torch.tensor(values).view(1, -1, 1, 1), persistent=False)

    @property
    def batch_keys(self) -> tuple[str, ...]:
        """The batch keys the representation reads."""
        return self.required_keys + (("valid",) if self.mask_invalid else ())

    def check_batch(self, batch: Mapping[str, torch.Tensor]) -> None:
        """Raise a ``KeyError``/``ValueError`` naming the missing or malformed key."""
        schema.check_batch(batch, self.batch_keys, type(self).__name__)

    def compute(self, batch: Mapping[str, torch.Tensor]) -> torch.Tensor:
        raise NotImplementedError

    def forward(self, batch: Mapping[str, torch.Tensor]) -> torch.Tensor:
        self.check_batch(batch)
        if self.input_size is not None:
            read = {key: batch[key] for key in self.batch_keys}
            batch = schema.resize_sample(read, self.input_size, self.antialias)
        x = self.compute(batch)
        if self.scale is not None:
            x = x * self.scale.to(device=x.device, dtype=x.dtype)
        if self.mask_invalid:
            x = x * batch["valid"].to(x.dtype)
        if self.normalize:
            x = normalize_per_sample(x)
        return x

    def extra_repr(self) -> str:
        return f"out_channels={self.out_channels}, input_size={self.input_size}, normalize={self.normalize}"


class FlowRepresentation(InputRepresentation):
    """Optical flow as the network input: 2 channels (du, dv) in pixels, non-finite entries set to 0.

    Example:
        >>> rep = FlowRepresentation()
        >>> rep({"flow": torch.ones(1, 2, 4, 5)}).shape
        torch.Size([1, 2, 4, 5])
    """

    required_keys = ("flow",)
    out_channels = 2

    def compute(self, batch: Mapping[str, torch.Tensor]) -> torch.Tensor:
        return _finite_or_zero(batch["flow"])


class FlowDisparityRepresentation(InputRepresentation):
    """Flow and disparity: 3 channels (du, dv, 1 / depth), disparity 0 where depth is invalid.

    Example:
        >>> rep = FlowDisparityRepresentation()
        >>> rep({"flow": torch.zeros(1, 2, 1, 1), "depth": torch.full((1, 1, 1, 1), 4.0)}).flatten()
        tensor([0.0000, 0.0000, 0.2500])
    """

    required_keys = ("flow", "depth")
    out_channels = 3

    def compute(self, batch: Mapping[str, torch.Tensor]) -> torch.Tensor:
        return torch.cat([_finite_or_zero(batch["flow"]), disparity_from_depth(batch["depth"])], dim=1)


class MotionMapRepresentation(InputRepresentation):
    """Motion maps (docs/conventions.md) computed on the fly by :class:`movo.geometry.MotionMapLayer`.

    7 channels (t_x, t_y, t_z|x, t_z|y, r_x, r_y, r_z) by default, or the ones named in ``channels``
    (the paper's DISCOMAN input is :data:`movo.geometry.PAPER_4_CHANNELS`, t_x, t_y, r_x, r_y: the
    ``"motion_maps_4"`` representation). Differentiable with respect to flow and depth, so a flow or depth
    network placed before it trains end to end. Degenerate entries get the layer's ``fill_value`` (0).

    Args:
        channels: names or indices of :data:`movo.geometry.MOTION_MAP_CHANNELS`, or ``None`` for all 7.
        eps: singularity threshold of :class:`movo.geometry.MotionMapLayer`.
        fill_value: value of degenerate entries.
        **options: :class:`InputRepresentation`'s (``input_size``, ``normalize``, ``scale``,
            ``mask_invalid``, ``antialias``).

    Example:
        >>> build_representation("motion_maps_4").out_channels
        4
    """

    required_keys = ("flow", "depth", "camera_matrix")

    def __init__(
        self,
        channels: Sequence[str | int] | None = None,
        eps: float = 1e-3,
        fill_value: float = 0.0,
        **options: Any,
    ) -> None:
        indices = resolve_channels(channels)
        self.out_channels = len(indices)
        super().__init__(**options)
        self.layer = MotionMapLayer(channels=list(indices), eps=eps, fill_value=fill_value)
        self.channels = self.layer.channel_names

    def compute(self, batch: Mapping[str, torch.Tensor]) -> torch.Tensor:
        if torch.jit.is_tracing() or torch.onnx.is_in_onnx_export():
            # The layer's cached grid would be recorded as a constant, freezing the intrinsics of the
            # example input into a traced or exported graph: trace the computation from K instead.
            layer = self.layer
            return motion_maps(
                batch["flow"],
                batch["depth"],
                batch["camera_matrix"],
                channels=layer.channels,
                eps=layer.eps,
                fill_value=layer.fill_value,
            )
        return self.layer(batch["flow"], batch["depth"], batch["camera_matrix"])


class RGBDRepresentation(InputRepresentation):
    """RGB-D of both frames with coordinate grids, the input of RTN's pose network.

    Channels: ``image`` (3), ``image_next`` (3), ``depth`` (1), ``depth_next`` (1, when
    ``use_depth_next``), then the normalized camera coordinates x = (u - cx)/fx and y = (v - cy)/fy
    (2; CoordConv-style grids that carry the intrinsics): 10 channels by default, 9 without ``depth_next``.
    Invalid depth is 0; with ``disparity=True`` depth channels are 1 / depth instead.

    Args:
        use_depth_next: include the depth of frame t+1.
        disparity: give depth as disparity 1 / depth (0 where invalid).
        **options: :class:`InputRepresentation`'s (``input_size``, ``normalize``, ``scale``,
            ``mask_invalid``, ``antialias``).
    """

    def __init__(self, use_depth_next: bool = True, disparity: bool = False, **options: Any) -> None:
        self.use_depth_next = bool(use_depth_next)
        self.disparity = bool(disparity)
        self.required_keys = (
            ("image", "image_next", "depth")
            + (("depth_next",) if self.use_depth_next else ())
            + ("camera_matrix",)
        )
        self.out_channels = 10 if self.use_depth_next else 9
        super().__init__(**options)

    def _depth(self, depth: torch.Tensor) -> torch.Tensor:
        if self.disparity:
            return disparity_from_depth(depth)
        return torch.where(valid_depth(depth), depth, torch.zeros_like(depth))

    def compute(self, batch: Mapping[str, torch.Tensor]) -> torch.Tensor:
        image = batch["image"]
        parts = [image, batch["image_next"].to(image.dtype), self._depth(batch["depth"]).to(image.dtype)]
        if self.use_depth_next:
            parts.append(self._depth(batch["depth_next"]).to(image.dtype))
        height, width = image.shape[-2:]
        camera_matrix = batch["camera_matrix"].to(image.dtype)
        grid = normalized_grid(height, width, camera_matrix, dtype=image.dtype)  # B x H x W x 2
        parts.append(grid.permute(0, 3, 1, 2))  # B x 2 x H x W
        return torch.cat(parts, dim=1)


class FlowDepthFlowRepresentation(InputRepresentation):
    """Flow and depth flow, the input of 3D-Flow / L-VO: 3 channels (du, dv, Δd).

    Δd is :func:`movo.geometry.depth_flow` (0 where it is invalid); non-finite flow entries are set to 0.
    """

    required_keys = ("flow", "depth", "depth_next")
    out_channels = 3

    def compute(self, batch: Mapping[str, torch.Tensor]) -> torch.Tensor:
        flow = _finite_or_zero(batch["flow"])
        delta, _ = depth_flow(batch["depth"], batch["depth_next"], flow)
        return torch.cat([flow, delta.to(flow.dtype)], dim=1)


def _motion_maps_4(**kwargs) -> MotionMapRepresentation:
    kwargs.setdefault("channels", PAPER_4_CHANNELS)
    return MotionMapRepresentation(**kwargs)


#: Representation names accepted by :func:`build_representation`.
REPRESENTATIONS: dict[str, Callable[..., InputRepresentation]] = {
    "flow": FlowRepresentation,
    "flow_disparity": FlowDisparityRepresentation,
    "motion_maps": MotionMapRepresentation,
    "motion_maps_4": _motion_maps_4,
    "rgbd": RGBDRepresentation,
    "flow_depth_flow": FlowDepthFlowRepresentation,
}


def build_representation(name: str, **kwargs) -> InputRepresentation:
    """Build an input representation by name: one of :data:`REPRESENTATIONS`.

    Example:
        >>> build_representation("flow_disparity").out_channels
        3
    """
    if name not in REPRESENTATIONS:
        raise ValueError(f"unknown representation {name!r}; choose one of {sorted(REPRESENTATIONS)}")
    return REPRESENTATIONS[name](**kwargs)
