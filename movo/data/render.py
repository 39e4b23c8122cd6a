"""Exact ray casting and procedural texturing of box scenes (the renderer of the synthetic generator).

This module owns the pixels: given a :class:`~movo.data.scene.Scene` (a ground plane and yaw-oriented
boxes, one of which may be a room seen from inside), a camera pose ``T_w_c`` and a camera matrix, it
casts one ray per pixel centre, keeps the nearest hit (analytic slab test per box, analytic plane hit for
the ground), and shades the hit with a periodic procedural texture attached to the surface, so that the
texture moves rigidly with the surface. Depth is the exact z-depth of the hit. Nothing here knows about
trajectories, datasets or files.

Speed: each box is tested only on the 8x8 pixel tiles its exact screen rectangle touches (the rectangle
bounds its corners in front of the near plane and its edges' crossings of that plane), all (box, tile)
pairs of all views in one batch of tensor ops, so the cost scales with the image area the boxes cover, not
with image area times box count. The caster also records the face each ray enters through (the slab it
enters last), so shading evaluates per-face affine maps of the ray (texture coordinates, normal, mip
level) gathered by surface and face in one lookup. Textures are mip-mapped and sampled trilinearly from
one atlas with a single ``grid_sample``: the level follows the pixel footprint on the surface, which keeps
far surfaces free of aliasing (aliased texture would make frame t and frame t+1 disagree). The
elementwise chains (slab test, ground and room hits, texture coordinates, colour) are
:func:`movo._compile.fused` kernels: compiled by ``torch.compile`` at 90x160 and up, eager otherwise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import torch
import torch.nn.functional as F

from movo._compile import fused

if TYPE_CHECKING:
    from movo.data.scene import Scene

__all__ = ["RENDER_VERSION", "TextureBank", "RenderedFrame", "render_frame", "render_views", "ray_grid"]

#: Version of the rendered pixels. Any change of the renderer that changes a rendered value (RGB, depth,
#: flow, valid) bumps it; experiment tables record it with their data, so that numbers measured on
#: differently rendered data are never mixed. Version 1: the renderer of 2026-12-15 (mip-mapped atlas
#: with 6 channels, fused kernels).
RENDER_VERSION = 1

_NEAR = 0.05  # metres; hits closer than this are ignored (the camera is never that close to a surface)
_FAR = 1e30  # "no hit" distance: finite, so that masks can be applied by arithmetic
# the views of render_views: R_wc (V, 3, 3), t_wc (V, 3), the box axes (V, N, 3, 3) and centres (V, N, 3)
# in each camera frame, the box half sizes (N, 3)
_Geometry = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]


def _select(mask: torch.Tensor, value: torch.Tensor, other: float) -> torch.Tensor:
    """``torch.where(mask, value, other)`` for a finite ``value`` and a float 0 / 1 ``mask``, by
    arithmetic: on CPU ``where`` and ``masked_fill`` with a bool mask run several times slower than a
    multiply by the mask as floats."""
    return value * mask + other * (1.0 - mask)


def _mask(compare, tensor: torch.Tensor, other: torch.Tensor | float) -> torch.Tensor:
    """``compare(tensor, other)`` (e.g. ``torch.gt``) as float 0 / 1: on CPU, making or reading a bool
    tensor (a comparison, ``.float()``, ``torch.where``) costs several float passes over the data."""
    return compare(tensor, other, out=torch.empty_like(tensor))


class TextureBank:
    """A bank of periodic RGB textures with mip-maps, generated deterministically from a seed.

    Each texture is a periodic random field with a ``1/f**beta`` amplitude spectrum (a sum of sinusoids
    with integer frequencies, so it tiles seamlessly), coloured between two random colours, plus a small
    independent per-channel field; every second texture gets a tile/brick grid of darker lines. That gives
    detail at every scale for a flow estimator and no seams.

    Args:
        num_textures: number of textures.
        size: texels per side of level 0, a power of two.
        seed: random seed; the same seed gives the same bank.

    Example:
        >>> bank = TextureBank(num_textures=2, size=64, seed=0)
        >>> bank.levels
        7
    """

    def __init__(self, num_textures: int = 12, size: int = 256, seed: int = 0) -> None:
        if num_textures < 1:
            raise ValueError(f"num_textures must be >= 1, got {num_textures}")
        if size < 4 or size & (size - 1):
            raise ValueError(f"size must be a power of two >= 4, got {size}")
        self.num_textures = num_textures
        self.size = size
        self.levels = int(math.log2(size)) + 1
        gen = torch.Generator().manual_seed(int(seed))
        textures = torch.stack([self._make_texture(i, gen) for i in range(num_textures)])  # T x 3 x S x S
        pyramid = [textures]
        for _ in range(1, self.levels):
            pyramid.append(F.avg_pool2d(pyramid[-1], 2))
        # one atlas image holding every level of every texture: level l in its own band of rows, texture i
        # in its own band of columns at every level (so its column origin does not depend on the level);
        # each tile carries a copy of its last row and column before its first and of its first after its
        # last, so that bilinear sampling of a coordinate wrapped into [-0.5, side - 0.5) never needs the
        # other side of the tile. Channels 3-5 of a level-l texel hold level l + 1 at its centre (bilinear,
        # periodic; the last level holds itself): one bilinear lookup at level l then gives both levels of
        # a trilinear lookup, level l + 1 interpolated through the level-l grid (which rounds off its
        # bilinear kinks between texel centres, a small extra blur)
        heights = [(size >> level) + 2 for level in range(self.levels)]
        atlas = torch.zeros(6, sum(heights), num_textures * (size + 2))
        top = 0
        for level, images in enumerate(pyramid):
            side = size >> level
            if level + 1 < self.levels:  # level l + 1 at the level-l texel centres i / 2 - 1/4
                coarse = pyramid[level + 1]
                coarse = torch.cat([coarse[:, :, -1:], coarse, coarse[:, :, :1]], dim=2)
                coarse = torch.cat([coarse[:, :, :, -1:], coarse, coarse[:, :, :, :1]], dim=3)
                upsampled = F.interpolate(coarse, scale_factor=2, mode="bilinear", align_corners=False)
                images = torch.cat([images, upsampled[:, :, 2 : side + 2, 2 : side + 2]], dim=1)
            else:
                images = torch.cat([images, images], dim=1)
            wrapped = torch.cat([images[:, :, -1:], images, images[:, :, :1]], dim=2)
            wrapped = torch.cat([wrapped[:, :, :, -1:], wrapped, wrapped[:, :, :, :1]], dim=3)
            for i in range(num_textures):  # T x 6 x (side + 2) x (side + 2) tiles
                left = i * (size + 2)
                atlas[:, top : top + side + 2, left : left + side + 2] = wrapped[i]
            top += side + 2
        self.atlas = atlas[None].contiguous(memory_format=torch.channels_last)  # 1 x 6 x Ha x Wa

    def _make_texture(self, index: int, gen: torch.Generator) -> torch.Tensor:
        size = self.size
        freq_y = torch.fft.fftfreq(size, d=1.0 / size).abs()
        freq_x = torch.fft.rfftfreq(size, d=1.0 / size)
        radius = torch.sqrt(freq_y[:, None] ** 2 + freq_x[None, :] ** 2)
        beta = 0.6 + 0.5 * torch.rand((), generator=gen).item()
        amplitude = torch.where(radius > 0, radius.clamp(min=1.0) ** -beta, torch.zeros_like(radius))

        def field(channels: int) -> torch.Tensor:
            phase = torch.rand(channels, *radius.shape, generator=gen) * (2 * math.pi)
            magnitude = amplitude * torch.randn(channels, *radius.shape, generator=gen).abs()
            noise = torch.fft.irfft2(torch.polar(magnitude, phase), s=(size, size))
            return noise / noise.std(dim=(-2, -1), keepdim=True).clamp(min=1e-12)

        luminance = field(1)  # 1 x S x S, unit variance
        colour_a = 0.25 + 0.6 * torch.rand(3, 1, 1, generator=gen)
        colour_b = 0.25 + 0.6 * torch.rand(3, 1, 1, generator=gen)
        mix = torch.sigmoid(1.5 * luminance)
        image = colour_a * mix + colour_b * (1 - mix) + 0.05 * field(3)
        image = image + 0.08 * luminance
        if index % 2 == 1:  # tiles or bricks: straight dark lines, periodic by construction
            cells = int(2 ** torch.randint(1, 4, (), generator=gen).item())
            step = size // cells
            coords = torch.arange(size)
            rows = (coords % step) < max(1, step // 16)
            shift = (coords // step % 2 * (step // 2))[:, None] if index % 4 == 1 else 0
            cols = ((coords[None, :] + shift) % step) < max(1, step // 16)
            image = torch.where(rows[:, None] | cols, image * 0.55, image)
        return image.clamp(0.0, 1.0).float()

    def sample(
        self, texture: torch.Tensor, u: torch.Tensor, v: torch.Tensor, level: torch.Tensor
    ) -> torch.Tensor:
        """Trilinear, wrapping lookup.

        Args:
            texture: (P,) or (B, P) texture index (integer values, any dtype).
            u: (P,) or (B, P) float texture coordinate along the columns, in level-0 texels.
            v: (P,) or (B, P) float texture coordinate along the rows, in level-0 texels.
            level: (P,) or (B, P) float mip level (0 = full resolution); clamped to the available levels.

        Returns:
            (3, P) or (B, 3, P) RGB in [0, 1]: a batch comes out channels second, as images do.
        """
        if u.dim() == 1:
            return self.sample(texture[None], u[None], v[None], level[None])[0]
        grid, frac = _atlas_grid(texture, u, v, level, *self._grid_constants())
        colour = self.lookup(grid)
        return torch.lerp(colour[:, :3], colour[:, 3:], frac.unsqueeze(1))

    def _grid_constants(self) -> tuple[int, int, float, float]:
        """Texels per side, levels, and the scales from atlas pixels to ``grid_sample``'s [-1, 1]."""
        _, _, atlas_height, atlas_width = self.atlas.shape
        return self.size, self.levels, 2.0 / (atlas_width - 1), 2.0 / (atlas_height - 1)

    def lookup(self, grid: torch.Tensor) -> torch.Tensor:
        """Bilinear lookup of the 6-channel atlas at (B, P, 2) ``grid_sample`` coordinates (from
        :func:`_atlas_grid`): (B, 6, P), level l in channels 0-2 and level l + 1 in channels 3-5."""
        # one batch entry per row of points, all reading the one atlas (expanded, not copied)
        atlas = self.atlas.expand(grid.shape[0], -1, -1, -1)
        colour = F.grid_sample(atlas, grid.unsqueeze(1), mode="bilinear", align_corners=True)
        return colour.view(grid.shape[0], 6, -1)


def _atlas_grid(
    texture: torch.Tensor,
    u: torch.Tensor,
    v: torch.Tensor,
    level: torch.Tensor,
    size: int,
    levels: int,
    to_x: float,
    to_y: float,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Atlas coordinates of a trilinear lookup (see :meth:`TextureBank.sample`): the (B, P, 2)
    ``grid_sample`` grid of level floor(l) and the (B, P) fraction of level l + 1 to blend in."""
    level = level.clamp(0.0, levels - 1.0)
    base = level.floor()
    frac = level - base
    # level-0 coordinates wrapped into [0, size) once; at level l the texel centres sit at integer + 0.5
    # level-l texels, so the level-l coordinate u 2**-l - 0.5 lies in [-0.5, side - 0.5), inside the
    # tile and its copies. Atlas column of level-l texel 0 of texture i: i (size + 2) + 1; atlas row:
    # top[l] + 1 with top[l] = sum over j < l of (size / 2**j + 2) = 2 size (1 - 2**-l) + 2 l (exact)
    u = u - torch.floor(u * (1.0 / size)).mul_(size)  # (remainder is slower)
    v = v - torch.floor(v * (1.0 / size)).mul_(size)
    scale = torch.exp2(base.neg())
    column = torch.mul(texture, (size + 2) * to_x).add_(0.5 * to_x - 1.0)  # i (size + 2) + 0.5
    row = torch.mul(base, 2.0 * to_y).add_((2.0 * size + 0.5) * to_y - 1.0)  # top[l] + 0.5 + 2 size 2**-l
    grid_x = torch.addcmul(column, u.mul_(to_x), scale)
    grid_y = torch.addcmul(row, v.mul_(to_y).sub_(2.0 * size * to_y), scale)
    return torch.stack([grid_x, grid_y], dim=-1), frac


@dataclass
class RenderedFrame:
    """One rendered view.

    Attributes:
        image: (3, H, W) float32 RGB in [0, 1].
        depth: (1, H, W) float32 metric z-depth, 0 where the ray hits nothing (sky).
        surface: (H, W) int64: 0 = nothing, 1 = ground, 2 + i = box i of the scene.
    """

    image: torch.Tensor
    depth: torch.Tensor
    surface: torch.Tensor


def ray_grid(height: int, width: int, camera_matrix: torch.Tensor) -> torch.Tensor:
    """Normalized camera coordinates of every pixel centre.

    Args:
        height: image height H.
        width: image width W.
        camera_matrix: (3, 3) pixel camera matrix K.

    Returns:
        (3, H, W) float32: x = (u - cx) / fx, y = (v - cy) / fy (the ray of a pixel is (x, y, 1)) and
        1 / sqrt(x^2 + y^2 + 1).

    Example:
        >>> K = torch.tensor([[10.0, 0, 1.5], [0, 10.0, 0.5], [0, 0, 1]])
        >>> ray_grid(2, 4, K)[0, 0]
        tensor([-0.1500, -0.0500,  0.0500,  0.1500])
    """
    k = camera_matrix.double()
    u = torch.arange(width, dtype=torch.float64)
    v = torch.arange(height, dtype=torch.float64)
    x = ((u - k[0, 2]) / k[0, 0])[None, :].expand(height, width)
    y = ((v - k[1, 2]) / k[1, 1])[:, None].expand(height, width)
    return torch.stack([x, y, (x.square() + y.square() + 1).rsqrt()]).float().contiguous()


def _screen_rectangles(
    corners_c: np.ndarray, camera_matrix: np.ndarray, height: int, width: int
) -> np.ndarray:
    """Pixel bounding rectangles [r0, r1, c0, c1) of boxes given their corners in the camera frame.

    The visible part of a convex box lies in the convex hull of its corners in front of the near plane and
    of the points where its edges cross that plane; the rectangle bounds their projections (one pixel of
    margin for rounding). Boxes entirely behind the near plane or outside the image get an empty rectangle.
    """
    n = corners_c.shape[0]
    # the 12 edges of a box whose corners are indexed by bits (x, y, z)
    edges = np.array([(a, a | (1 << bit)) for bit in range(3) for a in range(8) if not a & (1 << bit)])
    p0 = corners_c[:, edges[:, 0]]  # N x 12 x 3
    p1 = corners_c[:, edges[:, 1]]
    z0 = p0[..., 2] - _NEAR
    z1 = p1[..., 2] - _NEAR
    crossing = (z0 * z1) < 0
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(crossing, z0 / (z0 - z1), np.nan)
    cross_points = p0 + s[..., None] * (p1 - p0)  # NaN where the edge does not cross
    front = corners_c[..., 2] > _NEAR
    front_points = np.where(front[..., None], corners_c, np.nan)
    points = np.concatenate([front_points, cross_points], axis=1)  # N x 20 x 3
    z = np.maximum(points[..., 2], _NEAR)
    u = camera_matrix[0, 0] * points[..., 0] / z + camera_matrix[0, 2]
    v = camera_matrix[1, 1] * points[..., 1] / z + camera_matrix[1, 2]
    rect = np.zeros((n, 4), dtype=np.int64)
    # bounds over the finite points (NaN marks the missing ones), as min / max of +-inf fills, which is
    # several times faster than nanmin / nanmax; a box without any point gets an empty rectangle below
    finite = np.isfinite(u)
    any_point = finite.any(axis=1)
    if any_point.any():
        umin = np.where(finite, u, np.inf).min(axis=1)
        umax = np.where(finite, u, -np.inf).max(axis=1)
        vmin = np.where(finite, v, np.inf).min(axis=1)
        vmax = np.where(finite, v, -np.inf).max(axis=1)
        rect[:, 0] = np.clip(np.floor(vmin) - 1, 0, height)
        rect[:, 1] = np.clip(np.ceil(vmax) + 2, 0, height)
        rect[:, 2] = np.clip(np.floor(umin) - 1, 0, width)
        rect[:, 3] = np.clip(np.ceil(umax) + 2, 0, width)
    rect[~any_point] = 0
    return rect


def render_frame(
    scene: Scene,
    T_w_c: np.ndarray,
    camera_matrix: torch.Tensor,
    image_size: tuple[int, int],
    time: float = 0.0,
    *,
    rays: torch.Tensor | None = None,
) -> RenderedFrame:
    """Render image, depth and surface ids of a scene seen from a camera pose.

    Args:
        scene: the scene (ground plane, boxes, textures).
        T_w_c: (4, 4) float64 camera-to-world pose in the scene's world frame.
        camera_matrix: (3, 3) pixel camera matrix K.
        image_size: (H, W).
        time: seconds; places the independently moving boxes.
        rays: optional cached :func:`ray_grid` for ``image_size`` and K (it does not change between frames).

    Returns:
        :class:`RenderedFrame` with image (3, H, W), depth (1, H, W) and surface (H, W).

    **Convention:** camera frame x right, y down, z forward; pixel centres at integer coordinates; depth is
    the z coordinate of the hit in the camera frame, 0 where nothing is hit within ``scene.max_depth``.

    Example:
        >>> from movo.data.scene import indoor_scene
        >>> scene = indoor_scene(np.random.default_rng(0), TextureBank(2, 16, seed=0))
        >>> K = torch.tensor([[20.0, 0.0, 15.5], [0.0, 20.0, 11.5], [0.0, 0.0, 1.0]])
        >>> T = np.eye(4)
        >>> T[1, 3] = -0.8  # 0.8 m above the floor, at the room centre
        >>> frame = render_frame(scene, T, K, (24, 32))
        >>> frame.image.shape, bool((frame.depth > 0).all())
        (torch.Size([3, 24, 32]), True)
    """
    return render_views(scene, np.asarray(T_w_c)[None], camera_matrix, image_size, [time], rays=rays)[0]


def render_views(
    scene: Scene,
    T_w_c: np.ndarray,
    camera_matrix: torch.Tensor,
    image_size: tuple[int, int],
    times: list[float] | None = None,
    *,
    rays: torch.Tensor | None = None,
) -> list[RenderedFrame]:
    """:func:`render_frame` for several poses at once (one batch of tensor ops for all of them).

    Args:
        scene: the scene.
        T_w_c: (V, 4, 4) float64 camera-to-world poses.
        camera_matrix: (3, 3) K shared by the views.
        image_size: (H, W).
        times: V times in seconds (default 0).
        rays: optional cached :func:`ray_grid`.

    Returns:
        V :class:`RenderedFrame`, in the order of the poses.
    """
    height, width = image_size
    if rays is None:
        rays = ray_grid(height, width, camera_matrix)
    T_w_c = np.asarray(T_w_c, dtype=np.float64)
    if T_w_c.ndim != 3 or T_w_c.shape[1:] != (4, 4):
        raise ValueError(f"T_w_c must be (V, 4, 4), got {T_w_c.shape}")
    views = T_w_c.shape[0]
    times = [0.0] * views if times is None else list(times)
    if len(times) != views:
        raise ValueError(f"times has {len(times)} entries for {views} poses")
    K = camera_matrix.double().numpy()
    signs = np.array([[(a >> b & 1) * 2 - 1 for b in range(3)] for a in range(8)], dtype=np.float64)  # 8 x 3

    # the boxes of all views at once: V x N arrays (a Python loop over views costs more in per-call overhead)
    R_wc, t_wc = T_w_c[:, :3, :3], T_w_c[:, :3, 3]
    states = [scene.box_states(time) for time in times]  # world frame
    centers = np.stack([state[0] for state in states])  # V x N x 3
    yaws = np.stack([state[1] for state in states])  # V x N
    halves = states[0][2]  # N x 3, the same at every time
    n = halves.shape[0]
    cos, sin = np.cos(yaws), np.sin(yaws)
    # box axes (columns of Ry(yaw)) in the world frame, then in the camera frame
    axes_w = np.zeros((views, n, 3, 3))  # V x N x 3 (component) x 3 (axis)
    axes_w[..., 0, 0], axes_w[..., 2, 0] = cos, -sin
    axes_w[..., 1, 1] = 1.0
    axes_w[..., 0, 2], axes_w[..., 2, 2] = sin, cos
    axes_c = R_wc.transpose(0, 2, 1)[:, None] @ axes_w  # V x N x 3 x 3: the box axes in the camera frame
    centers_c = (centers - t_wc[:, None]) @ R_wc  # V x N x 3, R_wc^T (c - t)
    # only boxes whose bounding sphere reaches within max_depth can be drawn
    near_view, near_box = np.nonzero(
        (np.linalg.norm(centers_c, axis=-1) - np.linalg.norm(halves, axis=-1) < scene.max_depth)
        & ~scene.inside
    )
    corners_c = (
        centers_c[near_view, near_box, None, :]
        + (axes_c[near_view, near_box, None] @ (signs * halves[near_box, None])[..., None])[..., 0]
    )  # boxes near some view x 8 x 3
    rects = np.zeros((views, n, 4), dtype=np.int64)
    rects[near_view, near_box] = _screen_rectangles(corners_c, K, height, width)
    culled = np.zeros((views, n), dtype=bool)
    culled[near_view, near_box] = corners_c[..., 2].min(axis=1) > scene.max_depth
    shown = (rects[..., 1] > rects[..., 0]) & (rects[..., 3] > rects[..., 2]) & ~culled
    geometry = (R_wc, t_wc, axes_c, centers_c, halves)
    pairs = [(np.flatnonzero(shown[v]), rects[v], axes_c[v], centers_c[v], halves) for v in range(views)]
    # best: the nearest hit's distance along the ray (z-depth, the ray's z being 1); label: what each
    # pixel sees, as a float (exact integers): 6 surface + face code, the face code being 2 k + (local
    # coordinate k > 0) for the face normal to local axis k (the ground is the top of its y axis, code 3);
    # the face comes from the ray caster, which knows through which slab a ray enters
    best = torch.full((views, height, width), _FAR)
    label = torch.zeros((views, height, width))
    max_depth = torch.tensor(float(scene.max_depth))  # (a tensor: a float would compile anew per value)
    if scene.ground:
        # ground plane y_w = 0, normal (0, 1, 0): in the camera frame n_c . X_c = -t_y
        plane = np.concatenate([R_wc[:, 1, :], -t_wc[:, 1:2]], axis=1).astype(np.float32)  # V x 4
        best, label = _ground_hit(rays[:2], torch.from_numpy(plane), max_depth)
    for i in np.flatnonzero(scene.inside).tolist():
        # a room seen from inside covers the whole image: every ray leaves it through its far side
        along = np.einsum("vjk,vj->vk", axes_c[:, i], centers_c[:, i])  # V x 3: a_k . c
        slabs = np.concatenate(
            [axes_c[:, i].transpose(0, 2, 1), (along - halves[i])[..., None], (along + halves[i])[..., None]],
            axis=2,
        )  # V x 3 (axis k) x 5: a_k, lower and upper bound
        best, label = _room_exit(
            rays[:2],
            torch.from_numpy(slabs.astype(np.float32)),
            best,
            label,
            torch.tensor(6.0 * (i + 2)),
            max_depth,
        )
    if any(len(p[0]) for p in pairs):
        best, label = _cast_boxes(rays, best, label, pairs, max_depth)
    # floor(label / 6) for the integer label = 6 s + c, c < 6: (label + 0.5) / 6 sits at least 1/12 away from
    # an integer, far more than the rounding of the product (floor division with a rounding mode is slow)
    surface = label.mul(1.0 / 6.0).add_(1.0 / 12.0).floor_()
    found = _mask(torch.gt, surface, 0.0)
    depth = best * found
    surface = surface.long()
    images = _shade(scene, rays, depth, label, found, geometry, camera_matrix)
    return [
        RenderedFrame(image=images[v], depth=depth[v].unsqueeze(0), surface=surface[v]) for v in range(views)
    ]


@fused(work=lambda rays, plane, max_depth: plane.shape[0] * rays[0].numel())
def _ground_hit(
    rays: torch.Tensor, plane: torch.Tensor, max_depth: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Hits of the ground plane: (V, H, W) z-depth (``_FAR`` where missed) and label (6 + 3 where hit,
    else 0), given the (2, H, W) ray x and y and per view the plane ``n . X = d`` as (V, 4) (n, d)."""
    x, y = rays.unbind(0)
    n = plane.view(-1, 4, 1, 1)
    t_hit = (x * n[:, 0]).add_(y * n[:, 1]).add_(n[:, 2]).reciprocal_().mul_(n[:, 3])
    t_hit = t_hit.nan_to_num_(_FAR, _FAR, -_FAR)  # no hit where the ray is parallel to the ground
    hit = _mask(torch.gt, t_hit, _NEAR).mul_(_mask(torch.lt, t_hit, max_depth))
    return _select(hit, t_hit, _FAR), hit.mul_(6.0 * 1 + 3)


@fused(work=lambda rays, slabs, best, *_: best.numel())
def _room_exit(
    rays: torch.Tensor,
    slabs: torch.Tensor,
    best: torch.Tensor,
    label: torch.Tensor,
    surface_code: torch.Tensor,
    max_depth: torch.Tensor,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Where a room seen from inside is nearer than ``best`` (V, H, W): its depth and label, given the
    (2, H, W) ray x, y and per view the room's (V, 3, 5) slabs (axis a_k, lower and upper bound).

    Every ray leaves the room through its far side: the exit face is the slab with the nearest exit (the
    lower axis on ties); a ray leaves slab k through its positive side where it runs along +a_k.
    """
    x, y = rays.unbind(0)
    t_far = code = None
    for k in range(3):
        slab = slabs[:, k].unsqueeze(-1).unsqueeze(-1)  # V x 5 x 1 x 1
        inverse = (x * slab[:, 0]).add_(y * slab[:, 1]).add_(slab[:, 2]).reciprocal_()
        high = torch.maximum(inverse * slab[:, 3], inverse * slab[:, 4])
        code_k = (inverse > 0).float().add_(2 * k)
        if t_far is None:
            t_far, code = high, code_k
        else:
            code = torch.where(high < t_far, code_k, code)
            t_far = torch.minimum(t_far, high)
    t_far = t_far.nan_to_num_(_FAR, _FAR, -_FAR)
    nearer = (t_far < best) & (t_far > _NEAR) & (t_far < max_depth)
    return torch.where(nearer, t_far, best), torch.where(nearer, code.add_(surface_code), label)


_TILE = 8  # pixels per tile side of the batched box test


def _cast_boxes(
    rays: torch.Tensor,
    best: torch.Tensor,
    label: torch.Tensor,
    pairs: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]],
    max_depth: torch.Tensor,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Slab test of boxes against the pixels of their screen rectangles, batched over (box, tile) pairs.

    The image is cut into 8x8 tiles; every box is tested on the tiles its rectangle touches, all pairs
    of all views in one batch of tensor ops (a Python loop over boxes costs more in per-op overhead than in
    arithmetic at these sizes). The nearest hit per pixel is an ``amin`` reduction over the pairs of each
    tile; ``best`` (V, H, W) and ``label`` (V, H, W, 6 surface + face code, as floats) come in holding the
    ground's and the room's hits; hits beyond ``max_depth`` (a 0-d tensor) are none. The face a ray
    enters a box through is the slab it enters last (the lower axis on ties), on its negative side where
    the ray runs along +a_k.
    """
    views, height, width = best.shape
    rows_t, cols_t = -(-height // _TILE), -(-width // _TILE)
    tiles_per_view = rows_t * cols_t
    pad = (0, cols_t * _TILE - width, 0, rows_t * _TILE - height)

    def to_tiles(image: torch.Tensor, value: float) -> torch.Tensor:  # (V, H, W) -> (V * tiles, 64)
        padded = F.pad(image, pad, value=value) if any(pad) else image  # (a pad by 0 copies)
        padded = padded.view(-1, rows_t, _TILE, cols_t, _TILE).transpose(2, 3)
        return padded.reshape(-1, _TILE * _TILE)

    tiles, tile_rows, tile_cols, params = [], [], [], []
    for view, (drawn, rects, axes_c, centers_c, halves) in enumerate(pairs):
        if not len(drawn):
            continue
        # (box, tile) pairs: the tiles of each box's rectangle
        r = rects[drawn]
        tr0, tr1 = r[:, 0] // _TILE, (r[:, 1] - 1) // _TILE + 1
        tc0, tc1 = r[:, 2] // _TILE, (r[:, 3] - 1) // _TILE + 1
        n_cols = tc1 - tc0
        counts = (tr1 - tr0) * n_cols
        box = np.repeat(np.arange(len(drawn)), counts)
        within = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
        tile_row = tr0[box] + within // n_cols[box]
        tile_col = tc0[box] + within % n_cols[box]
        tile_rows.append(tile_row)
        tile_cols.append(tile_col)
        tiles.append(view * tiles_per_view + tile_row * cols_t + tile_col)
        along = np.einsum("nik,ni->nk", axes_c[drawn], centers_c[drawn])
        # per box: the components of axis k at 3k..3k+2, its slab bounds at 9 + k and 12 + k, its label
        # base 6 surface at 15
        box_params = np.concatenate(
            [
                axes_c[drawn].transpose(0, 2, 1).reshape(-1, 9),
                along - halves[drawn],
                along + halves[drawn],
                (drawn[:, None] + 2.0) * 6.0,
            ],
            axis=1,
        )
        params.append(box_params[box])
    tile_index = torch.from_numpy(np.concatenate(tiles))
    p = torch.from_numpy(np.ascontiguousarray(np.concatenate(params).T, dtype=np.float32))  # 16 x Q
    # A ray grid's x depends on the column only and y on the row only: per pair, the 8 x values of its
    # tile's columns and the 8 y values of its rows (no gather of 64 of each).
    x_cols = F.pad(rays[0, 0], (0, pad[1])).view(cols_t, _TILE).T
    y_rows = F.pad(rays[1, :, 0], (0, pad[3])).view(rows_t, _TILE).T
    xs = torch.index_select(x_cols, 1, torch.from_numpy(np.concatenate(tile_cols)))  # 8 (column) x Q
    ys = torch.index_select(y_rows, 1, torch.from_numpy(np.concatenate(tile_rows))).unsqueeze(1)  # 8 x 1 x Q
    t_hit, labels = _slab_test(xs, ys, p, max_depth)  # Q x 64 each
    scatter_index = tile_index.unsqueeze(-1).expand_as(t_hit)
    best_tiles = to_tiles(best, _FAR).scatter_reduce_(0, scatter_index, t_hit, "amin")
    # a pair wins its pixel where its hit is the nearest one (pixels no one hits are reset below);
    # labels as floats (exact below 2**24): on CPU a float scatter_reduce runs several times faster than
    # int64; the face code is below 6, so the largest label of a pixel's winners is that of its largest id
    # (eager: compiled, this gather and product run no faster)
    candidates = torch.index_select(best_tiles, 0, tile_index).eq_(t_hit).mul_(labels)
    label_tiles = to_tiles(label, 0.0).scatter_reduce_(0, scatter_index, candidates, "amax")
    label_tiles = label_tiles.mul_(_mask(torch.lt, best_tiles, _FAR))

    def from_tiles(tiles_: torch.Tensor) -> torch.Tensor:
        image = tiles_.view(views, rows_t, cols_t, _TILE, _TILE).transpose(2, 3)
        return image.reshape(views, rows_t * _TILE, cols_t * _TILE)[:, :height, :width].contiguous()

    return from_tiles(best_tiles), from_tiles(label_tiles)


@fused(work=lambda xs, ys, p, max_depth: 64 * p.shape[1])
def _slab_test(
    xs: torch.Tensor, ys: torch.Tensor, p: torch.Tensor, max_depth: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """The slab test of :func:`_cast_boxes` for every pixel of every (box, tile) pair.

    Args:
        xs: (8, Q) ray x of the 8 columns of each pair's tile.
        ys: (8, 1, Q) ray y of its 8 rows.
        p: (16, Q) per pair: the components of box axis k at rows 3k..3k+2, its slab bounds (the axis's
            coordinate of the box centre minus and plus the half size) at rows 9 + k and 12 + k, and 6
            times its surface id at row 15.
        max_depth: () hits farther than this are no hits.

    Returns:
        (Q, 64) hit distance along the ray (z-depth; ``_FAR`` where the ray misses) and (Q, 64) label:
        6 surface + the face code ``2 k + (entering through the positive side)`` of the slab entered last.
    """
    # The pixels of a tile outer and the pairs inner: every per-pixel operand is then contiguous along
    # the pairs (a box's parameters vary along them too), so that each op runs vectorized when eager;
    # masks are float 0 / 1 from in-place comparisons (see _mask): NaN compares false, as in a bool test
    t_near = t_far = code = None
    rows = p.unbind(0)  # (one call, not 15 indexings)
    for k in range(3):
        across = torch.addcmul(rows[3 * k + 2], xs, rows[3 * k])  # 8 x Q
        inverse = torch.addcmul(across, ys, rows[3 * k + 1]).reciprocal_().view(_TILE * _TILE, -1)  # 64 x Q
        t1 = inverse * rows[9 + k]
        t2 = inverse.mul_(rows[12 + k])
        low, high = torch.minimum(t1, t2), torch.maximum(t1, t2)
        code_k = t1.gt_(t2)  # 1: entering through the positive side (the ray runs along -a_k)
        if t_near is None:
            t_near, t_far, code = low, high, code_k
        else:
            entry = torch.maximum(t_near, low)
            enters = low.gt_(t_near)  # slab k is entered last (the lower axis wins ties)
            code.addcmul_(enters, code_k.add_(2 * k).sub_(code))  # arithmetic select (see _select)
            t_near = entry
            torch.minimum(t_far, high, out=t_far)
    t_near = t_near.nan_to_num_(_FAR, _FAR, -_FAR)  # NaN: a ray in a slab's plane; infinite: parallel
    # a hit: NEAR < t_near < min(t_far, max_depth); a NaN t_far (a ray in a slab's plane) is no hit
    hit = t_far.clamp_(max=max_depth).gt_(t_near).mul_(_mask(torch.gt, t_near, _NEAR))
    t_hit = t_near.mul_(hit).add_(hit.neg_().add_(1.0), alpha=_FAR)  # _select without its bool mask
    # back to pairs outer for the reductions into tiles (a scatter along the inner dimension is slow)
    return t_hit.T.contiguous(), code.add_(rows[15]).T.contiguous()


_HORIZON = torch.tensor([0.78, 0.84, 0.9])
_SKY_COLOURS = torch.stack([_HORIZON, torch.tensor([0.35, 0.5, 0.75]) - _HORIZON], dim=1)  # 3 x 2
_S_AXIS = [2, 0, 0]  # texture coordinates on the face normal to local axis k: (s, t) = (S[k], T[k])
_T_AXIS = [1, 2, 1]


def _surface_constants(scene: Scene, focal: float) -> tuple[np.ndarray, ...]:
    """The view-independent parts of :func:`_surface_tables`, built once per scene and focal length:
    1 / texel as a divisor (n + 2,), texture offsets (n + 2, 2), half sizes (n + 2, 3) and the rows of the
    mip level offset, texture index and shade in the table's layout (3, 1, n + 2, 3, 2)."""
    key = ("surface_constants", focal)
    cached = scene._tables.get(key)
    if cached is not None:
        return cached
    n = len(scene.yaws)
    texel = scene.texel_size_table.double().numpy()
    offset = scene.texture_offset_table.double().numpy()
    half = np.zeros((n + 2, 3))  # the ground's plane is its local y = 0
    half[2:] = scene.halves
    constants = np.empty((3, 1, n + 2, 3, 2))
    constants[0] = (-np.log2(focal * texel))[:, None, None]
    constants[1] = scene.face_texture_table.double().numpy().reshape(n + 2, 3, 2)
    constants[2] = scene.face_shade_table.double().numpy().reshape(n + 2, 3, 2)
    cached = (texel, offset, half, constants)
    scene._tables[key] = cached
    return cached


def _surface_tables(scene: Scene, geometry: _Geometry, focal: float) -> torch.Tensor:
    """Per-view affine maps of the ray (x, y, 1) and per-face constants that the shading evaluates per pixel.

    For a hit at ``X = z (x, y, 1)`` and box axis k (unit ``a_k``, centre ``c``) the local coordinate is
    ``a_k . (X - c) = z (a_k . r) - a_k . c``: affine in (x, y) times z. The table (12 rows by view,
    surface and face code ``2 k + (side > 0)``, i.e. by view and label) holds the texture coordinates'
    maps (in texels, offset included), ``log2 |a_k . X|`` of the face's plane (the same for every point
    of the face: ``a_k . c +- h_k``), the mip level offset ``-log2(f * texel)``, the texture index and the
    shade.
    """
    R_wc, t_wc, axes_c, centers_c, _ = geometry
    views, n = axes_c.shape[:2]
    texel, offset, half, constants = _surface_constants(scene, focal)
    axes = np.zeros((views, n + 2, 3, 3))  # component i, axis k
    along = np.zeros((views, n + 2, 3))  # a_k . c
    axes[:, 1] = R_wc.transpose(0, 2, 1)  # ground: local coordinates are world ones (X_w = R_wc X + t_wc)
    along[:, 1] = -t_wc
    axes[:, 2:] = axes_c
    along[:, 2:] = np.einsum("vnik,vni->vnk", axes_c, centers_c)
    # rows by (row, view, surface, face axis k, side): the maps are the same for both sides of a face
    table = np.empty((12, views, n + 2, 3, 2), dtype=np.float32)
    divisor = texel[:, None, None]
    for rows, axis, column in ((slice(0, 3), _S_AXIS, 0), (slice(4, 7), _T_AXIS, 1)):
        table[rows] = (axes[..., axis] / divisor).transpose(2, 0, 1, 3)[..., None]
        table[rows.stop] = (offset[:, column, None] - along[..., axis] / texel[:, None])[..., None]
    plane = np.stack([along - half, along + half], axis=-1)  # a_k . X on the face, V x (n + 2) x 3 x 2
    table[8] = np.log2(np.maximum(np.abs(plane), 1e-30))
    table[9:] = constants
    return torch.from_numpy(table.reshape(12, -1))  # 12 x V (N + 2) 6


def _shade(
    scene: Scene,
    rays: torch.Tensor,
    depth: torch.Tensor,
    label: torch.Tensor,
    found: torch.Tensor,
    geometry: _Geometry,
    camera_matrix: torch.Tensor,
) -> torch.Tensor:
    """Texture and shading of the hits of every view, given their labels (6 surface + face) and where
    there is a hit (``found``, float 0 / 1): (V, 3, H, W)."""
    views, height, width = depth.shape
    n = geometry[2].shape[1]
    focal = float(camera_matrix[0, 0] + camera_matrix[1, 1]) / 2
    facet_table = _surface_tables(scene, geometry, focal)
    pixels = height * width
    rows_per_view = torch.arange(0.0, views * (n + 2) * 6, (n + 2) * 6).unsqueeze(-1)  # V x 1
    index = label.view(views, pixels).add(rows_per_view).view(-1).long()
    # (the gather runs eagerly: compiled, a gather of 12 values per pixel runs several times slower)
    grid, frac, shade = _surface_points(
        torch.index_select(facet_table, 1, index).view(12, views, pixels),
        depth.view(views, pixels),
        rays.view(3, 1, pixels),
        *scene.textures._grid_constants(),
    )
    # the world's down axis in the camera frame, per view (the sky's colour follows the ray's elevation)
    down = torch.from_numpy(-geometry[0][:, 1, :].astype(np.float32))  # V x 3
    texels = scene.textures.lookup(grid)
    # (found is float 0 / 1; all() on floats is several times slower than amin)
    sky = float(found.amin()) == 0.0
    colour = _colour(texels, frac, shade, found.view(views, pixels), rays.view(3, pixels), down, sky)
    return colour.view(views, 3, height, width)


@fused(work=lambda facets, z, *_: z.numel())
def _surface_points(
    facets: torch.Tensor,
    z: torch.Tensor,
    rays: torch.Tensor,
    size: int,
    levels: int,
    to_x: float,
    to_y: float,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Texture lookup coordinates and shade of every pixel of every view.

    Args:
        facets: (12, V, P) the column of :func:`_surface_tables` of every pixel (by its view and label).
        z: (V, P) depth (0 where nothing is hit).
        rays: (3, 1, P) :func:`ray_grid`: x, y, 1 / |r| (the same for every view).
        size, levels, to_x, to_y: the texture bank's constants (``TextureBank._grid_constants``).

    Returns:
        The (V, P, 2) ``grid_sample`` grid and (V, P) level fraction of :func:`_atlas_grid` and the
        (V, P) shade.
    """
    x, y, inverse_norm = rays.unbind(0)

    def affine(k: int) -> torch.Tensor:  # z (facets[k] x + facets[k+1] y + facets[k+2]) + facets[k+3]
        inner = torch.addcmul(torch.addcmul(facets[k + 2], facets[k], x), facets[k + 1], y)
        return torch.addcmul(facets[k + 3], z, inner)

    u, v = affine(0), affine(4)
    # pixel footprint on the surface, in texels: depth / (f texel sqrt|cos|), between the isotropic
    # footprint (which blurs grazing surfaces) and the long axis of the anisotropic one; on a face's plane
    # a_k . X is a constant, so |cos| = |a_k . r| / |r| = |a_k . X| / (z |r|), evaluated as logarithms
    log_z = torch.log2(z.clamp(min=1e-6))
    log_cos = torch.add(facets[8], torch.log2(inverse_norm)).sub_(log_z).clamp_(min=math.log2(0.05))
    level = log_z.add_(facets[9]).sub_(log_cos, alpha=0.5)
    return (*_atlas_grid(facets[10], u, v, level, size, levels, to_x, to_y), facets[11])


@fused(work=lambda texels, frac, *_: frac.numel())
def _colour(
    texels: torch.Tensor,
    frac: torch.Tensor,
    shade: torch.Tensor,
    found: torch.Tensor,
    rays: torch.Tensor,
    down: torch.Tensor,
    sky: bool,
) -> torch.Tensor:
    """Final colour (V, 3, P): the trilinear blend of the (V, 6, P) ``texels`` of two mip levels times the
    shade where a surface is hit (``found`` float 0 / 1), the sky elsewhere (horizon to zenith with the
    ray's elevation: a colour at infinity, consistent between frames), clamped to [0, 1]. ``sky``: whether
    any pixel misses (else the sky is skipped; compiled, one graph per value)."""
    colour = torch.lerp(texels[:, :3], texels[:, 3:], frac.unsqueeze(1))
    if not sky:
        return colour.mul_(shade.unsqueeze(1)).clamp_(0.0, 1.0)
    colour = colour.mul_((shade * found).unsqueeze(1))
    # blend = clamp(-(up . r) / |r|, 0, 1), the world's down axis in the camera frame given
    x, y, inverse_norm = rays.unbind(0)
    blend = (x * down[:, :1]).add_(y * down[:, 1:2]).add_(down[:, 2:]).mul_(inverse_norm).clamp_(0.0, 1.0)
    sky = torch.addcmul(_SKY_COLOURS[:, 0, None], _SKY_COLOURS[:, 1, None], blend.unsqueeze(1))  # V x 3 x P
    return colour.addcmul_(sky, found.neg().add_(1.0).unsqueeze(1)).clamp_(0.0, 1.0)
