"""Rotation angles, nearest rotations, quaternions and rigid inverses against hand-worked values."""

from __future__ import annotations

import numpy as np
import pytest

from movo.metrics._se3 import (
    as_poses,
    matrix_to_quaternion,
    nearest_rotation,
    quaternion_to_matrix,
    rigid_inverse,
    rotation_angle,
)
from tests.helpers import rot_z


def random_rotations(n: int, seed: int = 0) -> np.ndarray:
    q = np.random.default_rng(seed).normal(size=(n, 4))
    return quaternion_to_matrix(q)


@pytest.mark.parametrize("method", ["arccos", "log"])
def test_convention_rotation_angle_hand_values(method):
    angles = np.array([0.0, 1e-3, 0.5, np.pi / 2, 3.0])
    got = rotation_angle(np.stack([rot_z(a) for a in angles]), method)
    np.testing.assert_allclose(got, angles, rtol=1e-9, atol=1e-12 if method == "log" else 1e-7)


def test_convention_rotation_angle_arccos_is_clamped():
    # a trace slightly above 3 (rounding) must give 0, not NaN
    assert rotation_angle(np.eye(3) * (1 + 1e-12), "arccos") == 0.0
    assert rotation_angle(np.diag([-1.0 - 1e-12, -1.0, 1.0]), "arccos") == pytest.approx(np.pi)


def test_convention_rotation_angle_log_accurate_for_small_angles():
    # arccos loses half the digits at 1e-7 rad; the log formula keeps them
    got = rotation_angle(rot_z(1e-7)[None], "log")[0]
    assert got == pytest.approx(1e-7, rel=1e-9)


def test_convention_rotation_angle_log_sees_nearest_rotation():
    r = rot_z(0.01) * np.array([1.0, 1.0 + 2e-7, 1.0 - 1e-7])[:, None]  # off orthonormal by 2e-7
    assert rotation_angle(r, "log") == pytest.approx(rotation_angle(nearest_rotation(r), "log"), abs=1e-15)


def test_rotation_angle_rejects_unknown_method():
    with pytest.raises(ValueError, match="method"):
        rotation_angle(np.eye(3), "euler")


def test_nearest_rotation_is_orthonormal_and_idempotent():
    r = random_rotations(20)
    noisy = r + 1e-3 * np.random.default_rng(1).normal(size=r.shape)
    nearest = nearest_rotation(noisy)
    np.testing.assert_allclose(
        np.swapaxes(nearest, 1, 2) @ nearest, np.broadcast_to(np.eye(3), r.shape), atol=1e-14
    )
    np.testing.assert_allclose(np.linalg.det(nearest), 1.0, atol=1e-14)
    np.testing.assert_allclose(nearest_rotation(r), r, atol=1e-14)


def test_quaternion_round_trip_and_hand_value():
    # 90 degrees about z: (x, y, z, w) = (0, 0, sin 45, cos 45)
    q = np.array([0.0, 0.0, np.sqrt(0.5), np.sqrt(0.5)])
    np.testing.assert_allclose(quaternion_to_matrix(q), rot_z(np.pi / 2), atol=1e-15)
    r = random_rotations(50, seed=3)
    q = matrix_to_quaternion(r)
    assert (q[:, 3] >= 0).all()
    np.testing.assert_allclose(quaternion_to_matrix(q), r, atol=1e-14)
    # every branch of Shepperd's method: rotations by pi about each axis and the identity
    for m in [np.eye(3), np.diag([1.0, -1, -1]), np.diag([-1.0, 1, -1]), np.diag([-1.0, -1, 1])]:
        np.testing.assert_allclose(quaternion_to_matrix(matrix_to_quaternion(m)), m, atol=1e-15)


def test_rigid_inverse_is_inverse_for_rigid_poses():
    t = np.zeros((10, 4, 4))
    t[:, :3, :3] = random_rotations(10)
    t[:, :3, 3] = np.random.default_rng(0).normal(size=(10, 3))
    t[:, 3, 3] = 1
    np.testing.assert_allclose(rigid_inverse(t) @ t, np.broadcast_to(np.eye(4), t.shape), atol=1e-14)


def test_as_poses_accepts_torch_and_3x4_and_rejects_bad_input():
    torch = pytest.importorskip("torch")
    poses = as_poses(torch.eye(4, dtype=torch.float32)[None].repeat(2, 1, 1))
    assert poses.dtype == np.float64 and poses.shape == (2, 4, 4)
    np.testing.assert_array_equal(as_poses(np.eye(4)[None, :3]), np.eye(4)[None])
    with pytest.raises(ValueError, match="gt must have shape"):
        as_poses(np.eye(4), "gt")
    with pytest.raises(ValueError, match="empty"):
        as_poses(np.zeros((0, 4, 4)))
    bad = np.eye(4)[None].repeat(3, 0)
    bad[2, 0, 3] = np.nan
    with pytest.raises(ValueError, match=r"pred\[2\] has non-finite"):
        as_poses(bad, "pred")


def test_nearest_rotation_equals_the_svd_polar_factor_for_any_matrix():
    # Newton's polar iteration for det > 0, the SVD (with the sign fix) otherwise
    m = np.random.default_rng(2).normal(size=(200, 3, 3))
    u, _, vt = np.linalg.svd(m)
    sign = np.where(np.linalg.det(u @ vt) < 0, -1.0, 1.0)
    u[..., :, 2] *= sign[..., None]
    np.testing.assert_allclose(nearest_rotation(m), u @ vt, atol=1e-13)
    assert nearest_rotation(np.eye(3)).shape == (3, 3)
