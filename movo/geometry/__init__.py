"""Differentiable geometry of movo: camera, poses, rigid flow and the scene motion decomposition.

Pure tensor ops (no file I/O, no Lightning); conventions in docs/conventions.md and docs/geometry.md.
"""

from movo.geometry.camera import (
    disparity_from_depth,
    from_paper_intrinsics,
    normalized_grid,
    pixel_grid,
    project_points,
    resize_camera_matrix,
    to_paper_intrinsics,
    unproject_depth,
    valid_depth,
)
from movo.geometry.direct import RGBDAlignment, align_rgbd, rgbd_residuals
from movo.geometry.flow import depth_flow, rigid_flow, warp_by_flow
from movo.geometry.least_squares import LeastSquaresSolver
from movo.geometry.motion_maps import (
    MOTION_MAP_CHANNELS,
    PAPER_4_CHANNELS,
    MotionMapLayer,
    motion_maps,
    resolve_channels,
    to_paper_convention,
)
from movo.geometry.pose import (
    accumulate_poses,
    compose_poses,
    euler_to_matrix,
    inverse_pose,
    matrix_to_euler,
    pose_from_vector,
    pose_to_vector,
    relative_pose,
)
from movo.geometry.pose_solver import solve_pose

__all__ = [
    "LeastSquaresSolver",
    "MOTION_MAP_CHANNELS",
    "PAPER_4_CHANNELS",
    "MotionMapLayer",
    "RGBDAlignment",
    "accumulate_poses",
    "align_rgbd",
    "compose_poses",
    "depth_flow",
    "disparity_from_depth",
    "euler_to_matrix",
    "from_paper_intrinsics",
    "inverse_pose",
    "matrix_to_euler",
    "motion_maps",
    "normalized_grid",
    "pixel_grid",
    "pose_from_vector",
    "pose_to_vector",
    "project_points",
    "relative_pose",
    "resize_camera_matrix",
    "rgbd_residuals",
    "resolve_channels",
    "rigid_flow",
    "solve_pose",
    "to_paper_convention",
    "to_paper_intrinsics",
    "unproject_depth",
    "valid_depth",
    "warp_by_flow",
]
