"""Tests of movo.geometry.pose: Euler order, vector <-> matrix, inverse/compose, trajectories."""

from __future__ import annotations

import math

import kornia
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from movo.geometry import (
    accumulate_poses,
    compose_poses,
    euler_to_matrix,
    inverse_pose,
    matrix_to_euler,
    pose_from_vector,
    pose_to_vector,
    relative_pose,
)
from movo.testing import assert_close, gradcheck
from tests.helpers import rot_z


def _rx(a: float) -> torch.Tensor:
    c, s = math.cos(a), math.sin(a)
    return torch.tensor([[1, 0, 0], [0, c, -s], [0, s, c]], dtype=torch.float64)


def _ry(a: float) -> torch.Tensor:
    c, s = math.cos(a), math.sin(a)
    return torch.tensor([[c, 0, s], [0, 1, 0], [-s, 0, c]], dtype=torch.float64)


def _rz(a: float) -> torch.Tensor:
    return torch.from_numpy(rot_z(a))


def _random_angles(n: int, generator: torch.Generator, pitch_limit: float = 1.4) -> torch.Tensor:
    angles = (torch.rand(n, 3, generator=generator, dtype=torch.float64) * 2 - 1) * math.pi
    angles[:, 1] = (torch.rand(n, generator=generator, dtype=torch.float64) * 2 - 1) * pitch_limit
    return angles


def test_convention_euler_order_is_rz_ry_rx():
    angles = [(0.3, -0.7, 1.1), (0.0, 0.0, 0.5), (-1.2, 0.4, 2.9)]
    for rx, ry, rz in angles:
        expected = _rz(rz) @ _ry(ry) @ _rx(rx)
        actual = euler_to_matrix(torch.tensor([rx, ry, rz], dtype=torch.float64))
        assert_close(actual, expected)


def test_convention_euler_matches_kornia_quaternion_from_euler():
    angles = _random_angles(64, torch.Generator().manual_seed(0))
    q = torch.stack(kornia.geometry.quaternion_from_euler(*angles.unbind(-1)), dim=-1)
    assert_close(
        euler_to_matrix(angles), kornia.geometry.quaternion_to_rotation_matrix(q), atol=1e-12, rtol=0
    )


def test_convention_yaw_about_z_maps_x_axis_to_y_axis():
    rotation = euler_to_matrix(torch.tensor([0.0, 0.0, math.pi / 2], dtype=torch.float64))
    assert_close(rotation @ torch.tensor([1.0, 0.0, 0.0], dtype=torch.float64), torch.tensor([0.0, 1.0, 0.0]))


def test_euler_matrix_is_a_rotation(dtype):
    rotation = euler_to_matrix(_random_angles(32, torch.Generator().manual_seed(1)).to(dtype))
    eye = torch.eye(3, dtype=dtype).expand_as(rotation)
    assert_close(rotation.transpose(-1, -2) @ rotation, eye)
    assert_close(torch.linalg.det(rotation), torch.ones(32, dtype=dtype))


def test_euler_round_trip_away_from_gimbal_lock():
    angles = _random_angles(500, torch.Generator().manual_seed(2))
    assert_close(matrix_to_euler(euler_to_matrix(angles)), angles, atol=1e-12, rtol=0)


def test_euler_any_leading_shape(dtype):
    angles = _random_angles(24, torch.Generator().manual_seed(3)).to(dtype).view(2, 3, 4, 3)
    rotation = euler_to_matrix(angles)
    assert rotation.shape == (2, 3, 4, 3, 3)
    assert_close(matrix_to_euler(rotation), angles, atol=1e-4 if dtype == torch.float32 else 1e-12, rtol=0)
    assert euler_to_matrix(angles[0, 0, 0]).shape == (3, 3)


def test_gimbal_lock_reproduces_rotation_with_finite_gradient():
    angles = torch.tensor([[0.3, math.pi / 2, -0.4], [0.2, -math.pi / 2, 1.0]], dtype=torch.float64)
    rotation = euler_to_matrix(angles).requires_grad_(True)
    back = matrix_to_euler(rotation)
    assert_close(euler_to_matrix(back), rotation.detach(), atol=1e-7, rtol=0)
    back.sum().backward()
    assert torch.isfinite(rotation.grad).all()


def test_pose_from_vector_hand_values():
    vector = torch.tensor([1.0, -2.0, 3.0, 0.0, math.pi / 2, 0.0], dtype=torch.float64)
    T = pose_from_vector(vector)
    expected = torch.tensor(
        [[0.0, 0.0, 1.0, 1.0], [0.0, 1.0, 0.0, -2.0], [-1.0, 0.0, 0.0, 3.0], [0.0, 0.0, 0.0, 1.0]],
        dtype=torch.float64,
    )
    assert_close(T, expected, atol=1e-15, rtol=0)


def test_pose_vector_round_trip(dtype):
    generator = torch.Generator().manual_seed(4)
    vector = torch.cat(
        (
            torch.randn(5, 7, 3, generator=generator, dtype=torch.float64),
            _random_angles(35, generator).view(5, 7, 3),
        ),
        dim=-1,
    ).to(dtype)
    T = pose_from_vector(vector)
    assert T.shape == (5, 7, 4, 4) and T.dtype == dtype
    assert_close(pose_to_vector(T), vector, atol=1e-4 if dtype == torch.float32 else 1e-12, rtol=0)


def test_inverse_and_compose(dtype):
    generator = torch.Generator().manual_seed(5)
    vector = torch.randn(3, 4, 6, generator=generator, dtype=torch.float64).to(dtype)
    T = pose_from_vector(vector)
    eye = torch.eye(4, dtype=dtype).expand_as(T)
    assert_close(compose_poses(inverse_pose(T), T), eye)
    assert_close(compose_poses(T, inverse_pose(T)), eye)
    assert_close(compose_poses(T[:, :1], T), T[:, :1] @ T)  # leading dimensions broadcast
    assert_close(inverse_pose(T), torch.linalg.inv(T))


def test_convention_relative_pose_maps_points_of_next_camera():
    # Camera t at the origin, camera t+1 one metre forward: a world point 5 m ahead is 4 m ahead of t+1.
    T_w_t = torch.eye(4, dtype=torch.float64)
    T_w_next = pose_from_vector(torch.tensor([0.0, 0.0, 1.0, 0.0, 0.0, 0.0], dtype=torch.float64))
    T_rel = relative_pose(T_w_t, T_w_next)
    point_t = torch.tensor([0.0, 0.0, 5.0], dtype=torch.float64)
    point_next = T_rel[:3, :3].T @ (point_t - T_rel[:3, 3])
    assert_close(point_next, torch.tensor([0.0, 0.0, 4.0], dtype=torch.float64))


def test_relative_then_accumulate_returns_trajectory():
    generator = torch.Generator().manual_seed(6)
    T_w_c = pose_from_vector(torch.randn(2, 10, 6, generator=generator, dtype=torch.float64))
    T_rel = relative_pose(T_w_c[:, :-1], T_w_c[:, 1:])
    rebuilt = accumulate_poses(T_rel)
    assert rebuilt.shape == (2, 10, 4, 4)
    expected = inverse_pose(T_w_c[:, :1]) @ T_w_c  # the trajectory re-expressed from its first camera
    assert_close(rebuilt, expected, atol=1e-12, rtol=0)


def test_accumulate_empty_is_identity():
    rebuilt = accumulate_poses(torch.zeros(0, 4, 4))
    assert_close(rebuilt, torch.eye(4)[None])


def test_gradcheck_pose_ops():
    generator = torch.Generator().manual_seed(7)
    vector = torch.randn(3, 6, generator=generator, dtype=torch.float64)
    assert gradcheck(pose_from_vector, (vector,))
    assert gradcheck(euler_to_matrix, (vector[:, 3:] * 0.5,))
    assert gradcheck(lambda v: pose_to_vector(pose_from_vector(v)), (vector * 0.3,))
    assert gradcheck(lambda v: accumulate_poses(pose_from_vector(v)), (vector[None],))


@pytest.mark.parametrize(
    ("op", "bad", "name"),
    [
        (euler_to_matrix, torch.zeros(4), "angles"),
        (matrix_to_euler, torch.zeros(3, 4), "rotation"),
        (pose_from_vector, torch.zeros(2, 5), "vector"),
        (pose_to_vector, torch.zeros(3, 3), "transform"),
        (inverse_pose, torch.zeros(4, 3), "transform"),
        (accumulate_poses, torch.zeros(4, 4), "T_rel"),
    ],
)
def test_exception_wrong_shape_names_argument(op, bad, name):
    with pytest.raises(ValueError, match=name):
        op(bad)


def test_exception_integer_dtype_and_non_tensor():
    with pytest.raises(TypeError, match="angles"):
        euler_to_matrix(torch.zeros(3, dtype=torch.int64))
    with pytest.raises(TypeError, match="vector"):
        pose_from_vector([0.0] * 6)
    with pytest.raises(ValueError, match="T_b_c"):
        compose_poses(torch.eye(4), torch.eye(3))
    with pytest.raises(ValueError, match="batch shapes"):
        compose_poses(torch.eye(4).expand(2, 4, 4), torch.eye(4).expand(3, 4, 4))


@settings(max_examples=40, deadline=None)
@given(
    st.lists(st.floats(-3.1, 3.1), min_size=3, max_size=3),
    st.lists(st.floats(-100, 100), min_size=3, max_size=3),
)
def test_property_vector_round_trip(angles, translation):
    angles[1] = max(-1.5, min(1.5, angles[1]))
    vector = torch.tensor(translation + angles, dtype=torch.float64)
    assert_close(pose_to_vector(pose_from_vector(vector)), vector, atol=1e-9, rtol=0)


def test_non_contiguous_inputs():
    generator = torch.Generator().manual_seed(8)
    vector = 0.3 * torch.randn(6, 5, generator=generator, dtype=torch.float64).T  # (5, 6), non-contiguous
    assert not vector.is_contiguous()
    T = pose_from_vector(vector)
    assert_close(T, pose_from_vector(vector.contiguous()))
    T_nc = T.transpose(0, 1).contiguous().transpose(0, 1)[None].expand(2, 5, 4, 4)
    assert_close(pose_to_vector(T_nc)[1], vector)
    assert_close(inverse_pose(T_nc)[0], inverse_pose(T))
    assert_close(accumulate_poses(T_nc)[0], accumulate_poses(T))
