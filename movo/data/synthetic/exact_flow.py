"""Exact optical flow of a rendered frame pair and where it is valid (inside the next image, not occluded).

:func:`pair_flow` is the flow of the synthetic generator: :func:`movo.geometry.rigid_flow` of the exact
depth of frame t under the camera's relative pose (and, on independently moving boxes, under their own
transfer), with the visibility test against the next frame's depth that makes ``valid`` mean "seen in
both frames". For the cached rays of a skew-free K it runs as per-pixel arithmetic in
:func:`movo._compile.fused` kernels.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import torch
import torch.nn.functional as F

from movo._compile import fused
from movo.data.synthetic._masks import float_mask
from movo.data.synthetic.raycast import ray_grid
from movo.geometry import rigid_flow

__all__ = ["pair_flow"]


def pair_flow(
    depth: torch.Tensor,
    depth_next: torch.Tensor,
    T_rel: torch.Tensor,
    camera_matrix: torch.Tensor,
    occlusion_tolerance: float = 0.01,
    surface: torch.Tensor | None = None,
    moving_ids: Iterable[int] = (),
    rays: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Exact forward flow of a frame pair and its validity (rigid-flow valid, inside, not occluded).

    Args:
        depth: (1, H, W) exact depth of frame t (0 = nothing).
        depth_next: (1, H, W) exact depth of frame t+1.
        T_rel: (M, 4, 4): ``T_rel[0]`` the pose of camera t+1 in camera t; ``T_rel[1 + k]`` the same for
            the points of moving box ``moving_ids[k]`` (the camera motion composed with the box's motion).
        camera_matrix: (3, 3) K.
        occlusion_tolerance: relative depth tolerance of the visibility test.
        surface: (H, W) surface ids of frame t (needed with ``moving_ids``: box i is id i + 2).
        moving_ids: boxes whose pixels take the flow of their own transfer.
        rays: optional cached :func:`movo.data.synthetic.render.ray_grid` of the image size and K.

    Returns:
        flow (2, H, W) float32 and valid (1, H, W) bool.

    **Convention:** flow and ``T_rel`` as in :func:`movo.geometry.rigid_flow`; the visibility test
    samples the next frame's inverse depth bilinearly at the target (exact on a plane) and compares it
    with the inverse of the point's depth in camera t+1.
    """
    if depth.dim() != 3 or depth.shape[0] != 1:
        raise ValueError(f"depth must be (1, H, W), got {tuple(depth.shape)}")
    if depth_next.shape != depth.shape:
        raise ValueError(
            f"depth_next must have depth's shape {tuple(depth.shape)}, got {tuple(depth_next.shape)}"
        )
    if T_rel.dim() != 3 or T_rel.shape[1:] != (4, 4) or T_rel.shape[0] < 1:
        raise ValueError(f"T_rel must be (M, 4, 4) with M >= 1, got {tuple(T_rel.shape)}")
    if camera_matrix.shape != (3, 3):
        raise ValueError(f"camera_matrix must be (3, 3), got {tuple(camera_matrix.shape)}")
    moving_ids = list(moving_ids)
    if len(moving_ids) != T_rel.shape[0] - 1:
        raise ValueError(
            f"T_rel holds {T_rel.shape[0] - 1} object transfers for {len(moving_ids)} moving_ids"
        )
    m = T_rel.shape[0]
    height, width = depth.shape[-2:]
    K = camera_matrix.float()
    T = T_rel.float()
    if rays is None:
        rays = ray_grid(height, width, K)
    if camera_matrix[0, 1].item() != 0.0 or rays.shape[-2:] != (height, width):
        flows, valids = rigid_flow(depth.float().expand(m, 1, height, width), T, K.expand(m, 3, 3))
        valids = valids.float()
        # depth of every point in camera t+1: the z row of R^T (P - t)
        R, t = T_rel[:, :3, :3].double(), T_rel[:, :3, 3].double()
        r = R[:, :, 2]  # third row of R^T
        z_ray = (r[:, 0, None, None] * rays[0] + r[:, 1, None, None] * rays[1] + r[:, 2, None, None]).float()
        z_next = depth.float() * z_ray.unsqueeze(1) - (r * t).sum(-1).float().view(m, 1, 1, 1)
    else:
        flows, valids, z_next = _rigid_flow_on_rays(depth.float(), T_rel, K, rays)
    flow, valid, z_target = flows[0], valids[0], z_next[0]
    if moving_ids:
        if surface is None:
            raise ValueError("pair_flow: surface is required with moving_ids")
        for k, i in enumerate(moving_ids, start=1):
            on_box = (surface == i + 2).unsqueeze(0)
            flow = torch.where(on_box, flows[k], flow)
            valid = torch.where(on_box, valids[k], valid)
            z_target = torch.where(on_box, z_next[k], z_target)
    grid, inside, inverse_next = _target_grid(flow, depth_next)
    sampled = F.grid_sample(inverse_next[None], grid[None], mode="bilinear", align_corners=True)[0]
    # visible: the next frame's depth at the target (sampled as an inverse) within the tolerance of the
    # point's depth in camera t+1
    visible = float_mask(torch.gt, sampled, 0.0).mul_(
        float_mask(torch.lt, (z_target * sampled).sub_(1).abs_(), occlusion_tolerance)
    )
    valid = (valid * inside).mul_(visible) > 0
    return flow.float(), valid


@fused(work=lambda flow, depth_next: depth_next.numel())
def _target_grid(
    flow: torch.Tensor, depth_next: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Where the (2, H, W) flow lands: the (H, W, 2) ``grid_sample`` grid of the targets, whether each is
    inside the image (float 0 / 1), and the (1, H, W) inverse of the next depth (0 where there is none)."""
    height, width = flow.shape[-2:]
    # masks as float 0 / 1 until the end (see movo.data.synthetic._masks); NaN compares false, as in a
    # bool test
    u = torch.arange(width, dtype=torch.float32) + flow[0]
    v = torch.arange(height, dtype=torch.float32)[:, None] + flow[1]
    inside = u.clamp(0, width - 1).eq_(u).mul_(v.clamp(0, height - 1).eq_(v))
    inverse_next = float_mask(torch.gt, depth_next, 0.0).div_(depth_next.clamp(min=1e-12))
    grid = torch.stack([u.div(width - 1).mul_(2).sub_(1), v.div(height - 1).mul_(2).sub_(1)], dim=-1)
    return grid, inside, inverse_next


def _rigid_flow_on_rays(
    depth: torch.Tensor, T_rel: torch.Tensor, K: torch.Tensor, rays: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """:func:`movo.geometry.rigid_flow` of one (1, H, W) depth under M transfers, on the cached rays of a
    skew-free K, by per-pixel arithmetic (the batched 3x3 product and bool ``where`` of the general
    function cost more than the arithmetic on CPU); also the depth of every point in camera t+1.

    Returns flows (M, 2, H, W), valids (M, 1, H, W, as float 0 / 1) and z_next (M, 1, H, W); equal to
    ``rigid_flow`` up to float rounding.
    """
    m = T_rel.shape[0]
    R, t = T_rel[:, :3, :3].double(), T_rel[:, :3, 3].double()
    # P_t+1 = R^T (P_t - t) = d R^T (x, y, 1) - R^T t: component i of R^T r is column i of R dotted with r
    coef = R.transpose(1, 2).float()  # M x 3 (i) x 3 (j): (R^T)_ij
    offset = (R.transpose(1, 2) @ t[..., None])[..., 0].float()  # M x 3
    entries = torch.cat([coef.reshape(m, 9), offset], dim=1)  # M x 12
    # with a finite depth the moved point is finite wherever the transfer is (no per-pixel test needed)
    finite = torch.isfinite(entries).all(1, keepdim=True)  # M x 1
    transfer = torch.cat([entries, finite.float()], dim=1)  # M x 13
    intrinsics = K[[0, 1, 0, 1], [0, 1, 2, 2]]  # fx, fy, cx, cy
    return _transfer_depth(depth, transfer, intrinsics, rays[:2])


@fused(work=lambda depth, transfer, *_: depth.numel() * transfer.shape[0])
def _transfer_depth(
    depth: torch.Tensor, transfer: torch.Tensor, intrinsics: torch.Tensor, rays: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The per-pixel part of :func:`_rigid_flow_on_rays`: (1, H, W) depth, per transfer (M, 13) the
    entries of R^T, R^T t and whether they are finite, (4,) fx, fy, cx, cy, and the (2, H, W) ray x, y."""
    m = transfer.shape[0]
    x, y = rays.unbind(0)
    valid_t = float_mask(torch.gt, depth, 0.0).mul_(float_mask(torch.lt, depth, math.inf))  # 1 x H x W
    d = depth.nan_to_num(0.0, 0.0, 0.0).mul_(valid_t)
    c = transfer.view(m, 13, 1, 1).unbind(1)  # (R^T)_ij at 3 i + j, R^T t at 9 + i, finite at 12
    moved = [
        torch.addcmul(c[3 * i + 2], c[3 * i], x).addcmul_(c[3 * i + 1], y).mul_(d).sub_(c[9 + i])
        for i in range(3)
    ]  # 3 of M x H x W
    z = moved[2]
    weight = float_mask(torch.gt, z, 1e-6).mul_(valid_t).mul_(c[12])  # M x H x W: valid
    inverse = (z * weight + (1.0 - weight)).reciprocal_()
    fx, fy, cx, cy = intrinsics.unbind(0)
    u = torch.arange(rays.shape[-1], dtype=torch.float32)
    v = torch.arange(rays.shape[-2], dtype=torch.float32)[:, None]
    flow_u = (moved[0] * inverse).mul_(fx).add_(cx).sub_(u).mul_(weight)
    flow_v = (moved[1] * inverse).mul_(fy).add_(cy).sub_(v).mul_(weight)
    flows = torch.stack([flow_u, flow_v], dim=1)
    return flows, weight.unsqueeze(1), z.view(m, 1, *z.shape[-2:])
