"""Scenes and rotations that several test modules build: one definition, so that they cannot drift apart.

Each helper computes its values from the definitions of docs/conventions.md (rigid flow of a random depth
under known poses; rotations about one axis in closed form), so a test comparing movo against them
compares against an independent construction.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from movo.geometry import pose_from_vector, rigid_flow

#: the paper's network / input pairs (Slinko et al. 2019, the tables' rows), without the solver baseline
PAPER_MODELS = (
    ("gated", "flow"),
    ("gated", "flow_disparity"),
    ("gated", "motion_maps"),
    ("gated", "motion_maps_4"),
    ("plain", "flow"),
    ("plain", "flow_disparity"),
    ("plain", "motion_maps"),
    ("plain", "motion_maps_4"),
    ("lsvo", "flow"),
    ("3dflow", "flow_depth_flow"),
    ("rtn", "rgbd"),
)

#: the intrinsics of the small rigid scenes: 32 x 24 pixels, principal point at the centre
SCENE_CAMERA = ((40.0, 0.0, 15.5), (0.0, 42.0, 11.5), (0.0, 0.0, 1.0))


def rigid_scene(poses: torch.Tensor, height: int = 24, width: int = 32, seed: int = 0, noise: float = 0.0):
    """Exact flow of a random depth (2-5 m) under the 6-DoF ``poses``, float64.

    Args:
        poses: (B, 6) float64 camera motions (t_x, t_y, t_z, r_x, r_y, r_z).
        height, width: image size.
        seed: the generator of the depth (and then of the noise).
        noise: standard deviation (pixels) of Gaussian noise added to the flow.

    Returns:
        ``(flow, depth, camera_matrix, valid, T_rel)``: (B, 2, H, W), (B, 1, H, W), (B, 3, 3), the rigid
        flow's (B, 1, H, W) validity and the (B, 4, 4) poses.
    """
    generator = torch.Generator().manual_seed(seed)
    batch = poses.shape[0]
    camera_matrix = torch.tensor(SCENE_CAMERA, dtype=torch.float64).expand(batch, 3, 3).clone()
    depth = 2.0 + 3.0 * torch.rand(batch, 1, height, width, generator=generator, dtype=torch.float64)
    T_rel = pose_from_vector(poses)
    flow, valid = rigid_flow(depth, T_rel, camera_matrix)
    if noise:
        flow = flow + noise * torch.randn(flow.shape, generator=generator, dtype=torch.float64)
    return flow, depth, camera_matrix, valid, T_rel


def rot_y(angle: float) -> np.ndarray:
    """Rotation by ``angle`` about the y axis (down; KITTI's yaw), float64 (3, 3)."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(angle: float) -> np.ndarray:
    """Rotation by ``angle`` about the z axis (the optical axis), float64 (3, 3)."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
