"""One synthetic sequence: the scene layout and camera path of a sequence, built from its seed.

:func:`build_sequence` draws a room or a street (:mod:`movo.data.synthetic.scene`) and a camera path through
it (:mod:`movo.data.synthetic.trajectories`) from one random generator, and precomputes what a dataset of its
frame pairs needs: the poses in the scene's frame (for rendering), the same poses with the first one at the
identity (what users see), and the relative poses of the pairs. :data:`SCENE_PROFILES` holds each scene type's
default image size, frame rate and speed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from movo.data.synthetic.scene import Scene, indoor_scene, make_centerline, outdoor_scene
from movo.data.synthetic.textures import TextureBank
from movo.data.synthetic.trajectories import (
    handheld_trajectory,
    indoor_trajectory,
    outdoor_path_length,
    outdoor_trajectory,
)
from movo.geometry import pose_to_vector

__all__ = ["SCENE_PROFILES", "SCENE_TYPES", "SyntheticSequence", "build_sequence"]

#: scene type -> its number in the seeds of its sequences (fixed: changing one changes every sequence)
SCENE_TYPES = {"indoor": 0, "outdoor": 1, "handheld": 2}
#: scene type -> default image size (H, W), frame rate (Hz) and maximum speed (m/s); ``handheld`` is a
#: Kinect-like RGB-D camera (640x480 at 30 Hz, here at half that size) carried by hand.
SCENE_PROFILES = {
    "indoor": ((90, 160), 30.0, 1.0),
    "outdoor": ((96, 320), 10.0, 15.0),
    "handheld": ((240, 320), 30.0, 1.0),
}


@dataclass
class SyntheticSequence:
    """A sequence's layout and poses.

    Attributes:
        scene: the layout.
        T_scene_c: (N, 4, 4) float64 camera poses in the scene's world frame (used for rendering).
        T_w_c: (N, 4, 4) float64 the same poses with the first one at the identity (what users see).
        T_rel: (N - stride, 4, 4) float64 pose of camera t + stride in camera t.
        pose: (N - stride, 6) float32 ``pose_to_vector`` of ``T_rel`` (one batched call per sequence).
    """

    scene: Scene
    T_scene_c: np.ndarray
    T_w_c: np.ndarray
    T_rel: np.ndarray
    pose: torch.Tensor


def build_sequence(
    scene_type: str,
    rng: np.random.Generator,
    textures: TextureBank,
    num_frames: int,
    fps: float,
    max_speed: float,
    moving_objects: int = 0,
    stride: int = 1,
) -> SyntheticSequence:
    """The layout and camera path of one sequence, drawn from ``rng``.

    Args:
        scene_type: ``"indoor"`` (a room, a home robot), ``"handheld"`` (a room, a hand-held camera) or
            ``"outdoor"`` (a street, a car).
        rng: the sequence's generator; the layout and the path follow from it.
        textures: the texture bank the layout draws its textures from.
        num_frames: frames N.
        fps: frame rate in Hz.
        max_speed: m/s.
        moving_objects: independently moving boxes.
        stride: gap inside the pairs whose relative poses are precomputed.

    Returns:
        The :class:`SyntheticSequence`.
    """
    if scene_type in ("indoor", "handheld"):
        scene = indoor_scene(rng, textures, moving_objects)
        assert scene.free_area is not None
        path = indoor_trajectory if scene_type == "indoor" else handheld_trajectory
        T_scene_c = path(rng, scene.free_area, num_frames, fps, max_speed=max_speed)
    else:
        # the street runs on 140 m past the path's upper bound (beyond the 80 m horizon of the last frame)
        length = outdoor_path_length(num_frames, fps, max_speed) + 80.0 + 60.0
        centerline = make_centerline(rng, length)
        scene = outdoor_scene(rng, textures, centerline, moving_objects)
        T_scene_c = outdoor_trajectory(rng, centerline, num_frames, fps, max_speed=max_speed)
    T_w_c = np.linalg.inv(T_scene_c[0]) @ T_scene_c
    T_w_c[:, 3] = (0.0, 0.0, 0.0, 1.0)
    T_rel = np.stack([np.linalg.inv(T_w_c[t]) @ T_w_c[t + stride] for t in range(num_frames - stride)])
    pose = pose_to_vector(torch.from_numpy(T_rel)).float()
    return SyntheticSequence(scene=scene, T_scene_c=T_scene_c, T_w_c=T_w_c, T_rel=T_rel, pose=pose)
