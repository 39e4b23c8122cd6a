"""Pinhole camera: pixel grids, normalized coordinates, intrinsics rescaling and conversion, (un)projection.

Conventions (docs/conventions.md): x right, y down, z forward; pixel ``(u, v)`` = (column, row) with centres
at integer coordinates; normalized camera coordinates ``x = (u - cx) / fx``, ``y = (v - cy) / fy`` (the skew
entry ``K[0, 1]`` is ignored, as in Kornia); depth is metric z-depth, and 0, negative, NaN or inf means
unknown.
"""

from __future__ import annotations

import torch
from kornia.geometry import create_meshgrid
from kornia.geometry.depth import depth_to_3d_v2

from movo.geometry._checks import (
    MAX_DEPTH,
    MAX_NORMALIZED_COORDINATE,
    check_image_size,
    check_inputs,
    check_intrinsics,
    check_min_depth,
    check_shape,
    check_tensor,
    compute_dtype,
    upcast,
)

__all__ = [
    "pixel_grid",
    "normalized_grid",
    "resize_camera_matrix",
    "to_paper_intrinsics",
    "from_paper_intrinsics",
    "valid_depth",
    "disparity_from_depth",
    "unproject_depth",
    "project_points",
]


def pixel_grid(
    height: int, width: int, device: torch.device | str | None = None, dtype: torch.dtype | None = None
) -> torch.Tensor:
    """Pixel coordinates ``(u, v)`` of every pixel (Kornia's ``create_meshgrid`` in pixel units).

    Convention:
        - ``grid[0, v, u] == (u, v)``: channel 0 is the column, channel 1 the row; pixel centres at integers.

    Args:
        height: image height H.
        width: image width W.
        device: device of the grid.
        dtype: floating dtype of the grid (default: torch's default dtype).

    Returns:
        ``(1, H, W, 2)``.

    Example:
        >>> pixel_grid(2, 3)[0, 1, 2]
        tensor([2., 1.])
    """
    if int(height) < 1 or int(width) < 1:
        raise ValueError(f"height and width must be positive, got height={height}, width={width}")
    return create_meshgrid(int(height), int(width), normalized_coordinates=False, device=device, dtype=dtype)


def _intrinsics(camera_matrix: torch.Tensor) -> tuple[torch.Tensor, ...]:
    """``fx, fy, cx, cy`` of ``(..., 3, 3)`` matrices, each ``(...)``."""
    return (
        camera_matrix[..., 0, 0],
        camera_matrix[..., 1, 1],
        camera_matrix[..., 0, 2],
        camera_matrix[..., 1, 2],
    )


def normalized_grid(
    height: int, width: int, camera_matrix: torch.Tensor, dtype: torch.dtype | None = None
) -> torch.Tensor:
    """Normalized camera coordinates ``(x, y) = ((u - cx) / fx, (v - cy) / fy)`` of every pixel.

    Convention:
        - the point of pixel ``(u, v)`` at depth ``d`` is ``d * (x, y, 1)``; principal point: ``(0, 0)``.
        - computed in at least float32 (a half-precision grid would round the pixel indices).

    Args:
        height: image height H.
        width: image width W.
        camera_matrix: ``(B, 3, 3)`` pixel intrinsics K.
        dtype: dtype of the result (default: promotion of K's dtype with float32).

    Returns:
        ``(B, H, W, 2)``.

    Example:
        >>> K = torch.tensor([[[2.0, 0.0, 1.0], [0.0, 4.0, 0.0], [0.0, 0.0, 1.0]]])
        >>> normalized_grid(1, 3, K)[0, 0, :, 0]
        tensor([-0.5000,  0.0000,  0.5000])
    """
    check_tensor(camera_matrix, "camera_matrix")
    check_shape(camera_matrix, "camera_matrix", ["B", 3, 3])
    check_intrinsics(camera_matrix, image_size=(int(height), int(width)))
    dtype = dtype or compute_dtype(camera_matrix)
    grid = pixel_grid(height, width, device=camera_matrix.device, dtype=compute_dtype(camera_matrix))
    fx, fy, cx, cy = (p[:, None, None] for p in _intrinsics(camera_matrix.to(grid.dtype)))  # B x 1 x 1
    x = (grid[..., 0] - cx) / fx  # B x H x W
    y = (grid[..., 1] - cy) / fy
    return torch.stack((x, y), dim=-1).to(dtype)  # B x H x W x 2


def resize_camera_matrix(
    camera_matrix: torch.Tensor, scale_x: float | torch.Tensor, scale_y: float | torch.Tensor
) -> torch.Tensor:
    """Intrinsics of an image resized by ``(scale_x, scale_y)`` (pixel-centre rule of docs/conventions.md).

    A resize by factor ``s`` maps pixel coordinate ``u`` to ``(u + 0.5) * s - 0.5``, so

    .. math::
        f_x' = s_x f_x, \\quad c_x' = (c_x + 0.5) s_x - 0.5, \\quad f_y' = s_y f_y, \\quad
        c_y' = (c_y + 0.5) s_y - 0.5

    and the skew is scaled by ``s_x``. Kornia's ``scale_intrinsics`` scales ``cx`` without the half-pixel
    shift, which is why this op exists.

    Convention:
        - ``scale_x = new_width / old_width``, ``scale_y = new_height / old_height`` (the factors of a resize
          of the whole image, e.g. ``F.interpolate(..., align_corners=False)``).

    Args:
        camera_matrix: ``(..., 3, 3)``.
        scale_x: horizontal factor, a float or a tensor broadcasting against ``(...)``.
        scale_y: vertical factor, likewise.

    Returns:
        ``(..., 3, 3)`` rescaled K.

    Example:
        >>> K = torch.tensor([[100.0, 0.0, 49.5], [0.0, 100.0, 24.5], [0.0, 0.0, 1.0]])
        >>> resize_camera_matrix(K, 0.5, 0.5)
        tensor([[50.0000,  0.0000, 24.5000],
                [ 0.0000, 50.0000, 12.0000],
                [ 0.0000,  0.0000,  1.0000]])
    """
    check_tensor(camera_matrix, "camera_matrix")
    check_shape(camera_matrix, "camera_matrix", ["...", 3, 3])
    sx = torch.as_tensor(scale_x, dtype=camera_matrix.dtype, device=camera_matrix.device)
    sy = torch.as_tensor(scale_y, dtype=camera_matrix.dtype, device=camera_matrix.device)
    if bool((sx <= 0).any()) or bool((sy <= 0).any()):
        raise ValueError(f"scale_x and scale_y must be positive, got {scale_x} and {scale_y}")
    one = torch.ones_like(sx)
    # Row 0 scales by sx (fx, skew, cx), row 1 by sy, row 2 untouched; then the half-pixel shift of c.
    row_scale = torch.stack(torch.broadcast_tensors(sx, sy, one), dim=-1)  # ... x 3
    scaled = camera_matrix * row_scale[..., :, None]
    shift = torch.stack(torch.broadcast_tensors(0.5 * sx - 0.5, 0.5 * sy - 0.5, 0.0 * one), dim=-1)
    column = torch.tensor([0.0, 0.0, 1.0], dtype=camera_matrix.dtype, device=camera_matrix.device)
    return scaled + shift[..., :, None] * column  # only the last column gets the shift


def to_paper_intrinsics(camera_matrix: torch.Tensor, image_size: tuple[int, int]) -> torch.Tensor:
    """The paper's normalized intrinsics ``(fx / W, fy / H, cx / W, cy / H)``.

    Convention:
        - ``image_size = (H, W)`` of the images K belongs to; KITTI 00-02 at 1241x376 give
          ``fx / W = 0.5792`` and ``fy / H = 1.9119``. ``cx``, ``cy`` are divided as they are (integer
          pixel-centre convention); the skew is dropped.

    Args:
        camera_matrix: ``(..., 3, 3)``.
        image_size: ``(H, W)``.

    Returns:
        ``(..., 4)``.

    Example:
        >>> K = torch.tensor([[718.856, 0.0, 607.1928], [0.0, 718.856, 185.2157], [0.0, 0.0, 1.0]])
        >>> to_paper_intrinsics(K, (376, 1241))[:2].round(decimals=3)
        tensor([0.5790, 1.9120])
    """
    check_tensor(camera_matrix, "camera_matrix")
    check_shape(camera_matrix, "camera_matrix", ["...", 3, 3])
    height, width = check_image_size(image_size)
    fx, fy, cx, cy = _intrinsics(camera_matrix)
    return torch.stack((fx / width, fy / height, cx / width, cy / height), dim=-1)


def from_paper_intrinsics(params: torch.Tensor, image_size: tuple[int, int]) -> torch.Tensor:
    """Pixel K from the paper's normalized intrinsics, the inverse of :func:`to_paper_intrinsics`.

    Args:
        params: ``(..., 4)`` ``(fx / W, fy / H, cx / W, cy / H)``.
        image_size: ``(H, W)`` of the target images.

    Returns:
        ``(..., 3, 3)`` with zero skew.

    Example:
        >>> from_paper_intrinsics(torch.tensor([0.5, 1.0, 0.5, 0.5]), (100, 200))[0]
        tensor([100.,   0., 100.])
    """
    check_tensor(params, "params")
    check_shape(params, "params", ["...", 4])
    height, width = check_image_size(image_size)
    fx, fy, cx, cy = params.unbind(-1)
    zero, one = torch.zeros_like(fx), torch.ones_like(fx)
    rows = ((fx * width, zero, cx * width), (zero, fy * height, cy * height), (zero, zero, one))
    return torch.stack([torch.stack(r, dim=-1) for r in rows], dim=-2)


def valid_depth(depth: torch.Tensor) -> torch.Tensor:
    """Where ``depth`` is a measurement: ``0 < depth <= 1e10`` m (0, negative, NaN, inf: unknown).

    Depths beyond ``MAX_DEPTH = 1e10`` m count as unknown like inf (a common code for "far" or "no return");
    the bound keeps the products of the geometry ops and their gradients finite in float32.

    Args:
        depth: any shape.

    Returns:
        bool tensor of ``depth``'s shape.

    Example:
        >>> valid_depth(torch.tensor([1.0, 0.0, -1.0, float("nan"), float("inf"), 1e30]))
        tensor([ True, False, False, False, False, False])
    """
    return (depth > 0) & (depth <= MAX_DEPTH)  # NaN fails both


def disparity_from_depth(depth: torch.Tensor) -> torch.Tensor:
    """Disparity 1 / depth, 0 where depth is invalid (0, negative, NaN, inf or beyond ``MAX_DEPTH``).

    Convention:
        - docs/conventions.md: "disparity inputs mean 1/depth (0 where depth is invalid)"; the depth is
          replaced before the division, so the value and the gradient are finite everywhere.

    Args:
        depth: metric z-depth, any shape (``(B, 1, H, W)`` in the sample schema).

    Returns:
        disparity in 1/metres, the shape of ``depth``.

    Example:
        >>> disparity_from_depth(torch.tensor([[[[2.0, 0.0]]]]))
        tensor([[[[0.5000, 0.0000]]]])
    """
    valid = valid_depth(depth)
    safe = torch.where(valid, depth, torch.ones_like(depth))
    return torch.where(valid, 1.0 / safe, torch.zeros_like(depth))


def unproject_depth(depth: torch.Tensor, camera_matrix: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Camera-frame 3D point of every pixel (Kornia's ``depth_to_3d_v2``), with a validity mask.

    .. math::
        P(u, v) = d \\, ((u - c_x) / f_x, (v - c_y) / f_y, 1)

    Convention:
        - valid where depth is finite and > 0; invalid pixels get the point ``(0, 0, 0)`` and a zero gradient
          (the depth is replaced before the product, so NaN / inf never reach the backward pass).
        - half-precision inputs are computed in float32 and the points cast back to the input dtype.

    Args:
        depth: ``(B, 1, H, W)`` metric z-depth.
        camera_matrix: ``(B, 3, 3)`` pixel intrinsics K.

    Returns:
        points ``(B, 3, H, W)`` (dtype of the promotion of ``depth`` and ``camera_matrix``) and valid
        ``(B, 1, H, W)`` bool.

    Example:
        >>> K = torch.eye(3)[None]
        >>> points, valid = unproject_depth(torch.full((1, 1, 2, 2), 2.0), K)
        >>> points[0, :, 1, 1]
        tensor([2., 2., 2.])
    """
    check_inputs(depth=(depth, ["B", 1, "H", "W"]), camera_matrix=(camera_matrix, ["B", 3, 3]))
    check_intrinsics(camera_matrix, image_size=tuple(depth.shape[-2:]))
    out_dtype = torch.promote_types(depth.dtype, camera_matrix.dtype)
    dtype = compute_dtype(depth, camera_matrix)
    valid = valid_depth(depth)
    depth_safe = torch.where(valid, upcast(depth, dtype), torch.zeros((), dtype=dtype, device=depth.device))
    points = depth_to_3d_v2(depth_safe[:, 0], upcast(camera_matrix, dtype))  # B x H x W x 3
    return points.permute(0, 3, 1, 2).to(out_dtype), valid  # B x 3 x H x W


def project_points(
    points: torch.Tensor, camera_matrix: torch.Tensor, min_depth: float = 1e-6
) -> tuple[torch.Tensor, torch.Tensor]:
    """Pixels of camera-frame 3D points (the pinhole projection of Kornia's ``project_points``), with a mask.

    .. math::
        (u, v) = (f_x X / Z + c_x, f_y Y / Z + c_y)

    Convention:
        - valid where the point is finite, in front of the camera, ``Z > min_depth``, and inside the frustum
          ``|X|, |Y| <= 1e6 Z`` (``MAX_NORMALIZED_COORDINATE``: a ray within 1e-6 rad of 90 degrees off the
          axis); invalid points get the pixel ``(0, 0)`` and a zero gradient (they are replaced before the
          division).
        - pixels beyond the dtype's finite range (a focal length beyond ~1e32 px) saturate at its largest
          value.

    Args:
        points: ``(B, 3, H, W)`` camera-frame points (metres).
        camera_matrix: ``(B, 3, 3)`` pixel intrinsics K.
        min_depth: smallest ``Z`` counted as in front of the camera, a finite number > 0.

    Returns:
        pixels ``(B, 2, H, W)`` ``(u, v)`` and valid ``(B, 1, H, W)`` bool.

    Example:
        >>> K = torch.tensor([[[100.0, 0.0, 50.0], [0.0, 100.0, 20.0], [0.0, 0.0, 1.0]]])
        >>> pixels, valid = project_points(torch.tensor([1.0, 0.0, 2.0]).view(1, 3, 1, 1), K)
        >>> pixels.flatten()
        tensor([100.,  20.])
    """
    check_inputs(points=(points, ["B", 3, "H", "W"]), camera_matrix=(camera_matrix, ["B", 3, 3]))
    check_intrinsics(camera_matrix)
    check_min_depth(min_depth)
    out_dtype = torch.promote_types(points.dtype, camera_matrix.dtype)
    dtype = compute_dtype(points, camera_matrix)
    points = upcast(points, dtype)
    Z = points[:, 2:3]
    inside = (points[:, :2].abs() <= MAX_NORMALIZED_COORDINATE * Z).all(dim=1, keepdim=True)
    valid = torch.isfinite(points).all(dim=1, keepdim=True) & (Z > min_depth) & inside
    # Double where: invalid points are replaced by (0, 0, 1) before the division, so that neither the value
    # nor the gradient of the division sees Z <= 0 or a non-finite coordinate. The division comes first, so
    # that the backward pass only ever multiplies by X / Z (at most 1e6) and 1 / Z, never by X / Z^2.
    safe = torch.tensor([0.0, 0.0, 1.0], dtype=dtype, device=points.device).view(1, 3, 1, 1)
    points_safe = torch.where(valid, points, safe)
    fx, fy, cx, cy = (p.view(-1, 1, 1, 1) for p in _intrinsics(upcast(camera_matrix, dtype)))
    normalized = points_safe[:, :2] / points_safe[:, 2:3]  # B x 2 x H x W
    pixels = torch.cat((fx * normalized[:, :1] + cx, fy * normalized[:, 1:] + cy), dim=1)
    limit = torch.finfo(out_dtype).max
    pixels = torch.where(
        valid, pixels.clamp(-limit, limit), torch.zeros((), dtype=dtype, device=points.device)
    )
    return pixels.to(out_dtype), valid  # B x 2 x H x W
