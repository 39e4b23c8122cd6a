"""The renderer of the synthetic generator: image, depth and surface ids of box scenes from camera poses.

This module owns the pixels' version (:data:`RENDER_VERSION`) and the entry points: given a
:class:`~movo.data.synthetic.scene.Scene` (a ground plane and yaw-oriented boxes, one of which may be a room
seen from inside), camera poses ``T_w_c`` and a camera matrix, :func:`render_views` casts one ray per pixel
centre and keeps the nearest hit (:mod:`movo.data.synthetic.raycast`), then shades it with a periodic
procedural texture attached to the surface (:mod:`movo.data.synthetic.shading`, textures from
:mod:`movo.data.synthetic.textures`), so that the texture moves rigidly with the surface. Depth is the exact
z-depth of the hit. Nothing here knows about trajectories, datasets or files. The elementwise chains run as
:func:`movo._compile.fused` kernels: compiled by ``torch.compile`` at 90x160 and up, eager otherwise.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from movo.data.synthetic._masks import float_mask
from movo.data.synthetic.raycast import cast_rays, decode_label, ray_grid
from movo.data.synthetic.scene import Scene
from movo.data.synthetic.shading import shade
from movo.data.synthetic.textures import TextureBank

__all__ = ["RENDER_VERSION", "TextureBank", "RenderedFrame", "render_frame", "render_views", "ray_grid"]

#: Version of the rendered pixels. Any change of the renderer that changes a rendered value (RGB, depth,
#: flow, valid) bumps it; experiment tables record it with their data, so that numbers measured on
#: differently rendered data are never mixed. Version 1: the renderer of 2026-12-15 (mip-mapped atlas
#: with 6 channels, fused kernels).
RENDER_VERSION = 1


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
        >>> from movo.data.synthetic.scene import indoor_scene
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
    if tuple(rays.shape) != (3, height, width):
        raise ValueError(
            f"rays must be the (3, H, W) ray_grid of image_size {image_size}, got {tuple(rays.shape)}"
        )
    T_w_c = np.asarray(T_w_c, dtype=np.float64)
    if T_w_c.ndim != 3 or T_w_c.shape[1:] != (4, 4):
        raise ValueError(f"T_w_c must be (V, 4, 4), got {T_w_c.shape}")
    views = T_w_c.shape[0]
    times = [0.0] * views if times is None else list(times)
    if len(times) != views:
        raise ValueError(f"times has {len(times)} entries for {views} poses")
    best, label, geometry = cast_rays(scene, T_w_c, camera_matrix, rays, times)
    surface, _ = decode_label(label)
    found = float_mask(torch.gt, surface, 0.0)
    depth = best * found
    surface = surface.long()
    images = shade(scene, rays, depth, label, found, geometry, camera_matrix)
    return [
        RenderedFrame(image=images[v], depth=depth[v].unsqueeze(0), surface=surface[v]) for v in range(views)
    ]
