"""The scene motion decomposition: seven motion maps from optical flow, depth and intrinsics.

Each map reads one degree of freedom of the camera motion off the flow of a rigid scene (Slinko et al.,
2019; formulas and channel order in DESIGN.md). This module computes the maps and their validity masks; it
reads no files and knows nothing of training.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from movo.geometry._checks import (
    MAX_DEPTH,
    MAX_NORMALIZED_COORDINATE,
    MAX_NORMALIZED_FLOW,
    check_eps,
    check_inputs,
    check_intrinsics,
    check_same_device,
    check_shape,
    check_tensor,
    compute_dtype,
    upcast,
)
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
          (:math:`0 < d \le 10^{10}`, :func:`~movo.geometry.camera.valid_depth`); ``t_z|x`` where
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
        # W + H values broadcast in the formulas where the full grid would be 2·H·W (same values).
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
        values, masks = _maps_forward(flow, depth, x, y, fx, fy, indices, eps, need_mask, sanitize_first)
        result = torch.cat(values, dim=1)  # B x C x H x W
        mask = torch.cat(masks, dim=1) if need_mask else None
    else:
        result, mask = _MotionMaps.apply(flow, depth, x, y, fx, fy, indices, eps, need_mask)
    if fill_value != 0.0:
        result = torch.where(mask, result, torch.full((), fill_value, dtype=dtype, device=flow.device))
    if out_dtype in (torch.float16, torch.bfloat16):
        limit = torch.finfo(out_dtype).max
        result = result.clamp(-limit, limit)
    result = result.to(out_dtype)
    if return_mask:
        return result, mask
    return result


def _validity(
    flow: torch.Tensor,
    depth: torch.Tensor,
    fx: torch.Tensor,
    fy: torch.Tensor,
    sanitize_first: bool = False,
) -> tuple[torch.Tensor, ...]:
    """``flow_ok, depth_ok`` and the safe inputs ``dx, dy`` (normalized flow) and ``d``, 0 where invalid.

    The flow is usable where the normalized flow is within ``MAX_NORMALIZED_FLOW`` (2e6, the largest
    displacement between two points within the frustum ``|x| <= 1e6``; NaN, inf and overflowing flows fail
    the comparison), the depth where ``0 < d <= MAX_DEPTH``. With the pixels' coordinates within 1e6
    (``check_intrinsics``), every product of the maps and of their derivatives stays inside float32's range.
    ``sanitize_first`` replaces the invalid flow before the division by the focal length, for autograd with
    respect to K (whose derivative ``-du / f^2`` would be NaN or inf there); otherwise the quotient is
    replaced, which is cheaper.
    """
    zero = torch.zeros((), dtype=flow.dtype, device=flow.device)
    du, dv = flow[:, 0:1], flow[:, 1:2]
    dx, dy = du / fx, dv / fy
    flow_ok = (dx.abs() <= MAX_NORMALIZED_FLOW) & (dy.abs() <= MAX_NORMALIZED_FLOW)  # B x 1 x H x W
    if sanitize_first:
        dx, dy = torch.where(flow_ok, du, zero) / fx, torch.where(flow_ok, dv, zero) / fy
    else:
        dx, dy = torch.where(flow_ok, dx, zero), torch.where(flow_ok, dy, zero)
    depth_ok = (depth > 0) & (depth <= MAX_DEPTH)  # NaN fails both
    return flow_ok, depth_ok, dx, dy, torch.where(depth_ok, depth, zero)


def _maps_forward(
    flow: torch.Tensor,
    depth: torch.Tensor,
    x: torch.Tensor,
    y: torch.Tensor,
    fx: torch.Tensor,
    fy: torch.Tensor,
    indices: tuple[int, ...],
    eps: float,
    need_mask: bool,
    sanitize_first: bool = False,
) -> tuple[list[torch.Tensor], list[torch.Tensor]]:
    """The maps of ``indices`` (each B x 1 x H x W) and, with ``need_mask``, their validity masks.

    Invalid inputs are replaced first, so that neither values nor gradients ever see NaN / inf. With zeros in
    their place every map is already 0 at every invalid entry (d = 0 or du = dv = 0), and the singular entries
    are zeroed here, so the masks are only built when they are asked for or the fill is not 0.
    """
    batch, _, height, width = flow.shape
    flow_ok, depth_ok, dx, dy, d = _validity(flow, depth, fx, fy, sanitize_first)
    zero = torch.zeros((), dtype=flow.dtype, device=flow.device)
    one = torch.ones((), dtype=flow.dtype, device=flow.device)
    xp, yp = x + dx, y + dy
    translation_ok = flow_ok & depth_ok if need_mask else None

    maps, masks = [], []
    for index in indices:
        if index == 0:  # t_x
            value, valid = -d * dx, translation_ok
        elif index == 1:  # t_y
            value, valid = -d * dy, translation_ok
        elif index in (2, 3):  # t_z|x, t_z|y
            delta, moved = (dx, xp) if index == 2 else (dy, yp)
            singular = moved.abs() < eps
            value = d * torch.where(singular, zero, delta) / torch.where(singular, one, moved)
            valid = translation_ok & ~singular if need_mask else None
        elif index == 4:  # r_x = atan(y') - atan(y)
            value, valid = torch.atan2(dy, 1 + y * yp), flow_ok
        elif index == 5:  # r_y = atan(x) - atan(x')
            value, valid = -torch.atan2(dx, 1 + x * xp), flow_ok
        else:  # r_z
            singular = _principal_point(x, y, xp, yp, eps)
            cross = torch.where(singular, zero, x * dy - y * dx)
            dot = torch.where(singular, one, x * xp + y * yp)
            value, valid = -torch.atan2(cross, dot), flow_ok & ~singular if need_mask else None
        if need_mask:
            masks.append(valid.expand(batch, 1, height, width))
        maps.append(value)
    return maps, masks


def _principal_point(x, y, xp, yp, eps: float) -> torch.Tensor:
    return (x * x + y * y < eps * eps) | (xp * xp + yp * yp < eps * eps)


class _MotionMaps(torch.autograd.Function):
    """The maps with a hand-written backward that recomputes from the inputs.

    Autograd of the forward expressions would keep about twenty full-size intermediates alive until the
    backward pass; this keeps only flow and depth. The derivatives (``a = 1/fx``, ``b = 1/fy``,
    ``rho'^2 = x'^2 + y'^2``), zero at every invalid or singular entry:

    - ``t_x``: d/du = -a d, d/dd = -dx;  ``t_y``: d/dv = -b d, d/dd = -dy
    - ``t_z|x``: d/du = a d x / x'^2, d/dd = dx / x';  ``t_z|y``: d/dv = b d y / y'^2, d/dd = dy / y'
    - ``r_x``: d/dv = b / (1 + y'^2);  ``r_y``: d/du = -a / (1 + x'^2)
    - ``r_z``: d/du = a y' / rho'^2, d/dv = -b x' / rho'^2 (by Lagrange's identity
      ``(x y' - y x')^2 + (x x' + y y')^2 = rho^2 rho'^2``)
    """

    @staticmethod
    def forward(ctx, flow, depth, x, y, fx, fy, indices, eps, need_mask):
        maps, masks = _maps_forward(flow, depth, x, y, fx, fy, indices, eps, need_mask)
        ctx.save_for_backward(flow, depth, x, y, fx, fy)
        ctx.indices, ctx.eps = indices, eps
        result = torch.cat(maps, dim=1)
        if not need_mask:
            return result, None
        mask = torch.cat(masks, dim=1)
        ctx.mark_non_differentiable(mask)
        return result, mask

    @staticmethod
    def backward(ctx, grad_maps, grad_mask):
        flow, depth, x, y, fx, fy = ctx.saved_tensors
        eps = ctx.eps
        flow_ok, depth_ok, dx, dy, d = _validity(flow, depth, fx, fy)
        zero = torch.zeros((), dtype=flow.dtype, device=flow.device)
        one = torch.ones((), dtype=flow.dtype, device=flow.device)
        xp, yp = x + dx, y + dy
        grad_dx, grad_dy, grad_d = [], [], []  # gradients with respect to dx, dy and d
        for k, index in enumerate(ctx.indices):
            g = grad_maps[:, k : k + 1]
            if index == 0:
                grad_dx.append(-d * g)
                grad_d.append(-dx * g)
            elif index == 1:
                grad_dy.append(-d * g)
                grad_d.append(-dy * g)
            elif index in (2, 3):
                delta, coordinate, moved = (dx, x, xp) if index == 2 else (dy, y, yp)
                singular = moved.abs() < eps
                g = torch.where(singular, zero, g)
                moved = torch.where(singular, one, moved)
                (grad_dx if index == 2 else grad_dy).append(d * coordinate / (moved * moved) * g)
                grad_d.append(delta / moved * g)
            elif index == 4:
                grad_dy.append(g / (1 + yp * yp))
            elif index == 5:
                grad_dx.append(-g / (1 + xp * xp))
            else:
                singular = _principal_point(x, y, xp, yp, eps)
                g = torch.where(singular, zero, g) / torch.where(singular, one, xp * xp + yp * yp)
                grad_dx.append(g * yp)
                grad_dy.append(-g * xp)
        grad_flow = grad_depth = None
        if ctx.needs_input_grad[0]:
            g_du = sum(grad_dx) / fx if grad_dx else torch.zeros_like(dx)
            g_dv = sum(grad_dy) / fy if grad_dy else torch.zeros_like(dy)
            grad_flow = torch.where(flow_ok, torch.cat(torch.broadcast_tensors(g_du, g_dv), dim=1), zero)
        if ctx.needs_input_grad[1]:
            grad_depth = torch.where(depth_ok, sum(grad_d), zero) if grad_d else torch.zeros_like(depth)
        return grad_flow, grad_depth, None, None, None, None, None, None, None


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
    :func:`~movo.geometry.camera.to_paper_intrinsics`), so ``x = (u / W - cx / W) / (fx / W) = (u - cx) / fx``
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
