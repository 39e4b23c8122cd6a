"""The synthetic frame-pair dataset: procedural rooms and streets with exact depth, flow and poses.

:class:`SyntheticDataset` is movo's built-in data: a map-style dataset that renders each frame pair on
the fly (:mod:`movo.data.render`) from a per-sequence scene (:mod:`movo.data.scene`) and camera path
(:mod:`movo.data.trajectories`), all determined by the seed, so DataLoader workers render their own samples
and a pair never requires rendering the frames before it. :func:`write_kitti` writes sequences in the
KITTI odometry layout (plus depth and flow files) that :class:`movo.data.KittiOdometry` reads.

The flow is :func:`movo.geometry.rigid_flow` of the exact depth and relative pose; ``valid`` is that
flow's validity, inside the next image, and not occluded there (a depth test against the next frame).
"""

from __future__ import annotations

import io
import math
import os
import shutil
from collections import OrderedDict
from collections.abc import Callable, Iterable
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch.utils.data import Dataset

from movo._atomic import atomic_write
from movo._compile import fused
from movo.data.render import RenderedFrame, TextureBank, ray_grid, render_views
from movo.data.scene import Scene, indoor_scene, make_centerline, outdoor_scene
from movo.data.trajectories import indoor_trajectory, outdoor_path_length, outdoor_trajectory
from movo.geometry import from_paper_intrinsics, pose_to_vector, rigid_flow

__all__ = ["SyntheticDataset", "write_kitti", "KITTI_PAPER_INTRINSICS", "pair_flow"]

#: (fx / W, fy / H, cx / W, cy / H) of KITTI odometry sequences 00-02 (camera 2), the paper's numbers for
#: fx / W and fy / H; the default intrinsics of outdoor scenes at any image size.
KITTI_PAPER_INTRINSICS = (0.5792, 1.9119, 0.4893, 0.4926)

_SCENES = {"indoor": 0, "outdoor": 1}
_DEFAULTS = {
    # image size, frame rate (Hz), maximum speed (m/s)
    "indoor": ((90, 160), 30.0, 1.0),
    "outdoor": ((96, 320), 10.0, 15.0),
}


@dataclass
class _Sequence:
    scene: Scene
    T_scene_c: np.ndarray  # (N, 4, 4) poses in the scene's world frame (used for rendering)
    T_w_c: np.ndarray  # (N, 4, 4) the same poses with the first one at the identity (what users see)
    T_rel: (
        np.ndarray
    )  # (N - stride, 4, 4) pose of camera t + stride in camera t, for the pairs of the dataset
    pose: torch.Tensor  # (N - stride, 6) float32 pose_to_vector of T_rel (one batched call per sequence)


class SyntheticDataset(Dataset):
    """Frame pairs of procedural indoor or outdoor scenes, rendered on the fly, in DESIGN.md's schema.

    Scenes: ``"indoor"`` (a stand-in for DISCOMAN) is a room 4.5-9 m wide with textured walls, floor and
    ceiling and furniture boxes; the camera is a home robot 0.8 m above the floor, planar motion with yaw
    turns, pitch/roll jitter, up to 1 m/s, 30 Hz. ``"outdoor"`` (KITTI-like) is a road with building
    facades, poles and parked cars; the camera is a car at 1.65 m, forward motion up to 15 m/s on curves,
    10 Hz, with KITTI's normalized intrinsics (fx / W = 0.5792, fy / H = 1.9119) at any image size.

    Each sample holds ``image``, ``image_next`` (3, H, W) in [0, 1]; ``depth``, ``depth_next``
    (1, H, W) (0 = sky); ``flow`` (2, H, W); ``valid`` (1, H, W) bool; ``camera_matrix`` (3, 3);
    ``T_rel`` (4, 4); ``pose`` (6,); ``sequence`` (str); ``frame`` (int). With ``moving_objects``,
    also ``moving`` (1, H, W) bool; with ``flow_estimator``, also ``flow_exact``.

    **Convention:**

    - ``flow`` is :func:`movo.geometry.rigid_flow` of the exact ``depth`` (before any noise) and ``T_rel``
      (pose of camera t+stride in camera t); on independently moving objects it is their exact optical
      flow instead (composed with the object's own motion), and ``moving`` marks them. They stay
      ``valid`` (their flow is exact, just not the camera's), so a pose estimator sees them as outliers.
    - ``valid`` = the rigid flow's validity, the target inside the next image (pixel centres 0..W-1,
      0..H-1), the target visible there: the point's depth in camera t+stride agrees with the next depth
      map, bilinearly interpolated as inverse depth (exact on a plane), within ``occlusion_tolerance``
      (relative), and the delivered ``depth`` known (holes are invalid).
    - ``depth_noise``: Gaussian noise of standard deviation ``depth_noise * depth**2`` metres (a stereo
      sensor's error grows with the square of the distance); ``depth_holes``: fraction of the image set to
      0 in 4x4 blocks. Both frames of a pair get the noise of their own frame index (a frame always reads
      the same), drawn from the seed.
    - ``brightness``: each frame's image is ``clamp(gain * image + bias)`` with ``log gain`` and ``bias``
      drawn per frame with standard deviations ``brightness`` and ``brightness / 4``.
    - ``flow_estimator``: any callable ``(image (3, H, W), image_next) -> flow (2, H, W)``; ``flow`` is
      then its estimate (non-finite estimates are made 0 and invalid), the exact flow is ``flow_exact``.
    - Poses: ``trajectory(sequence)`` returns ``T_w_c`` with the first frame at the identity (like KITTI's
      ``poses/NN.txt``); the world is gravity aligned, y down, up to frame 0's small pitch/roll.

    Args:
        scene: ``"indoor"`` or ``"outdoor"``.
        num_sequences: number of sequences, named ``"00"``, ``"01"``, ...
        sequence_length: frames per sequence (>= 2).
        image_size: (H, W); default (90, 160) indoor, (96, 320) outdoor.
        seed: everything (textures, layouts, trajectories, noise) follows from it.
        stride: gap inside a pair: pairs (t, t + stride).
        step: gap between the first frames of successive pairs (``stride=2, step=2`` is the paper's
            "every second frame").
        camera_matrix: (3, 3) K for ``image_size``; default: see above (indoor: fx = fy = 0.55 W,
            centred principal point).
        fps: frame rate; default 30 indoor, 10 outdoor.
        max_speed: m/s; default 1 indoor, 15 outdoor.
        flow_estimator: optional flow estimator run on the rendered images.
        depth_noise: coefficient of the distance-squared depth noise (1/m); 0 = exact depth.
        depth_holes: fraction of depth pixels removed, in [0, 1).
        moving_objects: independently moving boxes per sequence (cars on the other lane outdoors,
            furniture sliding along a wall indoors).
        brightness: strength of per-frame brightness changes; 0 = none.
        occlusion_tolerance: relative depth tolerance of the visibility test.
        cache_frames: rendered frames kept per process (consecutive pairs share a frame).

    Example:
        >>> ds = SyntheticDataset("outdoor", num_sequences=1, sequence_length=3, image_size=(24, 80))
        >>> len(ds), ds.pairs[0]
        (2, ('00', 0, 1))
        >>> sample = ds[0]
        >>> sample["flow"].shape, sample["valid"].dtype
        (torch.Size([2, 24, 80]), torch.bool)
    """

    def __init__(
        self,
        scene: str = "indoor",
        num_sequences: int = 1,
        sequence_length: int = 100,
        image_size: tuple[int, int] | None = None,
        seed: int = 0,
        stride: int = 1,
        step: int = 1,
        camera_matrix: torch.Tensor | None = None,
        fps: float | None = None,
        max_speed: float | None = None,
        flow_estimator: Callable[[torch.Tensor, torch.Tensor], torch.Tensor] | None = None,
        depth_noise: float = 0.0,
        depth_holes: float = 0.0,
        moving_objects: int = 0,
        brightness: float = 0.0,
        occlusion_tolerance: float = 0.01,
        cache_frames: int = 4,
    ) -> None:
        super().__init__()
        if scene not in _SCENES:
            raise ValueError(f"scene must be 'indoor' or 'outdoor', got {scene!r}")
        _check_int("num_sequences", num_sequences, 1)
        _check_int("sequence_length", sequence_length, 2)
        _check_int("stride", stride, 1)
        _check_int("step", step, 1)
        _check_int("moving_objects", moving_objects, 0)
        _check_int("cache_frames", cache_frames, 0)
        if stride >= sequence_length:
            raise ValueError(f"stride ({stride}) must be smaller than sequence_length ({sequence_length})")
        if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
            raise ValueError(f"seed must be a non-negative int, got {seed!r}")
        default_size, default_fps, default_speed = _DEFAULTS[scene]
        if image_size is None:
            image_size = default_size
        if (
            len(tuple(image_size)) != 2
            or any(not isinstance(s, int | np.integer) or isinstance(s, bool) for s in image_size)
            or min(image_size) < 2
        ):
            raise ValueError(f"image_size must be (H, W) with ints >= 2, got {image_size!r}")
        for name, value, low, high in (
            ("depth_noise", depth_noise, 0.0, math.inf),
            ("depth_holes", depth_holes, 0.0, 1.0 - 1e-9),
            ("brightness", brightness, 0.0, math.inf),
            ("occlusion_tolerance", occlusion_tolerance, 1e-9, 1.0),
        ):
            if not isinstance(value, int | float) or not low <= value <= high:
                raise ValueError(f"{name} must be a number in [{low}, {high}], got {value!r}")
        if flow_estimator is not None and not callable(flow_estimator):
            raise TypeError(
                f"flow_estimator must be callable (image, image_next) -> flow, got {flow_estimator!r}"
            )
        self.scene_type = scene
        self.num_sequences = num_sequences
        self.sequence_length = sequence_length
        self.image_size = (int(image_size[0]), int(image_size[1]))
        self.seed = seed
        self.stride = stride
        self.step = step
        self.fps = float(default_fps if fps is None else fps)
        self.max_speed = float(default_speed if max_speed is None else max_speed)
        if self.fps <= 0 or self.max_speed <= 0:
            raise ValueError(f"fps and max_speed must be > 0, got fps={fps!r}, max_speed={max_speed!r}")
        self.flow_estimator = flow_estimator
        self.depth_noise = float(depth_noise)
        self.depth_holes = float(depth_holes)
        self.moving_objects = moving_objects
        self.brightness = float(brightness)
        self.occlusion_tolerance = float(occlusion_tolerance)
        self.cache_frames = cache_frames
        self._camera_matrix = self._make_camera_matrix(camera_matrix)
        self.sequences: list[str] = [f"{i:02d}" for i in range(num_sequences)]
        self.pairs: list[tuple[str, int, int]] = [
            (name, t, t + stride) for name in self.sequences for t in range(0, sequence_length - stride, step)
        ]
        self._textures: TextureBank | None = None
        self._built: dict[str, _Sequence] = {}
        self._frames: OrderedDict[tuple[str, int], RenderedFrame] = OrderedDict()
        self._rays: torch.Tensor | None = None

    # -- construction ------------------------------------------------------------------------------
    def _make_camera_matrix(self, camera_matrix: torch.Tensor | None) -> torch.Tensor:
        height, width = self.image_size
        if camera_matrix is None:
            if self.scene_type == "outdoor":
                return from_paper_intrinsics(
                    torch.tensor(KITTI_PAPER_INTRINSICS, dtype=torch.float64), (height, width)
                ).float()
            f = 0.55 * width
            return torch.tensor([[f, 0.0, (width - 1) / 2], [0.0, f, (height - 1) / 2], [0.0, 0.0, 1.0]])
        K = torch.as_tensor(camera_matrix)
        if K.shape != (3, 3) or not K.is_floating_point() or not bool(torch.isfinite(K).all()):
            raise ValueError(
                f"camera_matrix must be a finite float (3, 3) tensor, got shape {tuple(K.shape)}"
            )
        if K[0, 0] <= 0 or K[1, 1] <= 0 or K[2, 2] != 1 or K[2, :2].abs().sum() != 0:
            raise ValueError(
                f"camera_matrix must be [[fx, s, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0, got {K}"
            )
        return K.float().clone()

    def _sequence(self, sequence: str) -> _Sequence:
        built = self._built.get(sequence)
        if built is not None:
            return built
        index = self.sequences.index(self._check_sequence(sequence))
        if self._textures is None:
            self._textures = TextureBank(num_textures=12, size=256, seed=self.seed)
        rng = np.random.default_rng([self.seed, _SCENES[self.scene_type], index])
        n = self.sequence_length
        if self.scene_type == "indoor":
            scene = indoor_scene(rng, self._textures, self.moving_objects)
            assert scene.free_area is not None
            T_scene_c = indoor_trajectory(rng, scene.free_area, n, self.fps, max_speed=self.max_speed)
        else:
            length = outdoor_path_length(n, self.fps, self.max_speed) + 80.0 + 60.0
            centerline = make_centerline(rng, length)
            scene = outdoor_scene(rng, self._textures, centerline, self.moving_objects)
            T_scene_c = outdoor_trajectory(rng, centerline, n, self.fps, max_speed=self.max_speed)
        T_w_c = np.linalg.inv(T_scene_c[0]) @ T_scene_c
        T_w_c[:, 3] = (0.0, 0.0, 0.0, 1.0)
        T_rel = np.stack([np.linalg.inv(T_w_c[t]) @ T_w_c[t + self.stride] for t in range(n - self.stride)])
        pose = pose_to_vector(torch.from_numpy(T_rel)).float()
        built = _Sequence(scene=scene, T_scene_c=T_scene_c, T_w_c=T_w_c, T_rel=T_rel, pose=pose)
        self._built[sequence] = built
        return built

    def _check_sequence(self, sequence: str) -> str:
        if sequence not in self.sequences:
            raise KeyError(f"unknown sequence {sequence!r}; this dataset has {self.sequences}")
        return sequence

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_frames"] = OrderedDict()  # workers render their own frames
        return state

    # -- public API ------------------------------------------------------------------------------------
    @property
    def camera_matrix(self) -> torch.Tensor:
        """(3, 3) float32 K of every sample."""
        return self._camera_matrix.clone()

    def num_frames(self, sequence: str) -> int:
        """Frames of a sequence (indices 0 .. N-1)."""
        self._check_sequence(sequence)
        return self.sequence_length

    def trajectory(self, sequence: str) -> np.ndarray:
        """Ground-truth ``T_w_c`` of every frame, (N, 4, 4) float64, the first at the identity (a copy)."""
        return self._sequence(sequence).T_w_c.copy()

    def timestamps(self, sequence: str) -> np.ndarray:
        """(N,) float64 seconds of every frame."""
        self._check_sequence(sequence)
        return np.arange(self.sequence_length) / self.fps

    def scene(self, sequence: str) -> Scene:
        """The layout of a sequence (boxes and ground, in the scene's own world frame)."""
        return self._sequence(sequence).scene

    def render(self, sequence: str, frame: int) -> RenderedFrame:
        """Exact image, depth and surface ids of a frame (no noise, no brightness change); cached."""
        return self._render(sequence, [frame])[0]

    def _render(self, sequence: str, frames: list[int]) -> list[RenderedFrame]:
        built = self._sequence(sequence)
        for frame in frames:
            if not isinstance(frame, int | np.integer) or isinstance(frame, bool):
                raise TypeError(f"frame must be an int, got {frame!r}")
            if not 0 <= frame < self.sequence_length:
                raise IndexError(
                    f"frame {frame} out of range for sequence {sequence!r} of {self.sequence_length}"
                )
        result: dict[int, RenderedFrame] = {}
        for frame in frames:
            cached = self._frames.get((sequence, int(frame)))
            if cached is not None:
                self._frames.move_to_end((sequence, int(frame)))
                result[int(frame)] = cached
        missing = sorted({int(f) for f in frames} - set(result))
        if missing:
            if self._rays is None:
                self._rays = ray_grid(*self.image_size, self._camera_matrix)
            rendered = render_views(
                built.scene,
                built.T_scene_c[missing],
                self._camera_matrix,
                self.image_size,
                [f / self.fps for f in missing],
                rays=self._rays,
            )
            for frame, view in zip(missing, rendered):
                result[frame] = view
                if self.cache_frames:
                    self._frames[(sequence, frame)] = view
            while len(self._frames) > self.cache_frames:
                self._frames.popitem(last=False)
        return [result[int(f)] for f in frames]

    def __len__(self) -> int:
        return len(self.pairs)

    def __getitem__(self, index: int) -> dict[str, Any]:
        if not isinstance(index, int | np.integer):
            raise TypeError(f"index must be an int, got {type(index).__name__}")
        if not -len(self.pairs) <= index < len(self.pairs):
            raise IndexError(f"index {index} out of range for {len(self.pairs)} pairs")
        return self.make_sample(*self.pairs[index])

    def make_sample(self, sequence: str, frame: int, frame_next: int) -> dict[str, Any]:
        """The sample of any two frames of a sequence (not only those in :attr:`pairs`).

        Rendering runs on one intra-op thread (its tensors are small: on a busy machine more threads mostly
        wait for each other, several times slower); the caller's setting is restored, and the optional flow
        estimator runs with it.
        """
        with _single_thread():
            sample = self._exact_sample(sequence, frame, frame_next)
        if self.flow_estimator is not None:
            image, image_next, flow = sample["image"], sample["image_next"], sample["flow"]
            estimate = torch.as_tensor(self.flow_estimator(image, image_next)).float()
            if estimate.shape != flow.shape:
                raise ValueError(
                    f"flow_estimator returned shape {tuple(estimate.shape)}, expected {tuple(flow.shape)}"
                )
            finite = torch.isfinite(estimate).all(dim=0, keepdim=True)
            sample["flow_exact"] = flow
            sample["flow"] = torch.where(finite, estimate, torch.zeros(()))
            sample["valid"] = sample["valid"] & finite
        return sample

    def _exact_sample(self, sequence: str, frame: int, frame_next: int) -> dict[str, Any]:
        built = self._sequence(sequence)
        first, second = self._render(sequence, [frame, frame_next])
        if frame_next - frame == self.stride:  # a pair of the dataset's stride: its pose is precomputed
            T_rel64 = torch.from_numpy(built.T_rel[frame])
            pose = built.pose[frame].clone()
        else:
            T_rel64 = torch.from_numpy(np.linalg.inv(built.T_w_c[frame]) @ built.T_w_c[frame_next])
            pose = pose_to_vector(T_rel64).float()
        K = self._camera_matrix
        transfers = [T_rel64]
        moving_ids: list[int] = []
        if self.moving_objects:
            scene = built.scene
            for i in np.flatnonzero(scene.moving):
                if bool((first.surface == i + 2).any()):
                    moving_ids.append(int(i))
                    # camera-t points of the box move with it: P_t+1 = inv(T_s_c1) M1 inv(M0) T_s_c0 P_t
                    A = (
                        np.linalg.inv(built.T_scene_c[frame_next])
                        @ scene.box_pose(i, frame_next / self.fps)
                        @ np.linalg.inv(scene.box_pose(i, frame / self.fps))
                        @ built.T_scene_c[frame]
                    )
                    transfers.append(torch.from_numpy(np.linalg.inv(A)))
        flow, valid = pair_flow(
            first.depth,
            second.depth,
            torch.stack(transfers),
            K,
            self.occlusion_tolerance,
            first.surface,
            moving_ids,
            rays=self._rays,
        )
        depth, depth_next = (
            self._sensor_depth(sequence, frame, first),
            self._sensor_depth(sequence, frame_next, second),
        )
        valid &= depth > 0
        image = self._sensor_image(sequence, frame, first)
        image_next = self._sensor_image(sequence, frame_next, second)
        sample: dict[str, Any] = {
            "image": image,
            "image_next": image_next,
            "depth": depth,
            "depth_next": depth_next,
            "flow": flow,
            "valid": valid,
            "camera_matrix": K.clone(),
            "T_rel": T_rel64.float(),
            "pose": pose,
            "sequence": sequence,
            "frame": int(frame),
        }
        if self.moving_objects:
            moving = torch.zeros_like(valid)
            for i in moving_ids:
                moving |= (first.surface == i + 2).unsqueeze(0)
            sample["moving"] = moving
        return sample

    # -- realism -------------------------------------------------------------------------------------
    def _generator(self, sequence: str, frame: int, purpose: int) -> torch.Generator:
        index = self.sequences.index(sequence)
        seed = np.random.SeedSequence([self.seed, _SCENES[self.scene_type], index, frame, purpose])
        return torch.Generator().manual_seed(int(seed.generate_state(1, dtype=np.uint64)[0] >> 1))

    def _sensor_depth(self, sequence: str, frame: int, rendered: RenderedFrame) -> torch.Tensor:
        depth = rendered.depth
        if self.depth_noise == 0 and self.depth_holes == 0:
            return depth.clone()
        gen = self._generator(sequence, frame, 1)
        height, width = self.image_size
        noisy = depth + self.depth_noise * depth.square() * torch.randn(depth.shape, generator=gen)
        noisy = torch.where((depth > 0) & (noisy > 0), noisy, torch.zeros(()))
        if self.depth_holes > 0:
            blocks = torch.rand(1, 1, -(-height // 4), -(-width // 4), generator=gen) < self.depth_holes
            holes = F.interpolate(blocks.float(), scale_factor=4, mode="nearest")[0, :, :height, :width] > 0
            noisy = noisy.masked_fill(holes, 0.0)
        return noisy

    def _sensor_image(self, sequence: str, frame: int, rendered: RenderedFrame) -> torch.Tensor:
        if self.brightness == 0:
            return rendered.image.clone()
        gen = self._generator(sequence, frame, 2)
        log_gain, bias = (
            torch.randn(2, generator=gen) * torch.tensor([1.0, 0.25]) * self.brightness
        ).tolist()
        return (rendered.image * math.exp(log_gain) + bias).clamp(0.0, 1.0)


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
        rays: optional cached :func:`movo.data.render.ray_grid` of the image size and K.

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
    visible = _mask(torch.gt, sampled, 0.0).mul_(
        _mask(torch.lt, (z_target * sampled).sub_(1).abs_(), occlusion_tolerance)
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
    # masks as float 0 / 1 until the end (see _mask); NaN compares false, as in a bool test
    u = torch.arange(width, dtype=torch.float32) + flow[0]
    v = torch.arange(height, dtype=torch.float32)[:, None] + flow[1]
    inside = u.clamp(0, width - 1).eq_(u).mul_(v.clamp(0, height - 1).eq_(v))
    inverse_next = _mask(torch.gt, depth_next, 0.0).div_(depth_next.clamp(min=1e-12))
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
    valid_t = _mask(torch.gt, depth, 0.0).mul_(_mask(torch.lt, depth, math.inf))  # 1 x H x W
    d = depth.nan_to_num(0.0, 0.0, 0.0).mul_(valid_t)
    c = transfer.view(m, 13, 1, 1).unbind(1)  # (R^T)_ij at 3 i + j, R^T t at 9 + i, finite at 12
    moved = [
        torch.addcmul(c[3 * i + 2], c[3 * i], x).addcmul_(c[3 * i + 1], y).mul_(d).sub_(c[9 + i])
        for i in range(3)
    ]  # 3 of M x H x W
    z = moved[2]
    weight = _mask(torch.gt, z, 1e-6).mul_(valid_t).mul_(c[12])  # M x H x W: valid
    inverse = (z * weight + (1.0 - weight)).reciprocal_()
    fx, fy, cx, cy = intrinsics.unbind(0)
    u = torch.arange(rays.shape[-1], dtype=torch.float32)
    v = torch.arange(rays.shape[-2], dtype=torch.float32)[:, None]
    flow_u = (moved[0] * inverse).mul_(fx).add_(cx).sub_(u).mul_(weight)
    flow_v = (moved[1] * inverse).mul_(fy).add_(cy).sub_(v).mul_(weight)
    flows = torch.stack([flow_u, flow_v], dim=1)
    return flows, weight.unsqueeze(1), z.view(m, 1, *z.shape[-2:])


def _mask(compare, tensor: torch.Tensor, other: float) -> torch.Tensor:
    """``compare(tensor, other)`` (e.g. ``torch.gt``) as float 0 / 1: on CPU, making or reading a bool
    tensor (a comparison, ``.float()``, ``torch.where``) costs several float passes over the data."""
    return compare(tensor, other, out=torch.empty_like(tensor))


@contextmanager
def _single_thread():
    threads = torch.get_num_threads()
    if threads == 1:
        yield
        return
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(threads)


def _check_int(name: str, value: Any, minimum: int) -> None:
    if not isinstance(value, int | np.integer) or isinstance(value, bool) or value < minimum:
        raise ValueError(f"{name} must be an int >= {minimum}, got {value!r}")


# -- KITTI layout ------------------------------------------------------------------------------------------
def _atomic_write(path: Path, data: bytes) -> None:
    atomic_write(path, lambda handle: handle.write(data))


def _npy_bytes(array: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    np.save(buffer, array, allow_pickle=False)
    return buffer.getvalue()


def _png_bytes(image: torch.Tensor) -> bytes:
    from PIL import Image

    # one rounding to the nearest level (adding 0.5 then truncating rounds twice in float32)
    rgb = torch.round(image.permute(1, 2, 0) * 255.0).clamp(0, 255).to(torch.uint8).numpy()
    buffer = io.BytesIO()
    Image.fromarray(rgb, mode="RGB").save(buffer, format="PNG")
    return buffer.getvalue()


def write_kitti(
    root: str | os.PathLike,
    dataset: SyntheticDataset,
    sequences: Iterable[str] | None = None,
    *,
    overwrite: bool = False,
    progress: bool = False,
) -> list[Path]:
    """Write sequences of a synthetic dataset in the KITTI odometry layout, with depth and flow files.

    Layout (what :class:`movo.data.KittiOdometry` reads)::

        <root>/sequences/<seq>/image_2/<frame:06d>.png   8-bit RGB
        <root>/sequences/<seq>/calib.txt                 P0: .. P3: 12 numbers each, all [K | 0]
        <root>/sequences/<seq>/times.txt                 one timestamp (s) per frame
        <root>/poses/<seq>.txt                           12 numbers of T_w_c per frame (first = identity)
        <root>/sequences/<seq>/depth_2/<frame:06d>.npy   float32 (H, W) metric z-depth, 0 = unknown
        <root>/sequences/<seq>/flow_2/<frame:06d>.npy    float32 (2, H, W) flow frame -> frame + 1,
                                                         NaN where not valid; none for the last frame

    Images, depth and flow are what the dataset yields (its noise, holes, brightness and estimator
    included) for the pairs (t, t + 1), whatever the dataset's ``stride``. There is a single camera: the
    four projection matrices are equal (no stereo baseline). Every file is written to a temporary name in
    its folder, then renamed.

    Args:
        root: output folder (created).
        dataset: the dataset to write.
        sequences: names to write; default all of ``dataset.sequences``.
        overwrite: replace existing sequence folders instead of raising.
        progress: show a tqdm progress bar.

    Returns:
        The sequence folders written.

    Raises:
        FileExistsError: a sequence folder exists and ``overwrite`` is False.
        KeyError: an unknown sequence name.
    """
    if not isinstance(dataset, SyntheticDataset):
        raise TypeError(f"dataset must be a SyntheticDataset, got {type(dataset).__name__}")
    root = Path(root)
    names = list(dataset.sequences if sequences is None else sequences)
    for name in names:
        dataset._check_sequence(name)
        folder = root / "sequences" / name
        if folder.exists() and not overwrite:
            raise FileExistsError(f"{folder} exists; pass overwrite=True to replace it")
    K = dataset.camera_matrix.double().numpy()
    P = np.concatenate([K, np.zeros((3, 1))], axis=1).reshape(-1)
    calib = "".join(f"P{i}: " + " ".join(f"{v:.12e}" for v in P) + "\n" for i in range(4))
    written = []
    iterator: Iterable[str] = names
    if progress:
        from tqdm import tqdm

        iterator = tqdm(names, desc="write_kitti", unit="seq")
    for name in iterator:
        folder = root / "sequences" / name
        if folder.exists():  # overwrite=True (checked above): no stale frames of an older, longer sequence
            shutil.rmtree(folder)
        for sub in ("image_2", "depth_2", "flow_2"):
            (folder / sub).mkdir(parents=True, exist_ok=True)
        (root / "poses").mkdir(parents=True, exist_ok=True)
        n = dataset.num_frames(name)
        for t in range(n):
            if t + 1 < n:
                sample = dataset.make_sample(name, t, t + 1)
                flow = torch.where(sample["valid"], sample["flow"], torch.tensor(math.nan)).numpy()
                _atomic_write(folder / "flow_2" / f"{t:06d}.npy", _npy_bytes(flow.astype(np.float32)))
                image, depth = sample["image"], sample["depth"]
            else:
                sample = dataset.make_sample(name, t - 1, t)
                image, depth = sample["image_next"], sample["depth_next"]
            _atomic_write(folder / "image_2" / f"{t:06d}.png", _png_bytes(image))
            _atomic_write(
                folder / "depth_2" / f"{t:06d}.npy", _npy_bytes(depth[0].numpy().astype(np.float32))
            )
        _atomic_write(folder / "calib.txt", calib.encode())
        times = "".join(f"{s:.6e}\n" for s in dataset.timestamps(name))
        _atomic_write(folder / "times.txt", times.encode())
        poses = dataset.trajectory(name)[:, :3, :].reshape(n, 12)
        _atomic_write(
            root / "poses" / f"{name}.txt",
            "".join(" ".join(f"{v:.12e}" for v in row) + "\n" for row in poses).encode(),
        )
        written.append(folder)
    return written
