r"""Direct RGB-D alignment: the relative pose that makes frame t's intensities and depth meet frame t+1's.

A flow-based solve (:func:`~movo.geometry.solve_pose`) inherits every bias of the flow it is given; a
direct method compares the images themselves. :func:`align_rgbd` minimises, over an image pyramid,
a robust sum of a photometric and a geometric (depth-to-depth, ICP-like) residual per pixel of frame t,
in the manner of DVO (Kerl, Sturm, Cremers 2013: Student-t weights, coarse to fine) with the depth term
of Kerl et al.'s dense RGB-D SLAM. It is meant as a refinement from a good start (the flow solve, a
network, a constant-velocity guess): a direct method converges only within its basin (a few pixels at
the coarsest level).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import torch
import torch.nn.functional as F

from movo.geometry._checks import check_inputs
from movo.geometry.pose import inverse_pose
from movo.geometry.pose_solver import _project_with_jacobian, _se3_exp

__all__ = ["RGBDAlignment", "align_rgbd", "rgbd_residuals"]

#: luminance weights of an RGB image (ITU-R BT.601), used to turn colour into grey.
_LUMA = (0.299, 0.587, 0.114)

#: entries kept in a ``frame_cache`` (a keyframe's and a pair's pyramids and stacks).
_CACHE_SIZE = 12

#: largest relative depth change per pixel of the geometric term's pixels (larger: a depth edge).
_EDGE_SLOPE = 0.05


@dataclass(frozen=True)
class RGBDAlignment:
    """Result of :func:`align_rgbd` for a batch.

    Attributes:
        T_rel: (B, 4, 4) the pose of camera t+1 in camera t.
        photometric_rmse: (B,) RMS of the photometric residuals of the used pixels at the finest level
            (intensity units of the input, e.g. [0, 1]).
        inlier_fraction: (B,) share of frame t's usable pixels (valid depth, inside the image) that land
            inside frame t+1 and carry weight > 0.5 at the finest level: a small value means little overlap
            or a failed alignment.
        pixels: (B,) number of pixels used at the finest level.
        information: (B, 6, 6) the Gauss-Newton matrix of the last step at the finest level, summed over
            the pixels, for the left se(3) increment of ``T_rel^-1`` (``(upsilon, omega)``, each term
            in units of its robust scale): the inverse of the estimate's covariance if the pixels' errors
            were independent (they are not; use it to weigh two estimates against each other). With
            ``brightness=True``, the information of the pose with the brightness change unknown.
        brightness: (B, 2) the estimated ``(gain, bias)`` with ``I_{t+1} = gain I_t + bias`` (``(1, 0)``
            without ``brightness=True``).
    """

    T_rel: torch.Tensor
    photometric_rmse: torch.Tensor
    inlier_fraction: torch.Tensor
    pixels: torch.Tensor
    information: torch.Tensor
    brightness: torch.Tensor


def _grey(image: torch.Tensor) -> torch.Tensor:
    """(B, C, H, W) -> (B, 1, H, W): luminance of RGB, the channel itself for grey, the mean otherwise."""
    if image.shape[1] == 3:
        weights = torch.tensor(_LUMA, dtype=image.dtype, device=image.device).view(1, 3, 1, 1)
        return (image * weights).sum(dim=1, keepdim=True)
    return image.mean(dim=1, keepdim=True)


def _halve_camera(camera_matrix: torch.Tensor) -> torch.Tensor:
    """K of an image halved by 2x2 averaging: pixel centres at integers, so u' = (u + 0.5) / 2 - 0.5."""
    out = camera_matrix.clone()
    out[:, 0, 0] = camera_matrix[:, 0, 0] / 2
    out[:, 1, 1] = camera_matrix[:, 1, 1] / 2
    out[:, 0, 2] = (camera_matrix[:, 0, 2] + 0.5) / 2 - 0.5
    out[:, 1, 2] = (camera_matrix[:, 1, 2] + 0.5) / 2 - 0.5
    return out


def _halve_depth(depth: torch.Tensor) -> torch.Tensor:
    """2x2 mean of the valid depths of a block; a block is invalid when none is valid or its valid depths
    differ by more than 5 % (a depth edge: the mean would be a point on neither surface)."""
    ok = torch.isfinite(depth) & (depth > 0)
    d = torch.where(ok, depth, torch.zeros_like(depth))
    count = F.avg_pool2d(ok.to(d.dtype), 2, ceil_mode=True)
    mean = F.avg_pool2d(d, 2, ceil_mode=True) / count.clamp_min(1e-12)
    # the largest and the smallest valid depth of each block, in one pooling of two channels
    extremes = F.max_pool2d(
        torch.cat([d, torch.where(ok, -d, torch.full_like(d, -math.inf))], dim=1), 2, ceil_mode=True
    )
    high, low = extremes[:, :1], -extremes[:, 1:]
    keep = (count > 0) & (high <= 1.05 * low)
    return torch.where(keep, mean, torch.zeros_like(mean))


def _gradients(x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Central differences (B, C, H, W) -> d/du, d/dv (one-sided at the border)."""
    padded = F.pad(x, (1, 1, 1, 1), mode="replicate")
    du = (padded[..., 1:-1, 2:] - padded[..., 1:-1, :-2]) / 2
    dv = (padded[..., 2:, 1:-1] - padded[..., :-2, 1:-1]) / 2
    return du, dv


def _levels(x: torch.Tensor, levels: int, halve) -> list[list[torch.Tensor]]:
    """Per sample of a batch, ``x`` at each level (fine to coarse), each level ``halve`` of the one before."""
    out = []
    for b in range(x.shape[0]):
        chain = [x[b : b + 1]]
        for _ in range(levels - 1):
            chain.append(halve(chain[-1]))
        out.append(chain)
    return out


def _grey_levels(image: torch.Tensor, dtype: torch.dtype, levels: int) -> list[list[torch.Tensor]]:
    """Per sample of a batch, the grey image at each level (fine to coarse): 2x2 means."""
    return _levels(_grey(image.to(dtype)), levels, lambda grey: F.avg_pool2d(grey, 2, ceil_mode=True))


def _depth_levels(depth: torch.Tensor, dtype: torch.dtype, levels: int) -> list[list[torch.Tensor]]:
    """Per sample of a batch, the depth at each level (fine to coarse): :func:`_halve_depth`."""
    return _levels(depth.to(dtype), levels, _halve_depth)


def _stack_levels(
    image_next: torch.Tensor,
    depth_next: torch.Tensor | None,
    dtype: torch.dtype,
    levels: int,
    cache: dict | None = None,
) -> list[torch.Tensor]:
    """Frame t+1's :func:`_target_stack` at each level (fine to coarse), for one sample; with a
    ``cache``, its grey and depth levels are kept there too, for when the frame is frame t."""
    greys = _cached(
        cache, ("grey", levels, dtype), (image_next,), lambda: _grey_levels(image_next, dtype, levels)
    )[0]
    depths = None
    if depth_next is not None:
        depths = _cached(
            cache, ("depth", levels, dtype), (depth_next,), lambda: _depth_levels(depth_next, dtype, levels)
        )[0]
    return [_target_stack(greys[level], None if depths is None else depths[level]) for level in range(levels)]


def _target_stack(grey_next: torch.Tensor, depth_next: torch.Tensor | None) -> torch.Tensor:
    """The (1, C, H, W) stack of frame t+1 sampled once per Gauss-Newton step: intensity and its gradients,
    and with ``depth_next`` its depth, the depth's gradients and where it is smooth."""
    du, dv = _gradients(grey_next)
    channels = [grey_next, du, dv]
    if depth_next is not None:
        ok_next = torch.isfinite(depth_next) & (depth_next > 0)
        d_next = torch.where(ok_next, depth_next, torch.zeros_like(depth_next))
        ddu, ddv = _gradients(d_next)
        # a depth edge (a jump between surfaces) has no useful gradient: keep pixels whose depth changes by
        # less than _EDGE_SLOPE of itself per pixel, and their neighbours
        smooth = ok_next & (torch.maximum(ddu.abs(), ddv.abs()) < _EDGE_SLOPE * d_next)
        smooth = -F.max_pool2d(-smooth.to(d_next.dtype), 3, stride=1, padding=1)
        channels += [d_next, ddu, ddv, smooth]
    return torch.cat(channels, dim=1)


def _cached(cache: dict | None, key: tuple, sources: tuple, make) -> Any:
    """``make()``, or its value kept in ``cache`` for the same source tensors (same objects, unmodified):
    the pyramid of a keyframe serves every pair aligned with it, frame t+1's serves both alignments of
    a pair. The entry holds the sources, so their ids cannot be reused while it lives."""
    if cache is None:
        return make()
    key = (*key, *(id(t) for t in sources))  # one entry per source (the keyframe's beside frame t's)
    versions = tuple(None if t is None else t._version for t in sources)
    hit = cache.get(key)
    if hit is not None and all(a is b for a, b in zip(hit[0], sources, strict=True)) and hit[1] == versions:
        return hit[2]
    value = make()
    cache[key] = (sources, versions, value)
    while len(cache) > _CACHE_SIZE:
        cache.pop(next(iter(cache)))
    return value


def _student_t_weights(
    residual: torch.Tensor, mask: torch.Tensor, nu: float, variance: torch.Tensor | None, iterations: int = 2
) -> tuple[torch.Tensor, torch.Tensor]:
    """IRLS weights of a Student-t with ``nu`` degrees of freedom over the pixels of ``mask`` (0 elsewhere)
    and its variance, the fixed point of sigma^2 = mean(w r^2) as in DVO, iterated from ``variance`` (the
    previous step's) or from the mean square. Returns (weights / sigma^2, sigma^2)."""
    r2 = residual.detach() ** 2 * mask
    count = mask.sum().clamp_min(1)
    if variance is None:
        variance = (r2.sum() / count).clamp_min(1e-12)
    for _ in range(iterations):
        weight = (nu + 1) / (nu + r2 / variance)
        variance = ((weight * r2).sum() / count).clamp_min(1e-12)
    weight = mask * (nu + 1) / (nu + r2 / variance)
    return weight / variance, variance


def _gradient_rows(
    a: torch.Tensor, b: torch.Tensor, x: torch.Tensor, y: torch.Tensor, iz: torch.Tensor
) -> torch.Tensor:
    """(N, 6) rows ``(a, b) @ d pixel / d xi`` of image gradients ``(a, b)`` (already times fx, fy) at the
    projections of points with normalised coordinates ``(x, y)`` and inverse depth ``iz``, for the left
    se(3) increment ``xi = (upsilon, omega)`` (the pinhole derivative of
    ``pose_solver._project_with_jacobian``, contracted with the gradient: 6 columns instead of 12)."""
    return torch.stack(
        [
            a * iz,
            b * iz,
            -(a * x + b * y) * iz,
            -a * x * y - b * (1 + y * y),
            a * (1 + x * x) + b * x * y,
            b * x - a * y,
        ],
        dim=-1,
    )


def _sample(image: torch.Tensor, pixels: torch.Tensor) -> torch.Tensor:
    """Bilinear values (C, N) of a (1, C, H, W) image at (N, 2) pixel coordinates (centres at integers)."""
    height, width = image.shape[-2:]
    grid = torch.stack(
        [2 * pixels[:, 0] / max(width - 1, 1) - 1, 2 * pixels[:, 1] / max(height - 1, 1) - 1], dim=-1
    )
    return F.grid_sample(image, grid.view(1, 1, -1, 2).to(image.dtype), align_corners=True)[0, :, 0]


def _select(depth: torch.Tensor, valid: torch.Tensor | None, max_pixels: int) -> torch.Tensor:
    """Flat indices of the usable pixels of one (1, 1, H, W) depth map on a regular grid of at most
    ``max_pixels`` (every s-th row and column, starting at s // 2)."""
    height, width = depth.shape[-2:]
    stride = 1
    while math.ceil(height / stride) * math.ceil(width / stride) > max_pixels:
        stride += 1
    ok = torch.isfinite(depth[0, 0]) & (depth[0, 0] > 0)
    if valid is not None:
        ok = ok & valid
    grid = torch.zeros_like(ok)
    grid[stride // 2 :: stride, stride // 2 :: stride] = True
    return torch.nonzero((ok & grid).reshape(-1)).reshape(-1)


def _align_level(
    grey: torch.Tensor,
    depth: torch.Tensor,
    stack: torch.Tensor,
    camera_matrix: torch.Tensor,
    G: torch.Tensor,
    valid: torch.Tensor | None,
    *,
    use_depth: bool,
    iterations: int,
    geometric_weight: float,
    nu: float,
    tolerance: float,
    max_pixels: int,
    min_depth: float,
    depth_power: float = 0.0,
    affine: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor | None, dict[str, torch.Tensor]]:
    """Gauss-Newton steps at one level: frame t's ``grey`` and ``depth`` against frame t+1's
    :func:`_target_stack` (``use_depth``: it holds the depth channels and the geometric term is used).
    With ``affine`` (2,) = (gain - 1, bias) the photometric model is ``I_{t+1} = gain I_t + bias``, and
    the two are estimated with the pose (returned updated; the information is the pose's marginal)."""
    height, width = grey.shape[-2:]
    work = grey.dtype  # per-pixel arithmetic; the pose and its 6x6 systems stay in G's float64
    index = _select(depth, valid, max_pixels)
    v, u = index // width, index % width
    d = depth.reshape(-1)[index]
    K = camera_matrix.to(work)
    fx, fy, cx, cy = K[0, 0, 0], K[0, 1, 1], K[0, 0, 2], K[0, 1, 2]
    points = torch.stack([(u.to(work) - cx) / fx * d, (v.to(work) - cy) / fy * d, d], dim=-1)  # N x 3
    reference = grey.reshape(-1)[index]  # N
    info: dict[str, torch.Tensor] = {}
    eye = torch.eye(6 if affine is None else 8, dtype=G.dtype, device=G.device)
    zero, one = torch.zeros_like(d), torch.ones_like(d)
    variance_photo = variance_geo = None
    fx_, fy_, cx_, cy_ = (float(v) for v in (fx, fy, cx, cy))
    for _ in range(iterations):
        Gw = G.to(work)
        moved = points @ Gw[0, :3, :3].T + Gw[0, :3, 3]  # N x 3
        X, Y, Z = moved.unbind(-1)
        front = Z > min_depth
        iz = 1.0 / torch.where(front, Z, one)
        x, y = X * iz, Y * iz
        pixels = torch.stack([fx_ * x + cx_, fy_ * y + cy_], dim=-1)  # N x 2
        inside = front & (pixels[:, 0] >= 0) & (pixels[:, 0] <= width - 1)
        inside = inside & (pixels[:, 1] >= 0) & (pixels[:, 1] <= height - 1)
        mask = inside.to(work)
        count = mask.sum()
        if float(count) < 6:
            break
        values = _sample(stack, pixels)  # C x N
        j_photo = _gradient_rows(values[1] * fx_, values[2] * fy_, x, y, iz)  # N x 6
        if affine is None:
            r_photo = values[0] - reference
        else:
            a = affine.to(work)
            r_photo = values[0] - (1 + a[0]) * reference - a[1]
            j_photo = torch.cat([j_photo, -reference[:, None], -one[:, None]], dim=1)  # N x 8
        w_photo, variance_photo = _student_t_weights(r_photo, mask, nu, variance_photo)
        J, r, w = j_photo, r_photo, w_photo
        if use_depth:
            # depth of frame t+1 at the warped pixel against the warped point's own depth, where all four
            # depth samples of the bilinear interpolation are valid and smooth
            geometric = mask * (values[6] > 0.999).to(work)
            r_geo = values[3] - Z
            j_geo = _gradient_rows(values[4] * fx_, values[5] * fy_, x, y, iz)
            j_geo = j_geo - torch.stack([zero, zero, one, Y, -X, zero], dim=-1)  # minus d z / d xi
            if affine is not None:
                j_geo = torch.cat([j_geo, torch.zeros_like(j_geo[:, :2])], dim=1)
            if depth_power:
                # depth sensors' noise grows with distance (Kinect: sigma ~ z^2): residuals in units of it
                scale = Z.detach().clamp_min(min_depth) ** -depth_power
                r_geo, j_geo = r_geo * scale, j_geo * scale[:, None]
            if float(geometric.sum()) >= 6:
                w_geo, variance_geo = _student_t_weights(r_geo, geometric, nu, variance_geo)
                J, r, w = (
                    torch.cat([J, j_geo]),
                    torch.cat([r, r_geo]),
                    torch.cat([w, geometric_weight * w_geo]),
                )
        weighted = (J * w[:, None]).T.to(G.dtype)  # 6 x M
        hessian = weighted @ J.to(G.dtype) / float(count)
        gradient = weighted @ r.to(G.dtype) / float(count)
        system = hessian + 1e-9 * hessian.diagonal().mean().clamp_min(1e-12) * eye
        step, status = torch.linalg.solve_ex(system, -gradient[:, None])
        if int(status) != 0 or not bool(torch.isfinite(step).all()):
            break
        if affine is not None:
            affine = affine + step[6:, 0]
            step = step[:6]
        G = _se3_exp(step.T) @ G
        # statistics of the last step's residuals (one step before the returned pose: close enough for a
        # test of success, and free)
        info = {
            "r_photo": r_photo,
            "w_photo": w_photo,
            "variance": variance_photo,
            "mask": mask,
            "count": count,
            "hessian": hessian.detach() * float(count),
            "system": system.detach(),
        }
        if float(step.detach().abs().max()) < tolerance:
            break
    if not info:
        return G, affine, {}
    mask, count, hessian = info["mask"], info["count"], info["hessian"]
    if affine is not None:  # the pose's information with the brightness unknown: its block's Schur complement
        hessian = hessian[:6, :6] - hessian[:6, 6:] @ torch.linalg.solve(
            info["system"][6:, 6:] * float(count), hessian[6:, :6]
        )
    inliers = ((info["w_photo"] * info["variance"] > 0.5).to(work) * mask).sum()
    return (
        G,
        affine,
        {
            "photometric_rmse": ((info["r_photo"].detach() ** 2 * mask).sum() / count).sqrt().to(G.dtype),
            "inlier_fraction": inliers.to(G.dtype) / max(len(index), 1),
            "pixels": count.detach().to(G.dtype),
            "information": hessian,
        },
    )


def align_rgbd(
    image: torch.Tensor,
    image_next: torch.Tensor,
    depth: torch.Tensor,
    camera_matrix: torch.Tensor,
    *,
    depth_next: torch.Tensor | None = None,
    initial_T_rel: torch.Tensor | None = None,
    valid: torch.Tensor | None = None,
    levels: int = 3,
    iterations: int | Sequence[int] = (5, 3, 2),
    geometric_weight: float = 1.0,
    nu: float = 5.0,
    tolerance: float = 1e-5,
    max_pixels: int = 8000,
    min_depth: float = 1e-3,
    depth_power: float = 2.0,
    brightness: bool = False,
    frame_cache: dict | None = None,
) -> RGBDAlignment:
    r"""Relative pose of two RGB-D frames by direct, robust alignment on an image pyramid.

    For each level, coarse to fine, Gauss-Newton minimises over :math:`G = T_{rel}^{-1}` (left update
    :math:`G \leftarrow \exp(\hat\xi) G`, as :func:`~movo.geometry.solve_pose`)

    .. math::

        \sum_p w_p\, \big(I_{t+1}(\pi(G P_p)) - I_t(p)\big)^2
        \;+\; \lambda \sum_p w'_p\, \big(D_{t+1}(\pi(G P_p)) - [G P_p]_z\big)^2,
        \qquad P_p = D_t(p)\, K^{-1} (u, v, 1)^\top,

    with IRLS weights of a Student-t (``nu`` degrees of freedom; each term's scale re-estimated at
    every step, so that :math:`w` and :math:`w'` are in units of the inverse variance of each term),
    :math:`\lambda` = ``geometric_weight``, bilinear sampling of frame t+1 and its central-difference
    gradients (forward compositional).

    **Convention:** docs/conventions.md's frames and pixels (pixel centres at integers; ``T_rel`` the
    pose of camera t+1 in camera t, so :math:`P_{t+1} = R^\top (P_t - t)`); images in any fixed range
    (colour is turned into luminance), depth metric z-depth with 0 / non-finite for unknown. The pyramid
    halves images by 2x2 means, depth by the mean of a block's valid depths (a block whose depths differ by
    more than 5 % is unknown) and K by the pixel-centre rule. Each level uses at most ``max_pixels`` pixels
    of frame t on a regular grid (valid depth, inside ``valid``). Without ``depth_next`` (or with
    ``geometric_weight=0``) only the photometric term is used. The result is differentiable with respect
    to the inputs through the unrolled iterations (weights held constant in the backward pass). A pair
    with fewer than 6 usable pixels keeps the start.

    Args:
        image: frame t, (B, C, H, W).
        image_next: frame t+1, (B, C, H, W).
        depth: metric depth of frame t, (B, 1, H, W).
        camera_matrix: K, (B, 3, 3).
        depth_next: metric depth of frame t+1, (B, 1, H, W), for the geometric term.
        initial_T_rel: start, (B, 4, 4) (identity by default).
        valid: optional (B, 1, H, W) mask of frame t's pixels to use.
        levels: pyramid levels (1 = the input size only).
        iterations: Gauss-Newton steps at most, per level (coarse to fine) or one number for all.
        geometric_weight: :math:`\lambda`, the weight of the depth term relative to the photometric one
            (each normalised by its own robust scale).
        nu: degrees of freedom of the Student-t weights.
        tolerance: stop a level when every update component is below it (rad, m).
        max_pixels: pixels per level at most.
        min_depth: smallest depth in front of camera t+1 for a point to count.
        depth_power: the depth residual is divided by depth to this power (2: a sensor's noise).
        brightness: estimate a gain and a bias between the frames' intensities with the pose (the
            photometric residual becomes :math:`I_{t+1}(\pi(G P_p)) - a I_t(p) - b`), for cameras with
            auto exposure or changing light.
        frame_cache: a dict in which the pyramids of the inputs are kept between calls (a batch of one):
            calls with the same, unmodified ``image`` / ``depth`` or ``image_next`` / ``depth_next``
            tensor objects reuse them (e.g. a keyframe aligned with many frames).

    Returns:
        :class:`RGBDAlignment` (``T_rel`` in the dtype of ``image`` promoted to at least float64 inside).

    Example:
        >>> K = torch.tensor([[[40.0, 0, 15.5], [0, 40, 11.5], [0, 0, 1]]])
        >>> u = torch.arange(32.0).view(1, 1, 1, 32).expand(1, 1, 24, 32)
        >>> image = (0.5 + 0.4 * torch.sin(u / 3)).expand(1, 3, 24, 32)  # a textured wall 2 m away
        >>> result = align_rgbd(image, image, torch.full((1, 1, 24, 32), 2.0), K)
        >>> result.T_rel.allclose(torch.eye(4, dtype=torch.float64))
        True
    """
    check_inputs(
        image=(image, ["B", "C", "H", "W"]),
        image_next=(image_next, ["B", "C", "H", "W"]),
        depth=(depth, ["B", 1, "H", "W"]),
        camera_matrix=(camera_matrix, ["B", 3, 3]),
    )
    if depth_next is not None:
        check_inputs(depth=(depth, ["B", 1, "H", "W"]), depth_next=(depth_next, ["B", 1, "H", "W"]))
    if not isinstance(levels, int) or levels < 1:
        raise ValueError(f"levels must be a positive integer, got {levels!r}")
    per_level = [iterations] * levels if isinstance(iterations, int) else list(iterations)
    if len(per_level) != levels or not all(isinstance(n, int) and n >= 0 for n in per_level):
        raise ValueError(
            f"iterations must be a non-negative integer or one per level ({levels}, coarse to fine), "
            f"got {iterations!r}"
        )
    if not geometric_weight >= 0:
        raise ValueError(f"geometric_weight must be >= 0, got {geometric_weight!r}")
    if not nu > 0:
        raise ValueError(f"nu must be positive, got {nu!r}")
    batch = image.shape[0]
    work = torch.float64  # the pose, its updates and 6x6 systems
    pixel_dtype = torch.promote_types(image.dtype, torch.float32)  # the per-pixel arithmetic
    if initial_T_rel is None:
        initial_T_rel = torch.eye(4, dtype=work, device=image.device).expand(batch, 4, 4)
    elif initial_T_rel.shape != (batch, 4, 4):
        raise ValueError(f"initial_T_rel must have shape {(batch, 4, 4)}, got {tuple(initial_T_rel.shape)}")
    poses, rmse, inliers, pixels, information, affines = [], [], [], [], [], []
    # with a cache, the inputs themselves are the keys: only a batch of one keeps their identity
    cache = frame_cache if batch == 1 else None
    uses_depth = depth_next is not None and geometric_weight > 0
    greys_all = _cached(
        cache, ("grey", levels, pixel_dtype), (image,), lambda: _grey_levels(image, pixel_dtype, levels)
    )
    depths_all = _cached(
        cache, ("depth", levels, pixel_dtype), (depth,), lambda: _depth_levels(depth, pixel_dtype, levels)
    )
    for b in range(batch):
        one = slice(b, b + 1)
        stacks = _cached(
            cache,
            ("stack", levels, uses_depth, pixel_dtype),
            (image_next, depth_next if uses_depth else None),
            lambda one=one: _stack_levels(
                image_next if cache is not None else image_next[one],
                (depth_next if cache is not None else depth_next[one]) if uses_depth else None,
                pixel_dtype,
                levels,
                cache,
            ),
        )
        greys, depths = greys_all[b], depths_all[b]
        cameras = _levels(camera_matrix[one].to(work), levels, _halve_camera)[0]
        pyramid = [(greys[level], depths[level], stacks[level], cameras[level]) for level in range(levels)]
        pyramid = pyramid[::-1]  # coarse to fine
        G = inverse_pose(initial_T_rel[one].to(work))
        affine = torch.zeros(2, dtype=work, device=image.device) if brightness else None
        info: dict[str, torch.Tensor] = {}
        for level, (grey, d, stack, K) in enumerate(pyramid):
            mask = None
            if valid is not None:
                mask = valid[b, 0].bool()
                if level < len(pyramid) - 1:  # a coarse pixel is usable where every pixel of its block is
                    factor = 2 ** (len(pyramid) - 1 - level)
                    mask = -F.max_pool2d(-mask[None, None].float(), factor, ceil_mode=True)[0, 0] > 0.5
            G, affine, info = _align_level(
                grey,
                d,
                stack,
                K,
                G,
                mask,
                use_depth=uses_depth,
                iterations=per_level[level],
                geometric_weight=geometric_weight,
                nu=nu,
                tolerance=tolerance,
                max_pixels=max_pixels,
                min_depth=min_depth,
                depth_power=depth_power,
                affine=affine,
            )
        poses.append(inverse_pose(G))
        gain_bias = torch.tensor([1.0, 0.0], dtype=work, device=image.device)
        affines.append(gain_bias if affine is None else gain_bias + affine)
        zero = torch.zeros((), dtype=work, device=image.device)
        rmse.append(info.get("photometric_rmse", zero.new_tensor(math.nan)))
        inliers.append(info.get("inlier_fraction", zero).to(work))
        pixels.append(info.get("pixels", zero))
        information.append(info.get("information", torch.zeros(6, 6, dtype=work, device=image.device)))
    return RGBDAlignment(
        T_rel=torch.cat(poses),
        photometric_rmse=torch.stack(rmse),
        inlier_fraction=torch.stack(inliers),
        pixels=torch.stack(pixels),
        information=torch.stack(information),
        brightness=torch.stack(affines),
    )


def rgbd_residuals(
    image: torch.Tensor,
    image_next: torch.Tensor,
    depth: torch.Tensor,
    camera_matrix: torch.Tensor,
    T_rel: torch.Tensor,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Photometric residuals ``I_{t+1}(pi(T_rel^-1 P)) - I_t(p)`` of every pixel of frame t, (B, 1, H, W),
    and where they are defined (valid depth, in front of and inside frame t+1), (B, 1, H, W) bool: the
    quantity :func:`align_rgbd` minimises, for checks and plots."""
    check_inputs(
        image=(image, ["B", "C", "H", "W"]),
        image_next=(image_next, ["B", "C", "H", "W"]),
        depth=(depth, ["B", 1, "H", "W"]),
        camera_matrix=(camera_matrix, ["B", 3, 3]),
    )
    batch, _, height, width = image.shape
    work = torch.promote_types(image.dtype, torch.float64)
    out = torch.zeros(batch, 1, height, width, dtype=work, device=image.device)
    ok = torch.zeros(batch, 1, height, width, dtype=torch.bool, device=image.device)
    G = inverse_pose(T_rel.to(work))
    for b in range(batch):
        grey, grey_next = _grey(image[b : b + 1].to(work)), _grey(image_next[b : b + 1].to(work))
        index = _select(depth[b : b + 1], None, height * width)
        v, u = index // width, index % width
        d = depth[b, 0].reshape(-1)[index].to(work)
        K = camera_matrix[b].to(work)
        points = torch.stack([(u - K[0, 2]) / K[0, 0] * d, (v - K[1, 2]) / K[1, 1] * d, d], dim=-1)
        moved = points @ G[b, :3, :3].T + G[b, :3, 3]
        pixels, _, front = _project_with_jacobian(moved[None], K[None], 1e-3)
        pixels, front = pixels[0], front[0]
        inside = front & (pixels[:, 0] >= 0) & (pixels[:, 0] <= width - 1)
        inside = inside & (pixels[:, 1] >= 0) & (pixels[:, 1] <= height - 1)
        values = _sample(grey_next, pixels)[0] - grey.reshape(-1)[index]
        out[b, 0].view(-1)[index[inside]] = values[inside]
        ok[b, 0].view(-1)[index[inside]] = True
    return out, ok
