"""Rigid flow of a camera motion over a depth map, warping an image by a flow, and the depth flow.

Conventions (docs/conventions.md): forward flow t -> t+1 in pixels, ``(B, 2, H, W)``, channel 0 = du, channel
1 = dv; pixel ``p`` of frame t is seen at ``p + flow(p)`` in frame t+1. ``T_rel`` is the pose of camera t+1 in
camera t, so a point ``P_t`` of camera t is ``P_t+1 = R^T (P_t - t)`` in camera t+1.
"""

from __future__ import annotations

import torch
from kornia.geometry import remap

from movo.geometry._checks import check_inputs, check_min_depth, compute_dtype, upcast
from movo.geometry.camera import pixel_grid, project_points, unproject_depth, valid_depth

__all__ = ["depth_flow", "rigid_flow", "warp_by_flow"]

#: Sample positions of warp_by_flow are clamped to this many pixels around the image.
_SAMPLE_BAND = 1e6


def rigid_flow(
    depth: torch.Tensor, T_rel: torch.Tensor, camera_matrix: torch.Tensor, min_depth: float = 1e-6
) -> tuple[torch.Tensor, torch.Tensor]:
    r"""Flow of a static scene seen by a moving camera: where each pixel of frame t lands in frame t+1.

    .. math::
        P_t = d \, K^{-1} (u, v, 1)^T, \quad P_{t+1} = R^T (P_t - t), \quad
        \mathrm{flow} = \pi(K P_{t+1}) - (u, v)

    Convention:
        - ``T_rel = [[R, t], [0, 1]]`` is the pose of camera t+1 in camera t (docs/conventions.md); both
          frames share ``camera_matrix``.
        - valid where the depth is a measurement (``0 < d <= 1e10``, :func:`valid_depth`) and the moved point
          is in front of camera t+1 (``Z > min_depth``) and inside its frustum (``|X|, |Y| <= 1e6 Z``, see
          :func:`project_points`); invalid pixels get flow 0 and zero gradients. Every output is finite for
          finite inputs: flows beyond the output dtype's range saturate at its largest value.
        - differentiable with respect to ``depth``, ``T_rel`` and ``camera_matrix``; half-precision inputs are
          computed in float32, the flow cast back to the promotion of the input dtypes, and the gradients
          that flow back to half-precision inputs saturate at that dtype's range (like the motion maps).

    Args:
        depth: ``(B, 1, H, W)`` metric z-depth of frame t.
        T_rel: ``(B, 4, 4)`` pose of camera t+1 in camera t.
        camera_matrix: ``(B, 3, 3)`` pixel intrinsics K.
        min_depth: smallest z (metres) in camera t+1 counted as in front of it, a finite number > 0.

    Returns:
        flow ``(B, 2, H, W)`` in pixels and valid ``(B, 1, H, W)`` bool.

    Example:
        >>> K = torch.tensor([[[100.0, 0.0, 2.0], [0.0, 100.0, 2.0], [0.0, 0.0, 1.0]]])
        >>> T_rel = torch.eye(4)[None]
        >>> T_rel[0, 0, 3] = 0.1  # camera moves 0.1 m right: the scene moves left
        >>> flow, valid = rigid_flow(torch.full((1, 1, 5, 5), 10.0), T_rel, K)
        >>> flow[0, :, 2, 2].round(decimals=4)
        tensor([-1.,  0.])
    """
    check_inputs(
        depth=(depth, ["B", 1, "H", "W"]),
        T_rel=(T_rel, ["B", 4, 4]),
        camera_matrix=(camera_matrix, ["B", 3, 3]),
    )
    check_min_depth(min_depth)
    out_dtype = torch.promote_types(torch.promote_types(depth.dtype, T_rel.dtype), camera_matrix.dtype)
    dtype = compute_dtype(depth, T_rel, camera_matrix)
    batch, _, height, width = depth.shape
    # Half-precision inputs: computed in float32; their gradients saturate at the input dtype's range.
    depth, T_rel, camera_matrix = upcast(depth, dtype), upcast(T_rel, dtype), upcast(camera_matrix, dtype)

    points, valid_t = unproject_depth(depth, camera_matrix)  # B x 3 x H x W
    rotation, translation = T_rel[:, :3, :3], T_rel[:, :3, 3:]
    # P_t+1 = R^T (P_t - t), on the flattened pixels.
    moved = rotation.transpose(1, 2) @ (points.reshape(batch, 3, -1) - translation)  # B x 3 x HW
    pixels, valid_next = project_points(moved.reshape(batch, 3, height, width), camera_matrix, min_depth)
    valid = valid_t & valid_next
    grid = pixel_grid(height, width, device=depth.device, dtype=dtype).permute(0, 3, 1, 2)  # 1 x 2 x H x W
    limit = torch.finfo(out_dtype).max  # flows beyond the output dtype's range saturate (float16: 65504 px)
    flow = torch.where(
        valid, (pixels - grid).clamp(-limit, limit), torch.zeros((), dtype=dtype, device=depth.device)
    )
    return flow.to(out_dtype), valid


def warp_by_flow(
    image: torch.Tensor, flow: torch.Tensor, mode: str = "bilinear", padding_mode: str = "zeros"
) -> torch.Tensor:
    """Sample ``image`` (frame t+1) at ``p + flow(p)``: frame t+1 brought back onto the pixels of frame t.

    Kornia's ``remap`` with pixel coordinates and ``align_corners=True``, so a zero flow returns the image
    unchanged.

    Convention:
        - ``flow`` is the forward flow t -> t+1 in pixels; where the flow is exact and nothing is occluded,
          ``warp_by_flow(image_next, flow) == image``.
        - samples outside the image follow ``padding_mode`` (Kornia / ``grid_sample``: "zeros", "border",
          "reflection"); non-finite flow samples far outside the image (a zero sample with the default
          padding), and sample positions are clamped to 1e6 px around the image, so that any finite flow
          gives finite values and gradients (with "reflection", a flow beyond the band samples where the
          band's edge reflects to).
        - half-precision inputs are computed in float32; their gradients saturate at the input dtype's range.

    Args:
        image: ``(B, C, H, W)`` frame t+1.
        flow: ``(B, 2, H, W)`` forward flow in pixels.
        mode: interpolation, "bilinear" or "nearest".
        padding_mode: how to sample outside the image.

    Returns:
        ``(B, C, H, W)``, dtype of ``image``.

    Example:
        >>> image = torch.arange(6.0).view(1, 1, 2, 3)
        >>> flow = torch.zeros(1, 2, 2, 3)
        >>> flow[:, 0] = 1.0  # every pixel is seen one column to the right in frame t+1
        >>> warp_by_flow(image, flow)[0, 0]
        tensor([[1., 2., 0.],
                [4., 5., 0.]])
    """
    check_inputs(image=(image, ["B", "C", "H", "W"]), flow=(flow, ["B", 2, "H", "W"]))
    dtype = compute_dtype(image, flow)
    height, width = image.shape[-2:]
    finite = torch.isfinite(flow).all(dim=1)  # B x H x W
    grid = pixel_grid(height, width, device=image.device, dtype=dtype)[..., 0, :, :, :]  # H x W x 2
    # Non-finite flow samples far outside the image (a zero sample with padding "zeros"); finite samples are
    # clamped to a band of _SAMPLE_BAND px around the image: further out, the normalization of remap overflows
    # (and grid_sample's backward pass crashed on the inf coordinates, with reflection padding).
    outside = torch.tensor(-2.0 * (height + width), dtype=dtype, device=image.device)
    flow = upcast(flow, dtype)
    map_x = torch.where(finite, grid[..., 0] + flow[:, 0], outside).clamp(
        -_SAMPLE_BAND, width - 1 + _SAMPLE_BAND
    )
    map_y = torch.where(finite, grid[..., 1] + flow[:, 1], outside).clamp(
        -_SAMPLE_BAND, height - 1 + _SAMPLE_BAND
    )
    warped = remap(
        upcast(image, dtype), map_x, map_y, mode=mode, padding_mode=padding_mode, align_corners=True
    )
    return warped.to(image.dtype)


def depth_flow(
    depth: torch.Tensor, depth_next: torch.Tensor, flow: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    r"""Depth flow of 3D-Flow / L-VO: depth of t+1 sampled at p + flow(p), minus depth of t.

    .. math:: \Delta d(p) = d_{t+1}(p + f(p)) - d_t(p)

    Convention:
        - bilinear sampling through :func:`warp_by_flow` (Kornia ``remap``, align_corners=True),
          mask-aware: only pixels whose four neighbours at p + flow have valid depth of t+1, and whose
          depth of t is valid, are valid; invalid pixels are 0. Non-finite flow counts as 0.
        - computed in the dtype of ``flow``.

    Args:
        depth: depth of frame t, (B, 1, H, W).
        depth_next: depth of frame t+1, (B, 1, H, W).
        flow: forward flow t -> t+1 in pixels, (B, 2, H, W).

    Returns:
        depth flow (B, 1, H, W) in metres, and its validity (B, 1, H, W) bool.

    Example:
        >>> flow = torch.zeros(1, 2, 1, 3)
        >>> flow[:, 0] = 1.0  # each pixel moves one column to the right
        >>> delta, valid = depth_flow(torch.ones(1, 1, 1, 3), torch.tensor([[[[2.0, 3.0, 4.0]]]]), flow)
        >>> delta[0, 0, 0], valid[0, 0, 0]
        (tensor([2., 3., 0.]), tensor([ True,  True, False]))
    """
    check_inputs(
        depth=(depth, ["B", 1, "H", "W"]),
        depth_next=(depth_next, ["B", 1, "H", "W"]),
        flow=(flow, ["B", 2, "H", "W"]),
    )
    flow = torch.where(torch.isfinite(flow), flow, torch.zeros_like(flow))
    valid_next = valid_depth(depth_next).to(flow.dtype)
    safe_next = torch.where(valid_next > 0, depth_next.to(flow.dtype), torch.zeros_like(valid_next))
    sampled = warp_by_flow(torch.cat([safe_next, valid_next], dim=1), flow)  # B x 2 x H x W
    weight = sampled[:, 1:2]
    valid = (weight > 1.0 - 1e-4) & valid_depth(depth)
    safe_weight = torch.where(valid, weight, torch.ones_like(weight))
    difference = sampled[:, :1] / safe_weight - torch.where(
        valid, depth.to(flow.dtype), torch.zeros_like(weight)
    )
    return torch.where(valid, difference, torch.zeros_like(difference)), valid
