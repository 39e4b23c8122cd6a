"""Exact ray casting of box scenes: the nearest hit of every pixel's ray, its z-depth and what it hits.

Given a :class:`~movo.data.synthetic.scene.Scene` (a ground plane and yaw-oriented boxes, one of which may be
a room seen from inside), camera poses ``T_w_c`` and the rays of the pixel centres (:func:`ray_grid`),
:func:`cast_rays` keeps the nearest hit per pixel: an analytic plane hit for the ground, the exit through the
far side for a room, and a slab test per box. It also records the face each ray enters through (the slab it
enters last), as a label (:func:`encode_label`), so that shading can look up per-face maps.

Speed: each box is tested only on the 8x8 pixel tiles its exact screen rectangle touches (the rectangle
bounds its corners in front of the near plane and its edges' crossings of that plane), all (box, tile)
pairs of all views in one batch of tensor ops, so the cost scales with the image area the boxes cover, not
with image area times box count. The elementwise chains (slab test, ground and room hits) are
:func:`movo._compile.fused` kernels.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
import torch
import torch.nn.functional as F

from movo._compile import fused
from movo.data.synthetic._masks import float_mask, select
from movo.data.synthetic.scene import Scene
from movo.geometry import normalized_grid

__all__ = ["FAR", "NEAR", "ViewGeometry", "cast_rays", "decode_label", "encode_label", "ray_grid"]

NEAR = 0.05  # metres; hits closer than this are ignored (the camera is never that close to a surface)
FAR = 1e30  # "no hit" distance: finite, so that masks can be applied by arithmetic
_TILE = 8  # pixels per tile side of the batched box test
# the corners of a box as signs of its half sizes, indexed by bits (x, y, z)
_CORNER_SIGNS = np.array([[(a >> b & 1) * 2 - 1 for b in range(3)] for a in range(8)], dtype=np.float64)


def encode_label(surface, face=0):
    """The label of a pixel: ``6 surface + face`` as a float (exact integers).

    ``surface`` is 0 for nothing, 1 for the ground, 2 + i for box i of the scene; ``face`` is the code
    ``2 k + (local coordinate k > 0)`` of the face normal to the surface's local axis k (the ground is the
    top of its y axis, code 3). One float carries both through the renderer's reductions (a float
    ``scatter_reduce`` runs several times faster than an int64 one on CPU), and the shading tables are
    laid out in label order. Works on numbers, arrays and tensors alike.

    Example:
        >>> encode_label(1, 3)
        9.0
    """
    return surface * 6.0 + face


def decode_label(label: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Surface id and face code of float labels (:func:`encode_label`), both as floats.

    Example:
        >>> surface, face = decode_label(torch.tensor([0.0, 9.0, 17.0]))
        >>> surface.tolist(), face.tolist()
        ([0.0, 1.0, 2.0], [0.0, 3.0, 5.0])
    """
    # floor(label / 6) for the integer label = 6 s + c, c < 6: (label + 0.5) / 6 sits at least 1/12 away
    # from an integer, far more than the rounding of the product (floor division with a rounding mode is
    # slow)
    surface = label.mul(1.0 / 6.0).add_(1.0 / 12.0).floor_()
    return surface, label - surface * 6.0


class ViewGeometry(NamedTuple):
    """The scene in the frame of every view: what :func:`cast_rays` computed and shading reuses.

    Attributes:
        R_wc: (V, 3, 3) float64 camera-to-world rotations.
        t_wc: (V, 3) float64 camera positions.
        axes_c: (V, N, 3, 3) float64 box axes in each camera frame (component, axis).
        centers_c: (V, N, 3) float64 box centres in each camera frame.
        halves: (N, 3) float64 box half sizes.
    """

    R_wc: np.ndarray
    t_wc: np.ndarray
    axes_c: np.ndarray
    centers_c: np.ndarray
    halves: np.ndarray


class BoxSlabs(NamedTuple):
    """The slabs of the boxes of the (box, tile) pairs of :func:`_slab_test`, one column per pair.

    Attributes:
        axes: (3, 3, Q) component i of box axis k at ``[k, i]`` (camera frame).
        lower: (3, Q) slab k's lower bound: the axis's coordinate of the box centre minus the half size.
        upper: (3, Q) its upper bound (plus the half size).
        label: (Q,) :func:`encode_label` of the box's surface (face 0).
    """

    axes: torch.Tensor
    lower: torch.Tensor
    upper: torch.Tensor
    label: torch.Tensor


def ray_grid(height: int, width: int, camera_matrix: torch.Tensor) -> torch.Tensor:
    """Normalized camera coordinates of every pixel centre.

    Args:
        height: image height H.
        width: image width W.
        camera_matrix: (3, 3) pixel camera matrix K (zero skew).

    Returns:
        (3, H, W) float32: x = (u - cx) / fx, y = (v - cy) / fy (the ray of a pixel is (x, y, 1)) and
        1 / sqrt(x^2 + y^2 + 1), computed in float64.

    **Convention:** pixel centres at integer coordinates (:func:`movo.geometry.normalized_grid`).

    Example:
        >>> K = torch.tensor([[10.0, 0, 1.5], [0, 10.0, 0.5], [0, 0, 1]])
        >>> ray_grid(2, 4, K)[0, 0]
        tensor([-0.1500, -0.0500,  0.0500,  0.1500])
    """
    x, y = normalized_grid(height, width, camera_matrix.double()[None])[0].unbind(-1)  # H x W each
    return torch.stack([x, y, (x.square() + y.square() + 1).rsqrt()]).float().contiguous()


def cast_rays(
    scene: Scene,
    T_w_c: np.ndarray,
    camera_matrix: torch.Tensor,
    rays: torch.Tensor,
    times: Sequence[float],
) -> tuple[torch.Tensor, torch.Tensor, ViewGeometry]:
    """The nearest hit of every pixel of every view.

    Args:
        scene: the scene.
        T_w_c: (V, 4, 4) float64 camera-to-world poses.
        camera_matrix: (3, 3) K shared by the views.
        rays: (3, H, W) :func:`ray_grid` of the image size and K.
        times: V times in seconds (they place the moving boxes).

    Returns:
        (V, H, W) distance of the nearest hit along the ray, i.e. its z-depth (the ray's z being 1;
        :data:`FAR` where nothing is hit within ``scene.max_depth``), (V, H, W) :func:`encode_label` of
        the hit (0 where none), and the views' :class:`ViewGeometry`.
    """
    views = T_w_c.shape[0]
    height, width = rays.shape[-2:]
    K = camera_matrix.double().numpy()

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
        + (axes_c[near_view, near_box, None] @ (_CORNER_SIGNS * halves[near_box, None])[..., None])[..., 0]
    )  # boxes near some view x 8 x 3
    rects = np.zeros((views, n, 4), dtype=np.int64)
    rects[near_view, near_box] = _screen_rectangles(corners_c, K, height, width)
    culled = np.zeros((views, n), dtype=bool)
    culled[near_view, near_box] = corners_c[..., 2].min(axis=1) > scene.max_depth
    shown = (rects[..., 1] > rects[..., 0]) & (rects[..., 3] > rects[..., 2]) & ~culled
    geometry = ViewGeometry(R_wc, t_wc, axes_c, centers_c, halves)
    pairs = [(np.flatnonzero(shown[v]), rects[v], axes_c[v], centers_c[v], halves) for v in range(views)]
    # best: the nearest hit's distance along the ray; label: what each pixel sees (encode_label); the
    # face comes from the ray caster, which knows through which slab a ray enters
    best = torch.full((views, height, width), FAR)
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
            torch.tensor(encode_label(i + 2)),
            max_depth,
        )
    if any(len(p[0]) for p in pairs):
        best, label = _cast_boxes(rays, best, label, pairs, max_depth)
    return best, label, geometry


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
    z0 = p0[..., 2] - NEAR
    z1 = p1[..., 2] - NEAR
    crossing = (z0 * z1) < 0
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(crossing, z0 / (z0 - z1), np.nan)
    cross_points = p0 + s[..., None] * (p1 - p0)  # NaN where the edge does not cross
    front = corners_c[..., 2] > NEAR
    front_points = np.where(front[..., None], corners_c, np.nan)
    points = np.concatenate([front_points, cross_points], axis=1)  # N x 20 x 3
    z = np.maximum(points[..., 2], NEAR)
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


@fused(work=lambda rays, plane, max_depth: plane.shape[0] * rays[0].numel())
def _ground_hit(
    rays: torch.Tensor, plane: torch.Tensor, max_depth: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Hits of the ground plane: (V, H, W) z-depth (``FAR`` where missed) and label
    (``encode_label(1, 3)`` where hit, else 0), given the (2, H, W) ray x and y and per view the plane
    ``n . X = d`` as (V, 4) (n, d)."""
    x, y = rays.unbind(0)
    n = plane.view(-1, 4, 1, 1)
    t_hit = (x * n[:, 0]).add_(y * n[:, 1]).add_(n[:, 2]).reciprocal_().mul_(n[:, 3])
    t_hit = t_hit.nan_to_num_(FAR, FAR, -FAR)  # no hit where the ray is parallel to the ground
    hit = float_mask(torch.gt, t_hit, NEAR).mul_(float_mask(torch.lt, t_hit, max_depth))
    return select(hit, t_hit, FAR), hit.mul_(encode_label(1, 3))


@fused(work=lambda rays, slabs, best, *_: best.numel())
def _room_exit(
    rays: torch.Tensor,
    slabs: torch.Tensor,
    best: torch.Tensor,
    label: torch.Tensor,
    surface_label: torch.Tensor,
    max_depth: torch.Tensor,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Where a room seen from inside is nearer than ``best`` (V, H, W): its depth and label, given the
    (2, H, W) ray x, y, per view the room's (V, 3, 5) slabs (axis a_k, lower and upper bound) and the
    room's ``surface_label`` (its :func:`encode_label`, a 0-d tensor).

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
    t_far = t_far.nan_to_num_(FAR, FAR, -FAR)
    nearer = (t_far < best) & (t_far > NEAR) & (t_far < max_depth)
    return torch.where(nearer, t_far, best), torch.where(nearer, code.add_(surface_label), label)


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
    tile; ``best`` (V, H, W) and ``label`` (V, H, W, :func:`encode_label`) come in holding the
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
        # per box, in the rows of BoxSlabs (one array, one copy to a tensor): axis k's components at
        # 3k..3k+2, its slab bounds at 9 + k and 12 + k, its surface's label at 15
        box_params = np.concatenate(
            [
                axes_c[drawn].transpose(0, 2, 1).reshape(-1, 9),
                along - halves[drawn],
                along + halves[drawn],
                encode_label(drawn[:, None] + 2.0),
            ],
            axis=1,
        )
        params.append(box_params[box])
    tile_index = torch.from_numpy(np.concatenate(tiles))
    p = torch.from_numpy(np.ascontiguousarray(np.concatenate(params).T, dtype=np.float32))  # 16 x Q
    slabs = BoxSlabs(axes=p[:9].view(3, 3, -1), lower=p[9:12], upper=p[12:15], label=p[15])
    # A ray grid's x depends on the column only and y on the row only: per pair, the 8 x values of its
    # tile's columns and the 8 y values of its rows (no gather of 64 of each).
    x_cols = F.pad(rays[0, 0], (0, pad[1])).view(cols_t, _TILE).T
    y_rows = F.pad(rays[1, :, 0], (0, pad[3])).view(rows_t, _TILE).T
    xs = torch.index_select(x_cols, 1, torch.from_numpy(np.concatenate(tile_cols)))  # 8 (column) x Q
    ys = torch.index_select(y_rows, 1, torch.from_numpy(np.concatenate(tile_rows))).unsqueeze(1)  # 8 x 1 x Q
    t_hit, labels = _slab_test(xs, ys, slabs, max_depth)  # Q x 64 each
    scatter_index = tile_index.unsqueeze(-1).expand_as(t_hit)
    best_tiles = to_tiles(best, FAR).scatter_reduce_(0, scatter_index, t_hit, "amin")
    # a pair wins its pixel where its hit is the nearest one (pixels no one hits are reset below);
    # labels as floats (exact below 2**24): on CPU a float scatter_reduce runs several times faster than
    # int64; the face code is below 6, so the largest label of a pixel's winners is that of its largest id
    # (eager: compiled, this gather and product run no faster)
    candidates = torch.index_select(best_tiles, 0, tile_index).eq_(t_hit).mul_(labels)
    label_tiles = to_tiles(label, 0.0).scatter_reduce_(0, scatter_index, candidates, "amax")
    label_tiles = label_tiles.mul_(float_mask(torch.lt, best_tiles, FAR))

    def from_tiles(tiles_: torch.Tensor) -> torch.Tensor:
        image = tiles_.view(views, rows_t, cols_t, _TILE, _TILE).transpose(2, 3)
        return image.reshape(views, rows_t * _TILE, cols_t * _TILE)[:, :height, :width].contiguous()

    return from_tiles(best_tiles), from_tiles(label_tiles)


@fused(work=lambda xs, ys, slabs, max_depth: 64 * slabs.label.shape[0])
def _slab_test(
    xs: torch.Tensor, ys: torch.Tensor, slabs: BoxSlabs, max_depth: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """The slab test of :func:`_cast_boxes` for every pixel of every (box, tile) pair.

    Args:
        xs: (8, Q) ray x of the 8 columns of each pair's tile.
        ys: (8, 1, Q) ray y of its 8 rows.
        slabs: the :class:`BoxSlabs` of each pair's box.
        max_depth: () hits farther than this are no hits.

    Returns:
        (Q, 64) hit distance along the ray (z-depth; ``FAR`` where the ray misses) and (Q, 64) label:
        :func:`encode_label` of the box and the face code ``2 k + (entering through the positive side)``
        of the slab entered last.
    """
    # The pixels of a tile outer and the pairs inner: every per-pixel operand is then contiguous along
    # the pairs (a box's parameters vary along them too), so that each op runs vectorized when eager;
    # masks are float 0 / 1 from in-place comparisons (see _mask): NaN compares false, as in a bool test
    t_near = t_far = code = None
    for k in range(3):
        a_x, a_y, a_z = slabs.axes[k]  # Q each
        across = torch.addcmul(a_z, xs, a_x)  # 8 x Q
        inverse = torch.addcmul(across, ys, a_y).reciprocal_().view(_TILE * _TILE, -1)  # 64 x Q
        t1 = inverse * slabs.lower[k]
        t2 = inverse.mul_(slabs.upper[k])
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
    t_near = t_near.nan_to_num_(FAR, FAR, -FAR)  # NaN: a ray in a slab's plane; infinite: parallel
    # a hit: NEAR < t_near < min(t_far, max_depth); a NaN t_far (a ray in a slab's plane) is no hit
    hit = t_far.clamp_(max=max_depth).gt_(t_near).mul_(float_mask(torch.gt, t_near, NEAR))
    t_hit = t_near.mul_(hit).add_(hit.neg_().add_(1.0), alpha=FAR)  # _select without its bool mask
    # back to pairs outer for the reductions into tiles (a scatter along the inner dimension is slow)
    return t_hit.T.contiguous(), code.add_(slabs.label).T.contiguous()
