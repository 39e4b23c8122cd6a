"""The motion maps' per-pixel formulas (docs/conventions.md), their validity, and their hand-written backward.

The kernels behind :func:`movo.geometry.motion_maps`, which checks the arguments, builds the normalized
coordinates and picks autograd of :func:`maps_forward` or :class:`MotionMapsFunction`.
"""

from __future__ import annotations

import torch

from movo.geometry._checks import MAX_DEPTH, MAX_NORMALIZED_FLOW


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


def maps_forward(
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


class MotionMapsFunction(torch.autograd.Function):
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
        maps, masks = maps_forward(flow, depth, x, y, fx, fy, indices, eps, need_mask)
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
