"""The scene motion decomposition: seven motion maps from optical flow, depth and intrinsics.

Each map reads one degree of freedom of the camera motion off the flow of a rigid scene (Slinko et al.,
2019; formulas and channel order in docs/conventions.md). This module computes the maps and their validity
masks; it reads no files and knows nothing of training.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from movo.geometry._checks import (
    MAX_NORMALIZED_COORDINATE,
    check_eps,
    check_inputs,
    check_intrinsics,
    check_same_device,
    check_shape,
    check_tensor,
    compute_dtype,
    upcast,
)
from movo.geometry._motion_map_kernels import MotionMapsFunction, maps_forward
from movo.geometry.camera import normalized_grid

__all__ = [
    "MOTION_MAP_CHANNELS",
    "PAPER_4_CHANNELS",
    "MotionMapLayer",
    "motion_maps",
    "resolve_channels",
    "to_paper_convention",
]

#: Names of the seven maps, in channel order (the order of the paper authors' 7-channel files).
MOTION_MAP_CHANNELS: tuple[str, ...] = ("t_x", "t_y", "t_z|x", "t_z|y", "r_x", "r_y", "r_z")

#: The 4-channel subset the paper feeds its network on DISCOMAN.
PAPER_4_CHANNELS: tuple[str, ...] = ("t_x", "t_y", "r_x", "r_y")


def resolve_channels(channels: Sequence[str | int] | str | int | None) -> tuple[int, ...]:
    """Channel indices of a selection given by names (``"t_x"``, ``"r_z"``, ...) or indices 0..6.

    Args:
        channels: ``None`` for all seven, or names / indices in :data:`MOTION_MAP_CHANNELS`; a single name
            or index is accepted too.

    Returns:
        the indices, in the order given.

    Example:
        >>> resolve_channels(["t_x", "t_y", "r_x", "r_y"])
        (0, 1, 4, 5)
    """
    if channels is None:
        return tuple(range(len(MOTION_MAP_CHANNELS)))
    if isinstance(channels, str | int):
        channels = [channels]
    indices = []
    for channel in channels:
        if isinstance(channel, str):
            if channel not in MOTION_MAP_CHANNELS:
                raise ValueError(
                    f"channels: unknown motion map {channel!r}, expected one of {MOTION_MAP_CHANNELS}"
                )
            indices.append(MOTION_MAP_CHANNELS.index(channel))
        elif isinstance(channel, int) and not isinstance(channel, bool) and 0 <= channel < 7:
            indices.append(channel)
        else:
            raise ValueError(f"channels: {channel!r} is neither a motion map name nor an index 0..6")
    if not indices:
        raise ValueError("channels must select at least one motion map")
    return tuple(indices)


def motion_maps(
    flow: torch.Tensor,
    depth: torch.Tensor,
    camera_matrix: torch.Tensor,
    *,
    channels: Sequence[str | int] | None = None,
    return_mask: bool = False,
    eps: float = 1e-3,
    fill_value: float = 0.0,
    grid: torch.Tensor | None = None,
    _check_grid: bool = True,
) -> torch.Tensor | tuple[torch.Tensor, torch.Tensor]:
    r"""Decompose a flow field with depth into one motion map per degree of freedom.

    With :math:`(x, y)` the normalized coordinates of pixel :math:`p`, :math:`\Delta x = du / f_x`,
    :math:`\Delta y = dv / f_y`, :math:`x' = x + \Delta x`, :math:`y' = y + \Delta y` and :math:`d` the depth:

    .. math::
        t_x = -d \Delta x, \quad t_y = -d \Delta y, \quad t_{z|x} = \frac{d \Delta x}{x'}, \quad
        t_{z|y} = \frac{d \Delta y}{y'},

        r_x = \arctan y' - \arctan y, \quad r_y = \arctan x - \arctan x', \quad
        r_z = -\operatorname{atan2}(x y' - y x', x x' + y y').

    For a rigid scene and a camera motion with a single non-zero DoF, the map of that DoF equals its value
    at every valid pixel. The angle differences are evaluated as
    :math:`\arctan a' - \arctan a = \operatorname{atan2}(\Delta a, 1 + a a')`, which is exact for all
    :math:`a, a'` (it has the same sine and cosine signs) and keeps full precision for small flows; the cross
    product of :math:`r_z` as :math:`x \Delta y - y \Delta x`.

    Convention:
        - flow is forward t -> t+1 in pixels (channel 0 = du, 1 = dv), depth the metric z-depth of frame t,
          ``camera_matrix`` the pixel K with zero skew (the policy of ``docs/geometry.md``, "Bad input");
          maps are in metres (t_*) and radians (r_*), with the sign of the camera motion ``T_rel`` (the pose
          of camera t+1 in camera t).
        - degenerate entries, set to ``fill_value`` and ``False`` in the mask: every map where the flow is
          not within 2e6 focal lengths (:math:`|\Delta x|, |\Delta y| \le 2 \cdot 10^6`; NaN, inf and
          overflowing flows included); the translation maps where the depth is not a measurement
          (:math:`0 < d \le 10^{10}`, :func:`~movo.geometry.valid_depth`); ``t_z|x`` where
          :math:`|x'| < \epsilon`; ``t_z|y`` where :math:`|y'| < \epsilon`; ``r_z`` where
          :math:`x^2 + y^2 < \epsilon^2` or :math:`x'^2 + y'^2 < \epsilon^2` (the principal point).
        - values and gradients (with respect to flow and depth) are finite for every input: degenerate
          entries are replaced before any division or ``atan2`` (the double-``where`` rule), so NaN / inf
          inputs and singular pixels get zero gradient, and the bounds above keep every finite product in
          float32's range.
        - computed in at least float32; the result has the promoted dtype of ``flow`` and ``depth`` and, for
          float16 / bfloat16, is clamped to that dtype's finite range (and so are the gradients that flow
          back to half-precision inputs).
        - when flow or depth need a gradient and ``camera_matrix`` does not, a hand-written backward is
          used, which keeps only flow and depth for the backward pass (derivatives in ``docs/geometry.md``).

    Args:
        flow: ``(B, 2, H, W)`` forward optical flow in pixels.
        depth: ``(B, 1, H, W)`` metric depth of frame t; 0, negative, NaN, inf = unknown.
        camera_matrix: ``(B, 3, 3)`` pixel intrinsics K.
        channels: the maps to compute, names or indices of :data:`MOTION_MAP_CHANNELS` (default: all 7, in
            order), e.g. :data:`PAPER_4_CHANNELS`.
        return_mask: also return the per-channel validity mask.
        eps: threshold of the singular row / column and of the principal point, in normalized coordinates
            (1e-3 is 0.7 px at KITTI's f = 718 px); a finite number >= 1e-6.
        fill_value: value of degenerate entries.
        grid: optional ``(B, 2, H, W)`` (or ``(1, 2, H, W)``) normalized coordinates ``(x, y)`` of the pixels,
            to reuse across calls (:class:`MotionMapLayer` caches it); must match ``camera_matrix`` and hold
            finite values within +-1e6 (checked).

    Returns:
        maps ``(B, C, H, W)`` with C = ``len(channels)``, and with ``return_mask`` a bool mask of the same
        shape (True = valid).

    Example:
        >>> K = torch.tensor([[[100.0, 0.0, 2.0], [0.0, 100.0, 2.0], [0.0, 0.0, 1.0]]])
        >>> flow = torch.zeros(1, 2, 5, 5)
        >>> flow[:, 0] = -1.0  # the camera moved 0.1 m right at 10 m depth
        >>> maps = motion_maps(flow, torch.full((1, 1, 5, 5), 10.0), K, channels=["t_x", "t_y"])
        >>> maps[0, 0, 2, 2]
        tensor(0.1000)
    """
    check_inputs(
        flow=(flow, ["B", 2, "H", "W"]),
        depth=(depth, ["B", 1, "H", "W"]),
        camera_matrix=(camera_matrix, ["B", 3, 3]),
    )
    check_intrinsics(camera_matrix, image_size=tuple(flow.shape[-2:]))
    if grid is not None:
        check_tensor(grid, "grid")
        check_shape(grid, "grid", ["B", 2, "H", "W"])
        if grid.shape[-2:] != flow.shape[-2:] or grid.shape[0] not in (1, flow.shape[0]):
            raise ValueError(
                f"grid must be (B or 1, 2, H, W) like flow {tuple(flow.shape)}, got {tuple(grid.shape)}"
            )
        check_same_device(flow=flow, grid=grid)
        if _check_grid and not (torch.compiler.is_compiling() or torch.jit.is_tracing()):
            if not bool((grid.detach().abs() <= MAX_NORMALIZED_COORDINATE).all()):  # NaN fails too
                raise ValueError(
                    f"grid must hold finite normalized coordinates within +-{MAX_NORMALIZED_COORDINATE:g}"
                )
    check_eps(eps)
    indices = resolve_channels(channels)

    out_dtype = torch.promote_types(flow.dtype, depth.dtype)
    dtype = compute_dtype(flow, depth, camera_matrix)
    batch, _, height, width = flow.shape
    K = camera_matrix.to(dtype)
    fx, fy = K[:, 0, 0].view(batch, 1, 1, 1), K[:, 1, 1].view(batch, 1, 1, 1)
    if grid is None:
        # Not normalized_grid: without a cached grid (torch.compile, tracing, learned K) this runs in every
        # call, and x depends on the column only (B x 1 x 1 x W), y on the row only (B x 1 x H x 1), so
        # W + H values broadcast in the formulas where the full grid would be 2·H·W (the same formula).
        u = torch.arange(width, device=flow.device, dtype=dtype).view(1, 1, 1, width)
        v = torch.arange(height, device=flow.device, dtype=dtype).view(1, 1, height, 1)
        x = (u - K[:, 0, 2].view(batch, 1, 1, 1)) / fx
        y = (v - K[:, 1, 2].view(batch, 1, 1, 1)) / fy
    else:
        x, y = grid.to(dtype)[:, 0:1], grid.to(dtype)[:, 1:2]

    flow = upcast(flow, dtype)
    depth = upcast(depth, dtype)
    need_mask = return_mask or fill_value != 0.0
    hand_written_backward = (
        torch.is_grad_enabled()
        and (flow.requires_grad or depth.requires_grad)
        and not (K.requires_grad or x.requires_grad or y.requires_grad)
        and not torch.jit.is_tracing()
    )
    if not hand_written_backward:
        # No gradient needed, learned intrinsics (autograd differentiates the expressions, K included), or a
        # TorchScript / ONNX trace (which would record the Python autograd.Function as an opaque node).
        sanitize_first = K.requires_grad or x.requires_grad or y.requires_grad
        values, masks = maps_forward(flow, depth, x, y, fx, fy, indices, eps, need_mask, sanitize_first)
        result = torch.cat(values, dim=1)  # B x C x H x W
        mask = torch.cat(masks, dim=1) if need_mask else None
    else:
        result, mask = MotionMapsFunction.apply(flow, depth, x, y, fx, fy, indices, eps, need_mask)
    if fill_value != 0.0:
        result = torch.where(mask, result, torch.full((), fill_value, dtype=dtype, device=flow.device))
    if out_dtype in (torch.float16, torch.bfloat16):
        limit = torch.finfo(out_dtype).max
        result = result.clamp(-limit, limit)
    result = result.to(out_dtype)
    if return_mask:
        return result, mask
    return result


class MotionMapLayer(nn.Module):
    """:func:`motion_maps` as a parameter-free layer, caching the normalized coordinate grid.

    Drop it in front of a pose network that takes flow and depth, e.g.
    ``net(MotionMapLayer(channels=PAPER_4_CHANNELS)(flow, depth, K))``.

    Convention:
        - same maps, masks, dtypes and degenerate values as :func:`motion_maps`.
        - the grid of normalized coordinates is cached per (H, W, K, device, dtype) and rebuilt when any of
          them changes; it is not cached when ``camera_matrix`` requires grad (so learned intrinsics get their
          gradient) or while ``torch.compile`` traces the layer (the compiled kernel builds it inline).

    Args:
        channels: the maps to compute (default all 7), names or indices of :data:`MOTION_MAP_CHANNELS`.
        return_mask: ``forward`` also returns the per-channel validity mask.
        eps: singularity threshold in normalized coordinates, see :func:`motion_maps`.
        fill_value: value of degenerate entries.

    Example:
        >>> layer = MotionMapLayer(channels=PAPER_4_CHANNELS)
        >>> K = torch.tensor([[[50.0, 0.0, 3.5], [0.0, 50.0, 2.5], [0.0, 0.0, 1.0]]]).expand(2, 3, 3)
        >>> layer(torch.zeros(2, 2, 6, 8), torch.ones(2, 1, 6, 8), K).shape
        torch.Size([2, 4, 6, 8])
    """

    def __init__(
        self,
        channels: Sequence[str | int] | None = None,
        return_mask: bool = False,
        eps: float = 1e-3,
        fill_value: float = 0.0,
    ) -> None:
        super().__init__()
        self.channels = resolve_channels(channels)
        self.return_mask = return_mask
        check_eps(eps)
        self.eps = eps
        self.fill_value = fill_value
        self._grid_key: tuple | None = None
        self._grid_camera: torch.Tensor | None = None
        self._grid: torch.Tensor | None = None

    @property
    def out_channels(self) -> int:
        """Number of maps the layer returns."""
        return len(self.channels)

    @property
    def channel_names(self) -> tuple[str, ...]:
        """Names of the maps the layer returns, in order."""
        return tuple(MOTION_MAP_CHANNELS[i] for i in self.channels)

    def extra_repr(self) -> str:
        return f"channels={self.channel_names}, return_mask={self.return_mask}, eps={self.eps}"

    def _cached_grid(
        self, flow: torch.Tensor, depth: torch.Tensor, camera_matrix: torch.Tensor
    ) -> torch.Tensor | None:
        if (
            torch.compiler.is_compiling()
            or torch.jit.is_tracing()  # ONNX / TorchScript: a cached grid would become a constant
            or getattr(camera_matrix, "requires_grad", False)
        ):
            return None
        for x, ndim in ((flow, 4), (depth, 4), (camera_matrix, 3)):
            if not (isinstance(x, torch.Tensor) and x.is_floating_point() and x.ndim == ndim):
                return None  # motion_maps raises the error naming the argument
        if camera_matrix.device != flow.device:
            return None
        dtype = compute_dtype(flow, depth, camera_matrix)  # the dtype motion_maps computes in
        key = (flow.shape[-2], flow.shape[-1], camera_matrix.shape[0], flow.device, dtype)
        if (
            key != self._grid_key
            or self._grid_camera is None
            or self._grid_camera.device != camera_matrix.device
            or not torch.equal(self._grid_camera, camera_matrix.to(self._grid_camera.dtype))
        ):
            height, width = key[:2]
            grid = normalized_grid(height, width, camera_matrix.to(dtype))  # B x H x W x 2
            self._grid = grid.permute(0, 3, 1, 2).contiguous()  # B x 2 x H x W
            self._grid_camera = camera_matrix.detach().to(dtype).clone()
            self._grid_key = key
        return self._grid

    def forward(
        self, flow: torch.Tensor, depth: torch.Tensor, camera_matrix: torch.Tensor
    ) -> torch.Tensor | tuple[torch.Tensor, torch.Tensor]:
        """Motion maps of ``flow (B, 2, H, W)``, ``depth (B, 1, H, W)``, ``camera_matrix (B, 3, 3)``."""
        grid = self._cached_grid(flow, depth, camera_matrix)
        return motion_maps(
            flow,
            depth,
            camera_matrix,
            channels=self.channels,
            return_mask=self.return_mask,
            eps=self.eps,
            fill_value=self.fill_value,
            grid=grid,
            _check_grid=False,  # built from the camera matrix that motion_maps checks
        )


def to_paper_convention(maps: torch.Tensor) -> torch.Tensor:
    """movo's motion maps in the sign convention of the paper (and of its authors' 7-channel files).

    What it does, exactly: returns ``-maps``, every channel negated, nothing else. The paper writes the maps
    for the scene moving relative to a static camera, which for a single-DoF motion is the camera motion
    with the opposite sign. Its normalization of flow and pixel grids by the image size changes no value:
    the paper's intrinsics are divided by the same sizes (fx / W, fy / H, cx / W, cy / H, see
    :func:`~movo.geometry.to_paper_intrinsics`), so ``x = (u / W - cx / W) / (fx / W) = (u - cx) / fx``
    and ``Δx = (du / W) / (fx / W) = du / fx`` are movo's quantities, and the channel order is already the
    one of those files. The operation is its own inverse: apply it to the authors' maps to compare them with
    movo's. ``fill_value = 0`` degenerate entries stay 0; masks need no conversion.

    Args:
        maps: ``(B, C, H, W)`` maps from :func:`motion_maps` (any channel subset).

    Returns:
        ``(B, C, H, W)``.

    Example:
        >>> to_paper_convention(torch.tensor([0.5, -0.1]).view(1, 2, 1, 1)).flatten()
        tensor([-0.5000,  0.1000])
    """
    check_tensor(maps, "maps")
    check_shape(maps, "maps", ["B", "C", "H", "W"])
    return -maps
