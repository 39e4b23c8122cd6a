"""Camera poses: Euler angles <-> rotation matrices, 6-DoF vectors <-> 4x4 transforms, trajectories.

Conventions (docs/conventions.md): poses are 4x4 homogeneous camera-to-world ``T_w_c``; ``T_a_b`` maps points
of frame ``b`` into frame ``a``; the relative motion of a pair is ``T_rel = inv(T_w_t) @ T_w_t+1``; the 6-DoF
vector is ``(t_x, t_y, t_z, r_x, r_y, r_z)`` in metres and radians with ``R = Rz(r_z) @ Ry(r_y) @ Rx(r_x)``.
Every op accepts any number of leading batch dimensions.
"""

from __future__ import annotations

import torch
from kornia.geometry.conversions import euler_from_quaternion, rotation_matrix_to_quaternion
from kornia.geometry.linalg import compose_transformations

from movo.geometry._checks import check_same_device, check_shape, check_tensor

__all__ = [
    "euler_to_matrix",
    "matrix_to_euler",
    "pose_from_vector",
    "pose_to_vector",
    "inverse_pose",
    "compose_poses",
    "relative_pose",
    "accumulate_poses",
]


def euler_to_matrix(angles: torch.Tensor) -> torch.Tensor:
    r"""Rotation matrices of Euler angles, ``R = Rz(r_z) @ Ry(r_y) @ Rx(r_x)``.

    Kornia has no direct Euler -> matrix op (only through quaternions); the closed-form product below is
    exact to rounding and cheaper, so it is written out here.

    .. math::
        R = \begin{bmatrix}
        c_z c_y & c_z s_y s_x - s_z c_x & c_z s_y c_x + s_z s_x \\
        s_z c_y & s_z s_y s_x + c_z c_x & s_z s_y c_x - c_z s_x \\
        -s_y & c_y s_x & c_y c_x \end{bmatrix}

    Convention:
        - angles in radians, about the camera axes x (right), y (down), z (forward); extrinsic X-Y-Z
          (equivalently intrinsic Z-Y'-X''), the order of the 6-DoF vector and of Kornia's
          ``quaternion_from_euler``.

    Args:
        angles: ``(..., 3)`` angles ``(r_x, r_y, r_z)``.

    Returns:
        ``(..., 3, 3)`` rotation matrices, dtype and device of ``angles``.

    Example:
        >>> R = euler_to_matrix(torch.tensor([0.0, 0.0, torch.pi / 2]))
        >>> torch.allclose(R, torch.tensor([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]), atol=1e-6)
        True
    """
    check_tensor(angles, "angles")
    check_shape(angles, "angles", ["...", 3])
    rx, ry, rz = angles.unbind(-1)
    sx, cx = rx.sin(), rx.cos()
    sy, cy = ry.sin(), ry.cos()
    sz, cz = rz.sin(), rz.cos()
    rows = (
        (cz * cy, cz * sy * sx - sz * cx, cz * sy * cx + sz * sx),
        (sz * cy, sz * sy * sx + cz * cx, sz * sy * cx - cz * sx),
        (-sy, cy * sx, cy * cx),
    )
    return torch.stack([torch.stack(row, dim=-1) for row in rows], dim=-2)  # ... x 3 x 3


def matrix_to_euler(rotation: torch.Tensor) -> torch.Tensor:
    r"""Euler angles ``(r_x, r_y, r_z)`` of rotation matrices, the inverse of :func:`euler_to_matrix`.

    Goes through Kornia's ``rotation_matrix_to_quaternion`` and ``euler_from_quaternion``, which handle
    gimbal lock with finite values and gradients.

    Convention:
        - ``r_x, r_z`` in :math:`[-\pi, \pi]`, ``r_y`` in :math:`[-\pi/2, \pi/2]`; inside those ranges
          and away from gimbal lock (:math:`|r_y| = \pi/2`) the round trip returns the input angles.
        - at gimbal lock only ``r_z - r_x`` (or ``r_z + r_x``) is determined: ``r_x`` is returned as 0 and the
          combination goes to ``r_z``, which still reproduces the rotation.

    Args:
        rotation: ``(..., 3, 3)`` rotation matrices.

    Returns:
        ``(..., 3)`` angles in radians.

    Example:
        >>> angles = torch.tensor([0.1, -0.2, 0.3], dtype=torch.float64)
        >>> matrix_to_euler(euler_to_matrix(angles))
        tensor([ 0.1000, -0.2000,  0.3000], dtype=torch.float64)
    """
    check_tensor(rotation, "rotation")
    check_shape(rotation, "rotation", ["...", 3, 3])
    quaternion = rotation_matrix_to_quaternion(rotation)  # ... x 4, (w, x, y, z)
    roll, pitch, yaw = euler_from_quaternion(*quaternion.unbind(-1))
    return torch.stack((roll, pitch, yaw), dim=-1)


def pose_from_vector(vector: torch.Tensor) -> torch.Tensor:
    """4x4 transforms of 6-DoF vectors ``(t_x, t_y, t_z, r_x, r_y, r_z)``.

    Convention:
        - ``T = [[R, t], [0, 1]]`` with ``R = euler_to_matrix(r)``; metres and radians.

    Args:
        vector: ``(..., 6)``.

    Returns:
        ``(..., 4, 4)`` homogeneous transforms.

    Example:
        >>> pose_from_vector(torch.tensor([1.0, 2.0, 3.0, 0.0, 0.0, 0.0]))[:3, 3]
        tensor([1., 2., 3.])
    """
    check_tensor(vector, "vector")
    check_shape(vector, "vector", ["...", 6])
    rotation = euler_to_matrix(vector[..., 3:])
    top = torch.cat((rotation, vector[..., :3, None]), dim=-1)  # ... x 3 x 4
    bottom = torch.zeros_like(top[..., :1, :])
    bottom[..., 0, 3] = 1.0
    return torch.cat((top, bottom), dim=-2)  # ... x 4 x 4


def pose_to_vector(transform: torch.Tensor) -> torch.Tensor:
    """6-DoF vectors ``(t_x, t_y, t_z, r_x, r_y, r_z)`` of 4x4 transforms, the inverse of
    :func:`pose_from_vector`.

    Convention:
        - the angles follow :func:`matrix_to_euler` (ranges, gimbal lock); the last row of ``transform`` is
          not read.

    Args:
        transform: ``(..., 4, 4)``.

    Returns:
        ``(..., 6)``.

    Example:
        >>> v = torch.tensor([0.5, -0.1, 1.2, 0.01, 0.02, -0.03], dtype=torch.float64)
        >>> torch.allclose(pose_to_vector(pose_from_vector(v)), v)
        True
    """
    check_tensor(transform, "transform")
    check_shape(transform, "transform", ["...", 4, 4])
    return torch.cat((transform[..., :3, 3], matrix_to_euler(transform[..., :3, :3])), dim=-1)


def _flatten_poses(transform: torch.Tensor) -> tuple[torch.Tensor, torch.Size]:
    return transform.reshape(-1, 4, 4), transform.shape[:-2]


def inverse_pose(transform: torch.Tensor) -> torch.Tensor:
    r"""Inverse of rigid transforms, ``[R | t]^{-1} = [R^T | -R^T t]`` (Kornia's ``inverse_transformation``).

    Convention:
        - ``inverse_pose(T_a_b) = T_b_a``; the rotation block is assumed orthonormal (it is transposed,
          not inverted).

    Args:
        transform: ``(..., 4, 4)`` rigid transforms.

    Returns:
        ``(..., 4, 4)``.

    Example:
        >>> T = pose_from_vector(torch.tensor([1.0, 0.0, 0.0, 0.0, 0.0, 0.5]))
        >>> torch.allclose(inverse_pose(T) @ T, torch.eye(4), atol=1e-6)
        True
    """
    check_tensor(transform, "transform")
    check_shape(transform, "transform", ["...", 4, 4])
    flat, batch = _flatten_poses(transform)
    # Kornia's formula in three operations (it runs several times per pair in the direct method)
    rotation = flat[:, :3, :3].transpose(1, 2)
    out = torch.zeros_like(flat)
    out[:, :3, :3] = rotation
    out[:, :3, 3:] = torch.matmul(-1 * rotation, flat[:, :3, 3:])
    out[:, 3, 3] = 1.0
    return out.reshape(*batch, 4, 4)


def compose_poses(T_a_b: torch.Tensor, T_b_c: torch.Tensor) -> torch.Tensor:
    """Composition ``T_a_c = T_a_b @ T_b_c`` of rigid transforms (Kornia's ``compose_transformations``).

    Convention:
        - frame names chain as in docs/conventions.md: ``T_a_b`` maps points of ``b`` into ``a``.
        - leading dimensions broadcast.

    Args:
        T_a_b: ``(..., 4, 4)``.
        T_b_c: ``(..., 4, 4)``.

    Returns:
        ``(..., 4, 4)`` with the broadcast leading shape.

    Example:
        >>> T = pose_from_vector(torch.tensor([1.0, 0.0, 0.0, 0.0, 0.0, 0.0]))
        >>> compose_poses(T, T)[:3, 3]
        tensor([2., 0., 0.])
    """
    check_tensor(T_a_b, "T_a_b")
    check_tensor(T_b_c, "T_b_c")
    check_shape(T_a_b, "T_a_b", ["...", 4, 4])
    check_shape(T_b_c, "T_b_c", ["...", 4, 4])
    check_same_device(T_a_b=T_a_b, T_b_c=T_b_c)
    try:
        batch = torch.broadcast_shapes(T_a_b.shape[:-2], T_b_c.shape[:-2])
    except RuntimeError as err:
        raise ValueError(
            f"T_a_b {tuple(T_a_b.shape)} and T_b_c {tuple(T_b_c.shape)} have incompatible batch shapes"
        ) from err
    dtype = torch.promote_types(T_a_b.dtype, T_b_c.dtype)
    a = T_a_b.to(dtype).expand(*batch, 4, 4).reshape(-1, 4, 4)
    b = T_b_c.to(dtype).expand(*batch, 4, 4).reshape(-1, 4, 4)
    return compose_transformations(a, b).reshape(*batch, 4, 4)


def relative_pose(T_w_a: torch.Tensor, T_w_b: torch.Tensor) -> torch.Tensor:
    """Pose of camera ``b`` in camera ``a``: ``T_a_b = inv(T_w_a) @ T_w_b``.

    Convention:
        - with ``T_w_a = T_w_t`` and ``T_w_b = T_w_t+1`` this is the ``T_rel`` of the pair (t, t+1)
          (docs/conventions.md).

    Args:
        T_w_a: ``(..., 4, 4)`` camera-to-world poses.
        T_w_b: ``(..., 4, 4)`` camera-to-world poses.

    Returns:
        ``(..., 4, 4)``.

    Example:
        >>> T_w_a = pose_from_vector(torch.tensor([0.0, 0.0, 1.0, 0.0, 0.0, 0.0]))
        >>> T_w_b = pose_from_vector(torch.tensor([0.0, 0.0, 3.0, 0.0, 0.0, 0.0]))
        >>> relative_pose(T_w_a, T_w_b)[:3, 3]
        tensor([0., 0., 2.])
    """
    check_tensor(T_w_a, "T_w_a")
    check_shape(T_w_a, "T_w_a", ["...", 4, 4])
    return compose_poses(inverse_pose(T_w_a), T_w_b)


def accumulate_poses(T_rel: torch.Tensor) -> torch.Tensor:
    """Trajectory of relative motions by right-multiplication from the identity.

    ``T_0 = I`` and ``T_k+1 = T_k @ T_rel[k]``; the inverse of chaining :func:`relative_pose` over consecutive
    frames of a trajectory that starts at the identity.

    Convention:
        - ``T_rel[..., k, :, :]`` is the pose of camera k+1 in camera k; the result holds camera-to-world
          poses ``T_w_k`` with the world frame = camera 0.
        - drift grows with N in float32; chain long trajectories in float64.

    Args:
        T_rel: ``(..., N, 4, 4)`` relative motions, N >= 0.

    Returns:
        ``(..., N + 1, 4, 4)``.

    Example:
        >>> step = pose_from_vector(torch.tensor([0.0, 0.0, 1.0, 0.0, 0.0, 0.0]))
        >>> accumulate_poses(step.expand(3, 4, 4))[:, 2, 3]
        tensor([0., 1., 2., 3.])
    """
    check_tensor(T_rel, "T_rel")
    check_shape(T_rel, "T_rel", ["...", "N", 4, 4])
    current = torch.eye(4, dtype=T_rel.dtype, device=T_rel.device).expand(*T_rel.shape[:-3], 4, 4)
    poses = [current]
    for k in range(T_rel.shape[-3]):
        current = current @ T_rel[..., k, :, :]
        poses.append(current)
    return torch.stack(poses, dim=-3)
