"""The synthetic frame-pair dataset: procedural rooms and streets with exact depth, flow and poses.

:class:`SyntheticDataset` is movo's built-in data: a map-style dataset that renders each frame pair on
the fly (:mod:`movo.data.synthetic.render`) from a per-sequence scene (:mod:`movo.data.synthetic.scene`) and
camera path (:mod:`movo.data.synthetic.trajectories`), all determined by the seed, so DataLoader workers
render their own samples and a pair never requires rendering the frames before it. :func:`write_kitti` writes
sequences in the KITTI odometry layout (plus depth and flow files) that :class:`movo.data.KittiOdometry` reads
(:mod:`movo.data.synthetic.kitti_writer`).

The flow is :func:`movo.geometry.rigid_flow` of the exact depth and relative pose; ``valid`` is that
flow's validity, inside the next image, and not occluded there (a depth test against the next frame;
:mod:`movo.data.synthetic.exact_flow`). Depth noise, holes and brightness changes are
:mod:`movo.data.synthetic.sensor`.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from collections.abc import Callable
from contextlib import contextmanager
from typing import Any

import numpy as np
import torch
from torch.utils.data import Dataset

from movo.data.synthetic.exact_flow import pair_flow
from movo.data.synthetic.render import RenderedFrame, TextureBank, ray_grid, render_views
from movo.data.synthetic.scene import Scene
from movo.data.synthetic.sensor import (
    BRIGHTNESS,
    DEPTH_NOISE,
    frame_generator,
    motion_blur,
    projector_shadow,
    sensor_depth,
    sensor_image,
)
from movo.data.synthetic.sequences import SCENE_PROFILES, SCENE_TYPES, SyntheticSequence, build_sequence
from movo.geometry import from_paper_intrinsics, pose_to_vector, rigid_flow
from movo.geometry._checks import check_image_size

__all__ = ["KITTI_PAPER_INTRINSICS", "SyntheticDataset"]

#: (fx / W, fy / H, cx / W, cy / H) of KITTI odometry sequences 00-02 (camera 2), the paper's numbers for
#: fx / W and fy / H; the default intrinsics of outdoor scenes at any image size.
KITTI_PAPER_INTRINSICS = (0.5792, 1.9119, 0.4893, 0.4926)


class SyntheticDataset(Dataset):
    """Frame pairs of procedural indoor, hand-held or outdoor scenes, rendered on the fly, in the sample
    schema.

    Scenes: ``"indoor"`` (a stand-in for DISCOMAN) is a room 4.5-9 m wide with textured walls, floor and
    ceiling and furniture boxes; the camera is a home robot 0.8 m above the floor, planar motion with yaw
    turns, pitch/roll jitter, up to 1 m/s, 30 Hz. ``"handheld"`` is the same kind of room seen by a
    hand-held RGB-D camera (``movo.data.synthetic.trajectories.handheld_trajectory``: all three
    rotation axes, up to 100 deg/s and 1 m/s, at hand height) with Kinect-like intrinsics (fx = fy =
    525 / 640 W, the Kinect's nominal focal length of 525 px at 640x480; 240x320 by default), 30 Hz.
    ``"outdoor"`` (KITTI-like) is a road with building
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
    - ``depth_range``: ``(near, far)`` metres; depth outside it is unknown (0), as a structured-light
      sensor measures only within its range (a Kinect's: about 0.5-4.5 m); ``projector_baseline``:
      metres from the camera to a projector on its right; pixels the projector does not light (a band
      right of every foreground edge, ``movo.data.synthetic.sensor.projector_shadow``) lose their
      depth. Both act on the exact depth before the noise; those pixels are invalid.
    - ``brightness``: each frame's image is ``clamp(gain * image + bias)`` with ``log gain`` and ``bias``
      drawn per frame with standard deviations ``brightness`` and ``brightness / 4``; ``white_balance``:
      each channel's gain relative to the others, ``log g_c`` drawn per frame with that standard deviation
      about their mean (``movo.data.synthetic.sensor.sensor_image``).
    - ``motion_blur``: the exposure time over the frame interval; each image is blurred along the motion
      field of its own frame (the camera's motion from that frame to the next, the last frame's from the
      one before; ``movo.data.synthetic.sensor.motion_blur``), before the brightness change. The
      labels (``flow``, ``valid``, ``depth``) stay those of the sharp frames.
    - ``flow_estimator``: any callable ``(image (3, H, W), image_next) -> flow (2, H, W)``; ``flow`` is
      then its estimate (non-finite estimates are made 0 and invalid), the exact flow is ``flow_exact``.
    - Poses: ``trajectory(sequence)`` returns ``T_w_c`` with the first frame at the identity (like KITTI's
      ``poses/NN.txt``); the world is gravity aligned, y down, up to frame 0's small pitch/roll.

    Args:
        scene: ``"indoor"``, ``"handheld"`` or ``"outdoor"``.
        num_sequences: number of sequences, named ``"00"``, ``"01"``, ...
        sequence_length: frames per sequence (>= 2).
        image_size: (H, W); default (90, 160) indoor, (240, 320) hand-held, (96, 320) outdoor.
        seed: everything (textures, layouts, trajectories, noise) follows from it.
        stride: gap inside a pair: pairs (t, t + stride).
        step: gap between the first frames of successive pairs (``stride=2, step=2`` is the paper's
            "every second frame").
        camera_matrix: (3, 3) K for ``image_size``; default: see above (indoor: fx = fy = 0.55 W,
            centred principal point).
        fps: frame rate; default 30 indoor and hand-held, 10 outdoor.
        max_speed: m/s; default 1 indoor and hand-held, 15 outdoor.
        flow_estimator: optional flow estimator run on the rendered images.
        depth_noise: coefficient of the distance-squared depth noise (1/m); 0 = exact depth.
        depth_holes: fraction of depth pixels removed, in [0, 1).
        depth_range: ``(near, far)`` metres of measured depth; default: all.
        projector_baseline: camera-projector baseline (m) of a structured-light sensor's shadows (a
            Kinect's: 0.075); 0 = none.
        moving_objects: independently moving boxes per sequence (cars on the other lane outdoors,
            furniture sliding along a wall indoors).
        brightness: strength of per-frame brightness changes; 0 = none.
        white_balance: strength of per-frame white-balance changes; 0 = none.
        motion_blur: exposure time over the frame interval, in [0, 1]; 0 = sharp images.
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
        depth_range: tuple[float, float] | None = None,
        projector_baseline: float = 0.0,
        moving_objects: int = 0,
        brightness: float = 0.0,
        white_balance: float = 0.0,
        motion_blur: float = 0.0,
        occlusion_tolerance: float = 0.01,
        cache_frames: int = 4,
    ) -> None:
        super().__init__()
        if scene not in SCENE_TYPES:
            raise ValueError(f"scene must be one of {sorted(SCENE_TYPES)}, got {scene!r}")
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
        default_size, default_fps, default_speed = SCENE_PROFILES[scene]
        if image_size is None:
            image_size = default_size
        image_size = check_image_size(image_size, "image_size", minimum=2)
        for name, value, low, high in (
            ("depth_noise", depth_noise, 0.0, math.inf),
            ("depth_holes", depth_holes, 0.0, 1.0 - 1e-9),
            ("brightness", brightness, 0.0, math.inf),
            ("white_balance", white_balance, 0.0, math.inf),
            ("projector_baseline", projector_baseline, 0.0, math.inf),
            ("motion_blur", motion_blur, 0.0, 1.0),
            ("occlusion_tolerance", occlusion_tolerance, 1e-9, 1.0),
        ):
            if not isinstance(value, int | float) or not low <= value <= high:
                raise ValueError(f"{name} must be a number in [{low}, {high}], got {value!r}")
        if depth_range is not None:
            if (
                not isinstance(depth_range, list | tuple)
                or len(depth_range) != 2
                or not all(isinstance(x, int | float) and math.isfinite(x) for x in depth_range)
                or not 0 <= depth_range[0] < depth_range[1]
            ):
                raise ValueError(
                    f"depth_range must be (near, far) metres with 0 <= near < far, got {depth_range!r}"
                )
            depth_range = (float(depth_range[0]), float(depth_range[1]))
        if flow_estimator is not None and not callable(flow_estimator):
            raise TypeError(
                f"flow_estimator must be callable (image, image_next) -> flow, got {flow_estimator!r}"
            )
        self.scene_type = scene
        self.num_sequences = num_sequences
        self.sequence_length = sequence_length
        self.image_size = image_size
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
        self.depth_range = depth_range
        self.projector_baseline = float(projector_baseline)
        self.moving_objects = moving_objects
        self.brightness = float(brightness)
        self.white_balance = float(white_balance)
        self.motion_blur = float(motion_blur)
        self.occlusion_tolerance = float(occlusion_tolerance)
        self.cache_frames = cache_frames
        self._camera_matrix = self._make_camera_matrix(camera_matrix)
        self.sequences: list[str] = [f"{i:02d}" for i in range(num_sequences)]
        self.pairs: list[tuple[str, int, int]] = [
            (name, t, t + stride) for name in self.sequences for t in range(0, sequence_length - stride, step)
        ]
        self._textures: TextureBank | None = None
        self._built: dict[str, SyntheticSequence] = {}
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
            f = (525.0 / 640.0 if self.scene_type == "handheld" else 0.55) * width
            return torch.tensor([[f, 0.0, (width - 1) / 2], [0.0, f, (height - 1) / 2], [0.0, 0.0, 1.0]])
        K = torch.as_tensor(camera_matrix)
        if K.shape != (3, 3) or not K.is_floating_point() or not bool(torch.isfinite(K).all()):
            raise ValueError(
                f"camera_matrix must be a finite float (3, 3) tensor, got shape {tuple(K.shape)}"
            )
        skew = K[0, 1] != 0 or K[1, 0] != 0  # the rays are x = (u - cx) / fx, y = (v - cy) / fy
        if K[0, 0] <= 0 or K[1, 1] <= 0 or K[2, 2] != 1 or K[2, :2].abs().sum() != 0 or skew:
            raise ValueError(
                f"camera_matrix must be [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0, got {K}"
            )
        return K.float().clone()

    def _sequence(self, sequence: str) -> SyntheticSequence:
        built = self._built.get(sequence)
        if built is not None:
            return built
        index = self.sequences.index(self._check_sequence(sequence))
        if self._textures is None:
            self._textures = TextureBank(num_textures=12, size=256, seed=self.seed)
        rng = np.random.default_rng([self.seed, SCENE_TYPES[self.scene_type], index])
        built = build_sequence(
            self.scene_type,
            rng,
            self._textures,
            self.sequence_length,
            self.fps,
            self.max_speed,
            self.moving_objects,
            self.stride,
        )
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
        """The sample of any two frames of a sequence (not only those in ``pairs``).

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

    # -- sensor model (movo.data.synthetic.sensor) -----------------------------------------------------------
    def _generator(self, sequence: str, frame: int, purpose: int) -> torch.Generator:
        key = (self.seed, SCENE_TYPES[self.scene_type], self.sequences.index(sequence))
        return frame_generator(key, frame, purpose)

    def _sensor_depth(self, sequence: str, frame: int, rendered: RenderedFrame) -> torch.Tensor:
        depth = rendered.depth
        if self.depth_range is not None:
            near, far = self.depth_range
            depth = depth.masked_fill((depth < near) | (depth > far), 0.0)
        if self.projector_baseline > 0:
            focal = float(self._camera_matrix[0, 0])
            depth = depth.masked_fill(projector_shadow(rendered.depth, focal, self.projector_baseline), 0.0)
        generator = self._generator(sequence, frame, DEPTH_NOISE)
        return sensor_depth(depth, generator, self.depth_noise, self.depth_holes)

    def _sensor_image(self, sequence: str, frame: int, rendered: RenderedFrame) -> torch.Tensor:
        image = rendered.image
        if self.motion_blur > 0:
            image = motion_blur(image, self._motion_field(sequence, frame, rendered), self.motion_blur)
        generator = self._generator(sequence, frame, BRIGHTNESS)
        return sensor_image(image, generator, self.brightness, self.white_balance)

    def _motion_field(self, sequence: str, frame: int, rendered: RenderedFrame) -> torch.Tensor:
        """(2, H, W) where each pixel of ``frame`` moves in one frame interval: by the camera's motion to
        the next frame (the last frame: the motion that led to it, continued); pixels without depth (the
        sky) are taken as far away (1 km), so that they still move with the camera's rotation."""
        poses = self._sequence(sequence).T_scene_c
        a = min(frame, len(poses) - 2)
        T_rel = torch.from_numpy(np.linalg.inv(poses[a]) @ poses[a + 1])[None]
        depth = rendered.depth.double()
        depth = torch.where(depth > 0, depth, torch.full_like(depth, 1000.0))
        flow, _ = rigid_flow(depth[None], T_rel, self._camera_matrix.double()[None])
        return flow[0].to(rendered.image.dtype)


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
