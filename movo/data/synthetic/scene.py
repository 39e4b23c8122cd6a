"""Procedural scene layouts of the synthetic generator: a room with furniture, a street with buildings.

A :class:`Scene` is a ground plane (world ``y = 0``, optional) and a list of boxes, each a centre, a yaw
about the vertical axis and half sizes, with a texture per face. The world frame is gravity aligned with
**y down** (like a level KITTI camera), so heights above the ground are negative ``y``. Some boxes may move
independently (``moving``): their pose at a time is closed-form (:meth:`Scene.box_states`), so any frame
can be rendered without rendering the ones before it. This module owns layouts only; rendering is
:mod:`movo.data.synthetic.render`, camera paths are :mod:`movo.data.synthetic.trajectories`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import NamedTuple

import numpy as np
import torch

from movo.data.synthetic.textures import TextureBank

__all__ = ["Centerline", "Scene", "SurfaceTables", "indoor_scene", "outdoor_scene", "make_centerline"]

_LIGHT = np.array([0.35, -1.0, 0.25]) / np.linalg.norm([0.35, -1.0, 0.25])  # towards the light, y down


@dataclass
class Centerline:
    """A road centreline sampled every ``step`` metres of arc length.

    Attributes:
        step: arc-length spacing in metres.
        x: (M,) world x of the samples.
        z: (M,) world z of the samples.
        heading: (M,) yaw of the tangent: the direction is (sin heading, 0, cos heading).
    """

    step: float
    x: np.ndarray
    z: np.ndarray
    heading: np.ndarray

    @property
    def length(self) -> float:
        return self.step * (len(self.x) - 1)

    def at(self, s: np.ndarray | float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Linear interpolation of (x, z, heading) at arc length ``s`` (clamped to the ends)."""
        grid = np.arange(len(self.x)) * self.step
        s = np.clip(np.asarray(s, dtype=np.float64), 0.0, self.length)
        return np.interp(s, grid, self.x), np.interp(s, grid, self.z), np.interp(s, grid, self.heading)

    def frame(self, s: np.ndarray | float, lateral: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        """World (x, z) of the point ``lateral`` metres right of the centreline at ``s``, and the heading."""
        x, z, heading = self.at(s)
        return np.stack([x + lateral * np.cos(heading), z - lateral * np.sin(heading)], -1), heading


def make_centerline(rng: np.random.Generator, length: float, step: float = 0.5) -> Centerline:
    """A road of straights and curves (radius 40-250 m) with smooth transitions, starting at the origin."""
    n = int(np.ceil(length / step)) + 1
    curvature = np.zeros(n)
    i = 0
    while i < n:
        span = int(rng.uniform(40.0, 160.0) / step)
        if rng.random() < 0.5:
            curvature[i : i + span] = rng.choice([-1.0, 1.0]) / rng.uniform(40.0, 250.0)
        i += span
    width = int(20.0 / step)  # 20 m transitions (clothoid-like after smoothing)
    kernel = np.ones(width) / width
    curvature = np.convolve(np.pad(curvature, (width, width), mode="edge"), kernel, mode="same")[width:-width]
    heading = np.concatenate([[0.0], np.cumsum((curvature[1:] + curvature[:-1]) * 0.5 * step)])
    x = np.concatenate([[0.0], np.cumsum(np.sin((heading[1:] + heading[:-1]) / 2) * step)])
    z = np.concatenate([[0.0], np.cumsum(np.cos((heading[1:] + heading[:-1]) / 2) * step)])
    return Centerline(step=step, x=x, z=z, heading=heading)


class SurfaceTables(NamedTuple):
    """Per-surface tables of a scene for the renderer, indexed by surface id (0 nothing, 1 ground, 2 + i
    box i) and, where there are 6 columns, by face code ``2 * axis + (local coordinate > 0)``.

    Attributes:
        texture: (N + 2, 6) int64 texture of every face.
        shade: (N + 2, 6) float32 Lambertian shade of every face (the light is fixed in the world).
        texel: (N + 2,) float32 metres per level-0 texel.
        offset: (N + 2, 2) float32 texel offsets of the texture coordinates.
    """

    texture: torch.Tensor
    shade: torch.Tensor
    texel: torch.Tensor
    offset: torch.Tensor


@dataclass
class Scene:
    """Boxes and ground of one sequence, with per-face texture tables for the renderer.

    Attributes:
        centers: (N, 3) float64 box centres (world, at time 0 for moving boxes).
        yaws: (N,) float64 rotation of each box about the world y axis.
        halves: (N, 3) float64 half sizes along the box axes (x, y, z).
        inside: (N,) bool: the camera is inside this box (a room); it is seen through its far faces.
        ground: whether the plane ``y = 0`` is part of the scene.
        max_depth: hits beyond this z-depth are discarded (the horizon of outdoor scenes).
        textures: the texture bank.
        face_texture: (N, 6) int64 texture per face; face code = 2 * axis + (local coordinate > 0).
        ground_texture: texture index of the ground.
        texel_size: (N,) metres per level-0 texel for each box; ``ground_texel_size`` for the ground.
        texture_offset: (N, 2) texel offsets, so that boxes sharing a texture do not look identical.
        moving: (N,) bool, boxes that move independently of the static scene.
        motion: (N, 4) float64 motion parameters of moving boxes, see :meth:`box_states`.
        centerline: the road of outdoor scenes (moving cars follow it), else None.
        free_area: (x0, x1, z0, z1) of the floor region the indoor camera may use, else None.
    """

    centers: np.ndarray
    yaws: np.ndarray
    halves: np.ndarray
    inside: np.ndarray
    ground: bool
    max_depth: float
    textures: TextureBank
    face_texture: np.ndarray
    ground_texture: int
    texel_size: np.ndarray
    ground_texel_size: float
    texture_offset: np.ndarray
    moving: np.ndarray
    motion: np.ndarray
    centerline: Centerline | None = None
    free_area: tuple[float, float, float, float] | None = None
    _render_cache: dict = field(default_factory=dict, repr=False, compare=False)  # the renderer's, per K

    def box_states(self, time: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Centres, yaws and half sizes of all boxes at ``time`` seconds.

        Moving boxes follow one of two closed-form motions, selected by ``motion[:, 0]``:
        ``1``: along the centreline, arc length ``s0 + speed * time`` at a lateral offset
        (``motion = (1, s0, speed, lateral)``); ``2``: back and forth along the box's own x axis,
        ``amplitude * sin(omega * time + phase)`` (``motion = (2, amplitude, omega, phase)``).
        """
        if not self.moving.any():
            return self.centers, self.yaws, self.halves
        centers, yaws = self.centers.copy(), self.yaws.copy()
        for i in np.flatnonzero(self.moving):
            kind, a, b, c = self.motion[i]
            if kind == 1:
                assert self.centerline is not None
                (xz, heading) = self.centerline.frame(a + b * time, c)
                centers[i, 0], centers[i, 2], yaws[i] = xz[0], xz[1], heading
            else:
                shift = a * np.sin(b * time + c)
                centers[i, 0] += shift * np.cos(self.yaws[i])
                centers[i, 2] -= shift * np.sin(self.yaws[i])
        return centers, yaws, self.halves

    def box_pose(self, index: int, time: float) -> np.ndarray:
        """(4, 4) float64 world pose of box ``index`` at ``time`` (maps box coordinates to world)."""
        centers, yaws, _ = self.box_states(time)
        c, s = np.cos(yaws[index]), np.sin(yaws[index])
        pose = np.eye(4)
        pose[:3, :3] = [[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]]
        pose[:3, 3] = centers[index]
        return pose

    @cached_property
    def surface_tables(self) -> SurfaceTables:
        """The renderer's per-surface tables (built once; see :class:`SurfaceTables`)."""
        n = len(self.yaws)
        texture = np.zeros((n + 2, 6), dtype=np.int64)
        texture[1] = self.ground_texture
        texture[2:] = self.face_texture
        shade = np.ones((n + 2, 6))
        shade[1] = _shade(np.array([0.0, -1.0, 0.0]))
        c, s = np.cos(self.yaws), np.sin(self.yaws)
        axes = [
            np.stack([c, 0 * c, -s], -1),
            np.tile([0.0, 1.0, 0.0], (n, 1)),
            np.stack([s, 0 * c, c], -1),
        ]
        for axis in range(3):
            for positive in (0, 1):
                normal = axes[axis] * (1.0 if positive else -1.0)
                normal = np.where(self.inside[:, None], -normal, normal)
                shade[2:, 2 * axis + positive] = _shade(normal)
        texel = np.concatenate([[1.0, self.ground_texel_size], self.texel_size])
        offset = np.concatenate([np.zeros((2, 2)), self.texture_offset])
        return SurfaceTables(
            texture=torch.from_numpy(texture),
            shade=torch.from_numpy(shade).float(),
            texel=torch.from_numpy(texel).float(),
            offset=torch.from_numpy(offset).float(),
        )


def _shade(normal: np.ndarray) -> np.ndarray:
    return 0.6 + 0.4 * np.clip(normal @ _LIGHT, 0.0, 1.0)


def indoor_scene(rng: np.random.Generator, textures: TextureBank, moving_objects: int = 0) -> Scene:
    """A room (4.5-9 m by 4.5-9 m, 2.4-3.2 m high) with 4-9 furniture boxes along the walls.

    The room's floor is ``y = 0`` and its centre is above the origin. Furniture stands on the floor in a
    band 0.9 m deep along the walls, some of it turned by up to 20 degrees; ``free_area`` is the floor
    inside that band less a 0.45 m margin, where a camera never meets an obstacle. Moving objects slide back
    and forth along a wall inside the band.
    """
    width, length, height = rng.uniform(4.5, 9.0), rng.uniform(4.5, 9.0), rng.uniform(2.4, 3.2)
    n_tex = textures.num_textures
    centers = [[0.0, -height / 2, 0.0]]
    yaws = [0.0]
    halves = [[width / 2, height / 2, length / 2]]
    wall = rng.integers(n_tex)
    face_texture = [[wall, rng.integers(n_tex), rng.integers(n_tex), rng.integers(n_tex), wall, wall]]
    face_texture[0][2], face_texture[0][3] = rng.integers(n_tex), rng.integers(n_tex)  # ceiling, floor
    texel = [0.01]
    band = 0.9

    def along_wall(extent: float) -> tuple[float, float, float]:
        side = rng.integers(4)
        depth = rng.uniform(0.3, band - 0.05)
        if side < 2:  # walls x = +-width/2, furniture long side along z
            span = max(0.0, length / 2 - extent / 2 - 0.05)
            x = (1 if side == 0 else -1) * (width / 2 - depth / 2 - 0.02)
            return x, rng.uniform(-span, span), np.pi / 2 + rng.uniform(-0.1, 0.1)
        span = max(0.0, width / 2 - extent / 2 - 0.05)
        z = (1 if side == 2 else -1) * (length / 2 - depth / 2 - 0.02)
        return rng.uniform(-span, span), z, rng.uniform(-0.1, 0.1)

    count = int(rng.integers(4, 10))
    for i in range(count + moving_objects):
        extent = rng.uniform(0.4, 1.8)
        depth = rng.uniform(0.3, 0.8)
        tall = rng.uniform(0.3, 2.2) if i < count else rng.uniform(0.4, 1.2)
        x, z, yaw = along_wall(extent)
        if i < count and rng.random() < 0.3:
            yaw += rng.uniform(-0.35, 0.35)
            extent, depth = min(extent, 1.0), min(depth, 0.6)
        centers.append([x, -tall / 2, z])
        yaws.append(yaw)
        halves.append([extent / 2, tall / 2, depth / 2])
        side, top = rng.integers(n_tex), rng.integers(n_tex)
        face_texture.append([side, side, top, top, side, side])
        texel.append(rng.uniform(0.004, 0.01))
    n = len(yaws)
    moving = np.zeros(n, dtype=bool)
    motion = np.zeros((n, 4))
    if moving_objects:
        moving[n - moving_objects :] = True
        for i in range(n - moving_objects, n):
            motion[i] = (2, rng.uniform(0.3, 1.0), rng.uniform(0.5, 2.0), rng.uniform(0, 2 * np.pi))
    margin = band + 0.45
    return Scene(
        centers=np.array(centers, dtype=np.float64),
        yaws=np.array(yaws, dtype=np.float64),
        halves=np.array(halves, dtype=np.float64),
        inside=np.arange(n) == 0,
        ground=False,
        max_depth=1e4,
        textures=textures,
        face_texture=np.array(face_texture, dtype=np.int64),
        ground_texture=0,
        texel_size=np.array(texel),
        ground_texel_size=1.0,
        texture_offset=rng.uniform(0, textures.size, size=(n, 2)),
        moving=moving,
        motion=motion,
        free_area=(-width / 2 + margin, width / 2 - margin, -length / 2 + margin, length / 2 - margin),
    )


def outdoor_scene(
    rng: np.random.Generator,
    textures: TextureBank,
    centerline: Centerline,
    moving_objects: int = 0,
    max_depth: float = 80.0,
) -> Scene:
    """A street along ``centerline``: building facades, poles and parked cars on both sides.

    Facades (8-30 m long, 5-25 m high) stand 7-12 m from the centreline with gaps, poles (6-9 m) 5-6.5 m
    from it every 12-30 m, parked cars (4.2 x 1.5 x 1.8 m) 4.1 m from it. The camera drives 1.8 m right
    of the centreline (:func:`movo.data.synthetic.trajectories.outdoor_trajectory`), so nothing static is
    within 1 m of its path. Moving cars drive along the road on the left lane, towards or away from the
    camera.
    """
    n_tex = textures.num_textures
    centers, yaws, halves, face_texture, texel = [], [], [], [], []
    road_texture = int(rng.integers(n_tex))

    def add(s: float, lateral: float, extent: tuple[float, float, float], faces: list[int], size: float):
        xz, heading = centerline.frame(s, lateral)
        centers.append([xz[0], -extent[1], xz[1]])
        yaws.append(float(heading))
        halves.append(list(extent))
        face_texture.append(faces)
        texel.append(size)

    facade_textures = rng.integers(n_tex, size=4)
    for side in (-1.0, 1.0):
        s = -40.0
        while s < centerline.length:
            span = rng.uniform(8.0, 30.0)
            setback, depth, tall = rng.uniform(7.0, 12.0), rng.uniform(6.0, 12.0), rng.uniform(5.0, 25.0)
            tex = int(rng.choice(facade_textures))
            roof = int(rng.integers(n_tex))
            add(s + span / 2, side * (setback + depth / 2), (depth / 2, tall / 2, span / 2),
                [tex, tex, roof, roof, tex, tex], rng.uniform(0.02, 0.04))  # fmt: skip
            s += span + (rng.uniform(1.0, 8.0) if rng.random() < 0.4 else 0.0)
        s = rng.uniform(0.0, 15.0)
        while s < centerline.length:
            tall = rng.uniform(6.0, 9.0)
            tex = int(rng.integers(n_tex))
            add(s, side * rng.uniform(5.0, 6.5), (0.08, tall / 2, 0.08), [tex] * 6, 0.005)
            s += rng.uniform(12.0, 30.0)
        s = rng.uniform(0.0, 10.0)
        while s < centerline.length:
            if rng.random() < 0.6:
                tex, top = int(rng.integers(n_tex)), int(rng.integers(n_tex))
                add(s, side * 4.1, (0.9, 0.75, 2.1), [tex, tex, top, top, tex, tex], 0.01)
            s += rng.uniform(5.0, 12.0)
    n_static = len(yaws)
    motion = [np.zeros(4)] * n_static
    for _ in range(moving_objects):
        speed = rng.uniform(5.0, 15.0) * rng.choice([-1.0, 1.0])
        s0 = rng.uniform(20.0, max(21.0, centerline.length - 20.0))
        lateral = -1.8
        tex = int(rng.integers(n_tex))
        add(s0, lateral, (0.9, 0.75, 2.1), [tex] * 6, 0.01)
        motion.append(np.array([1.0, s0, speed, lateral]))
    n = len(yaws)
    centers_array = np.array(centers, dtype=np.float64).reshape(n, 3)
    return Scene(
        centers=centers_array,
        yaws=np.array(yaws, dtype=np.float64),
        halves=np.array(halves, dtype=np.float64).reshape(n, 3),
        inside=np.zeros(n, dtype=bool),
        ground=True,
        max_depth=max_depth,
        textures=textures,
        face_texture=np.array(face_texture, dtype=np.int64).reshape(n, 6),
        ground_texture=road_texture,
        texel_size=np.array(texel),
        ground_texel_size=0.02,
        texture_offset=rng.uniform(0, textures.size, size=(n, 2)),
        moving=np.arange(n) >= n_static,
        motion=np.stack(motion) if n else np.zeros((0, 4)),
        centerline=centerline,
    )
