"""Shading of ray hits: texture coordinates, mip level and colour of every pixel of the synthetic renderer.

Given the hits of :func:`movo.data.synthetic.raycast.cast_rays` (z-depth and label per pixel), :func:`shade`
evaluates per-face affine maps of the ray (texture coordinates, the face's plane for the mip level),
gathered by view and label in one lookup, samples the scene's
:class:`~movo.data.synthetic.textures.TextureBank` trilinearly with one ``grid_sample`` and blends in the sky
where nothing is hit. The texture is attached to the surface, so it moves rigidly with it; the mip level
follows the pixel footprint on the surface, which keeps far surfaces free of aliasing (aliased texture would
make frame t and frame t+1 disagree). The per-pixel chains (texture coordinates, colour) are
:func:`movo._compile.fused` kernels.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import torch

from movo._compile import fused
from movo.data.synthetic.raycast import ViewGeometry
from movo.data.synthetic.scene import Scene
from movo.data.synthetic.textures import atlas_grid

__all__ = ["shade"]

_HORIZON = torch.tensor([0.78, 0.84, 0.9])
_SKY_COLOURS = torch.stack([_HORIZON, torch.tensor([0.35, 0.5, 0.75]) - _HORIZON], dim=1)  # 3 x 2
_S_AXIS = [2, 0, 0]  # texture coordinates on the face normal to local axis k: (s, t) = (S[k], T[k])
_T_AXIS = [1, 2, 1]
_ROWS = 12  # rows of the surface table: the fields of _Facets


class _Facets(NamedTuple):
    """The surface table's column of every pixel (views of one gathered (12, V, P) tensor).

    Attributes:
        u_map: (4, V, P) texture column ``u = z (m0 x + m1 y + m2) + m3`` of the hit at ``z (x, y, 1)``.
        v_map: (4, V, P) texture row, likewise.
        log_plane: (V, P) ``log2 |a_k . X|`` of the face's plane.
        level_offset: (V, P) mip level offset ``-log2(f * texel)``.
        texture: (V, P) texture index.
        shade: (V, P) the face's shade.
    """

    u_map: torch.Tensor
    v_map: torch.Tensor
    log_plane: torch.Tensor
    level_offset: torch.Tensor
    texture: torch.Tensor
    shade: torch.Tensor

    @classmethod
    def of(cls, rows: torch.Tensor) -> _Facets:
        """The fields of a (12, V, P) gather of the table's columns (in the table's row order)."""
        return cls(rows[0:4], rows[4:8], rows[8], rows[9], rows[10], rows[11])


def _surface_constants(scene: Scene, focal: float) -> tuple[np.ndarray, ...]:
    """The view-independent parts of :func:`_surface_tables`, built once per scene and focal length:
    1 / texel as a divisor (n + 2,), texture offsets (n + 2, 2), half sizes (n + 2, 3) and the rows of the
    mip level offset, texture index and shade in the table's layout (3, 1, n + 2, 3, 2)."""
    key = ("surface_constants", focal)
    cached = scene._render_cache.get(key)
    if cached is not None:
        return cached
    n = len(scene.yaws)
    tables = scene.surface_tables
    texel = tables.texel.double().numpy()
    offset = tables.offset.double().numpy()
    half = np.zeros((n + 2, 3))  # the ground's plane is its local y = 0
    half[2:] = scene.halves
    constants = np.empty((3, 1, n + 2, 3, 2))
    constants[0] = (-np.log2(focal * texel))[:, None, None]
    constants[1] = tables.texture.double().numpy().reshape(n + 2, 3, 2)
    constants[2] = tables.shade.double().numpy().reshape(n + 2, 3, 2)
    cached = (texel, offset, half, constants)
    scene._render_cache[key] = cached
    return cached


def _surface_tables(scene: Scene, geometry: ViewGeometry, focal: float) -> torch.Tensor:
    """Per-view affine maps of the ray (x, y, 1) and per-face constants that the shading evaluates per pixel.

    For a hit at ``X = z (x, y, 1)`` and box axis k (unit ``a_k``, centre ``c``) the local coordinate is
    ``a_k . (X - c) = z (a_k . r) - a_k . c``: affine in (x, y) times z. The table has the 12 rows of
    :class:`_Facets` and one column per view, surface and face code ``2 k + (side > 0)``: its columns of
    one view are in the order of :func:`~movo.data.synthetic.raycast.encode_label`, so the column of a pixel
    is its label plus the view's offset. It holds the texture coordinates' maps (in texels, offset included),
    ``log2 |a_k . X|`` of the face's plane (the same for every point of the face: ``a_k . c +- h_k``), the mip
    level offset ``-log2(f * texel)``, the texture index and the shade.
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
    table = np.empty((_ROWS, views, n + 2, 3, 2), dtype=np.float32)
    divisor = texel[:, None, None]
    for rows, axis, column in ((slice(0, 3), _S_AXIS, 0), (slice(4, 7), _T_AXIS, 1)):
        table[rows] = (axes[..., axis] / divisor).transpose(2, 0, 1, 3)[..., None]
        table[rows.stop] = (offset[:, column, None] - along[..., axis] / texel[:, None])[..., None]
    plane = np.stack([along - half, along + half], axis=-1)  # a_k . X on the face, V x (n + 2) x 3 x 2
    table[8] = np.log2(np.maximum(np.abs(plane), 1e-30))
    table[9:] = constants
    return torch.from_numpy(table.reshape(_ROWS, -1))  # 12 x V (N + 2) 6


def shade(
    scene: Scene,
    rays: torch.Tensor,
    depth: torch.Tensor,
    label: torch.Tensor,
    found: torch.Tensor,
    geometry: ViewGeometry,
    camera_matrix: torch.Tensor,
) -> torch.Tensor:
    """Colour of every pixel of every view.

    Args:
        scene: the scene (its textures and per-surface tables).
        rays: (3, H, W) :func:`~movo.data.synthetic.raycast.ray_grid`.
        depth: (V, H, W) z-depth of the hits (0 where nothing is hit).
        label: (V, H, W) :func:`~movo.data.synthetic.raycast.encode_label` of the hits.
        found: (V, H, W) float 0 / 1: where there is a hit.
        geometry: the views' :class:`~movo.data.synthetic.raycast.ViewGeometry`.
        camera_matrix: (3, 3) K (its mean focal length sets the mip levels).

    Returns:
        (V, 3, H, W) RGB in [0, 1]: the texture times the face's shade where a surface is hit, the sky
        elsewhere.
    """
    views, height, width = depth.shape
    n = geometry.axes_c.shape[1]
    focal = float(camera_matrix[0, 0] + camera_matrix[1, 1]) / 2
    facet_table = _surface_tables(scene, geometry, focal)
    pixels = height * width
    rows_per_view = torch.arange(0.0, views * (n + 2) * 6, (n + 2) * 6).unsqueeze(-1)  # V x 1
    index = label.view(views, pixels).add(rows_per_view).view(-1).long()
    # (the gather runs eagerly: compiled, a gather of 12 values per pixel runs several times slower)
    grid, frac, face_shade = _surface_points(
        _Facets.of(torch.index_select(facet_table, 1, index).view(_ROWS, views, pixels)),
        depth.view(views, pixels),
        rays.view(3, 1, pixels),
        *scene.textures.grid_constants(),
    )
    # the world's down axis in the camera frame, per view (the sky's colour follows the ray's elevation)
    down = torch.from_numpy(-geometry.R_wc[:, 1, :].astype(np.float32))  # V x 3
    texels = scene.textures.lookup(grid)
    # (found is float 0 / 1; all() on floats is several times slower than amin)
    sky = float(found.amin()) == 0.0
    colour = _colour(texels, frac, face_shade, found.view(views, pixels), rays.view(3, pixels), down, sky)
    return colour.view(views, 3, height, width)


@fused(work=lambda facets, z, *_: z.numel())
def _surface_points(
    facets: _Facets,
    z: torch.Tensor,
    rays: torch.Tensor,
    size: int,
    levels: int,
    to_x: float,
    to_y: float,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Texture lookup coordinates and shade of every pixel of every view.

    Args:
        facets: the column of :func:`_surface_tables` of every pixel (by its view and label).
        z: (V, P) depth (0 where nothing is hit).
        rays: (3, 1, P) :func:`ray_grid`: x, y, 1 / |r| (the same for every view).
        size, levels, to_x, to_y: the texture bank's
            :meth:`~movo.data.synthetic.textures.TextureBank.grid_constants`.

    Returns:
        The (V, P, 2) ``grid_sample`` grid and (V, P) level fraction of :func:`atlas_grid` and the
        (V, P) shade.
    """
    x, y, inverse_norm = rays.unbind(0)

    def affine(m: torch.Tensor) -> torch.Tensor:  # z (m[0] x + m[1] y + m[2]) + m[3]
        inner = torch.addcmul(torch.addcmul(m[2], m[0], x), m[1], y)
        return torch.addcmul(m[3], z, inner)

    u, v = affine(facets.u_map), affine(facets.v_map)
    # pixel footprint on the surface, in texels: depth / (f texel sqrt|cos|), between the isotropic
    # footprint (which blurs grazing surfaces) and the long axis of the anisotropic one; on a face's plane
    # a_k . X is a constant, so |cos| = |a_k . r| / |r| = |a_k . X| / (z |r|), evaluated as logarithms
    log_z = torch.log2(z.clamp(min=1e-6))
    log_cos = torch.add(facets.log_plane, torch.log2(inverse_norm)).sub_(log_z).clamp_(min=math.log2(0.05))
    level = log_z.add_(facets.level_offset).sub_(log_cos, alpha=0.5)
    return (*atlas_grid(facets.texture, u, v, level, size, levels, to_x, to_y), facets.shade)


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
