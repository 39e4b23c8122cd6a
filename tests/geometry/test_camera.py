"""Tests of movo.geometry.camera: grids, intrinsics rescaling and conversion, (un)projection."""

from __future__ import annotations

import pytest
import torch

from movo.geometry import (
    from_paper_intrinsics,
    motion_maps,
    normalized_grid,
    pixel_grid,
    project_points,
    resize_camera_matrix,
    rigid_flow,
    to_paper_intrinsics,
    unproject_depth,
    valid_depth,
)
from movo.testing import assert_close, gradcheck


def _camera(fx=120.0, fy=110.0, cx=15.3, cy=9.7, dtype=torch.float64, batch=1):
    K = torch.tensor([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]], dtype=dtype)
    return K.expand(batch, 3, 3).clone()


def test_convention_pixel_grid_is_column_row_at_integer_centres():
    grid = pixel_grid(3, 4, dtype=torch.float64)
    assert grid.shape == (1, 3, 4, 2)
    assert grid[0, 2, 3].tolist() == [3.0, 2.0]
    assert grid[0, 0, 0].tolist() == [0.0, 0.0]
    assert grid[0, 1, :, 0].tolist() == [0.0, 1.0, 2.0, 3.0]


def test_convention_normalized_grid_hand_values(dtype):
    K = _camera(fx=2.0, fy=4.0, cx=1.0, cy=2.0, dtype=dtype)
    grid = normalized_grid(3, 4, K)
    assert grid.shape == (1, 3, 4, 2) and grid.dtype == dtype
    assert_close(grid[0, 0, 3], torch.tensor([1.0, -0.5]))
    assert_close(grid[0, 2, 1], torch.tensor([0.0, 0.0]))  # the principal point


def test_convention_resize_pixel_centre_rule():
    K = _camera(fx=100.0, fy=80.0, cx=49.5, cy=24.5)
    resized = resize_camera_matrix(K, 0.5, 0.25)
    assert_close(resized[0, 0], torch.tensor([50.0, 0.0, 24.5]))  # (49.5 + 0.5) * 0.5 - 0.5
    assert_close(resized[0, 1], torch.tensor([0.0, 20.0, 5.75]))  # (24.5 + 0.5) * 0.25 - 0.5
    assert_close(resized[0, 2], torch.tensor([0.0, 0.0, 1.0]))


def test_convention_resize_moves_projections_like_pixels():
    # A 3D point projects with the new K exactly where the resize rule u -> (u + 0.5) s - 0.5 sends its pixel.
    K = _camera()
    points = torch.tensor([[0.3, -0.2, 4.0], [-1.0, 0.5, 9.0]], dtype=torch.float64)
    sx, sy = 0.37, 1.6
    uv = (K[0] @ points.T).T
    uv = uv[:, :2] / uv[:, 2:]
    uv_resized = (resize_camera_matrix(K, sx, sy)[0] @ points.T).T
    uv_resized = uv_resized[:, :2] / uv_resized[:, 2:]
    scale = torch.tensor([sx, sy], dtype=torch.float64)
    assert_close(uv_resized, (uv + 0.5) * scale - 0.5)


def test_resize_round_trip_and_per_batch_scale():
    K = _camera(batch=2)
    scales = torch.tensor([0.5, 2.0], dtype=torch.float64)
    resized = resize_camera_matrix(K, scales, 3.0)
    assert_close(resize_camera_matrix(resized, 1 / scales, 1 / 3.0), K)
    assert_close(resized[1, 0, 0], torch.tensor(240.0, dtype=torch.float64))


def test_convention_paper_intrinsics_kitti():
    # KITTI 00-02 (P2 of calib.txt), 1241 x 376: docs/conventions.md quotes fx/W = 0.5792, fy/H = 1.9119.
    K = _camera(fx=718.856, fy=718.856, cx=607.1928, cy=185.2157)
    params = to_paper_intrinsics(K, (376, 1241))
    assert abs(params[0, 0].item() - 0.5792) < 1e-4
    assert abs(params[0, 1].item() - 1.9119) < 1e-4
    assert_close(params[0, 2:], torch.tensor([607.1928 / 1241, 185.2157 / 376], dtype=torch.float64))
    assert_close(from_paper_intrinsics(params, (376, 1241)), K)


def test_unproject_project_round_trip(dtype):
    K = _camera(dtype=dtype, batch=2)
    depth = torch.rand(2, 1, 6, 9, generator=torch.Generator().manual_seed(0), dtype=torch.float64) * 79 + 1
    points, valid = unproject_depth(depth.to(dtype), K)
    assert points.shape == (2, 3, 6, 9) and valid.all()
    assert_close(points[:, 2:], depth.to(dtype))
    pixels, valid_p = project_points(points, K)
    assert valid_p.all()
    assert_close(pixels, pixel_grid(6, 9, dtype=dtype).permute(0, 3, 1, 2).expand(2, 2, 6, 9), atol=1e-3)


def test_convention_unproject_hand_value():
    K = _camera(fx=100.0, fy=50.0, cx=1.0, cy=2.0)
    depth = torch.full((1, 1, 3, 4), 2.0, dtype=torch.float64)
    points, _ = unproject_depth(depth, K)
    assert_close(points[0, :, 0, 3], torch.tensor([2.0 * 2 / 100, 2.0 * -2 / 50, 2.0], dtype=torch.float64))


def test_convention_invalid_depth_and_points_behind():
    K = _camera()
    depth = torch.tensor([[[[1.0, 0.0, -3.0, float("nan"), float("inf")]]]], dtype=torch.float64)
    depth.requires_grad_(True)
    points, valid = unproject_depth(depth, K)
    assert valid.flatten().tolist() == [True, False, False, False, False]
    assert torch.isfinite(points).all() and (points[..., 1:] == 0).all()
    points.sum().backward()
    assert torch.isfinite(depth.grad).all() and (depth.grad[..., 1:] == 0).all()

    behind = torch.tensor([0.0, 0.0, -1.0, 1.0, 2.0, 0.0, 0.0, 0.0, 5.0], dtype=torch.float64)
    behind = behind.view(3, 3).T.reshape(1, 3, 1, 3).requires_grad_(True)  # points (0,0,-1), (1,0,0), (2,0,5)
    pixels, valid = project_points(behind, K)
    assert valid.flatten().tolist() == [False, False, True]
    assert torch.isfinite(pixels).all()
    pixels.sum().backward()
    assert torch.isfinite(behind.grad).all()


def test_half_precision_inputs_computed_in_float32():
    K = _camera(dtype=torch.float32)
    depth = torch.full((1, 1, 4, 300), 7.0, dtype=torch.float16)
    points, valid = unproject_depth(depth, K)
    assert valid.all() and torch.isfinite(points).all()


def test_gradcheck_unproject_and_project():
    K = _camera()
    depth = torch.rand(1, 1, 3, 4, dtype=torch.float64) * 5 + 1
    assert gradcheck(lambda d, k: unproject_depth(d, k)[0], (depth, K))
    points = unproject_depth(depth, K)[0]
    assert gradcheck(lambda p, k: project_points(p, k)[0], (points, K))


def test_exception_bad_inputs_name_the_argument():
    K = _camera()
    with pytest.raises(ValueError, match="depth"):
        unproject_depth(torch.ones(1, 3, 3), K)
    with pytest.raises(ValueError, match="camera_matrix"):
        unproject_depth(torch.ones(1, 1, 3, 3), K[0])
    with pytest.raises(ValueError, match="camera_matrix"):
        unproject_depth(torch.ones(2, 1, 3, 3), K)
    with pytest.raises(TypeError, match="depth"):
        unproject_depth(torch.ones(1, 1, 3, 3, dtype=torch.int32), K)
    with pytest.raises(ValueError, match="points"):
        project_points(torch.ones(1, 2, 3, 3), K)
    with pytest.raises(ValueError, match="scale_x"):
        resize_camera_matrix(K, -1.0, 1.0)
    with pytest.raises(ValueError, match="image_size"):
        to_paper_intrinsics(K, (376,))
    with pytest.raises(ValueError, match="height"):
        pixel_grid(0, 3)


def _K(fx=100.0, fy=90.0, cx=2.0, cy=1.5, skew=0.0, lower=0.0, last=(0.0, 0.0, 1.0)):
    return torch.tensor([[[fx, skew, cx], [lower, fy, cy], list(last)]], dtype=torch.float64)


@pytest.mark.parametrize(
    ("K", "message"),
    [
        (_K(cx=float("nan")), "finite"),  # a NaN principal point used to invalidate every pixel silently
        (_K(fy=float("inf")), "finite"),
        (_K(last=(0.0, float("nan"), 1.0)), "finite"),
        (_K(fx=0.0), "fx and fy"),
        (_K(fy=-90.0), "fx and fy"),
        (_K(fx=9e-4, cx=0.0, cy=0.0), "fx and fy"),  # below the 1e-3 px bound
        (_K(skew=0.5), "zero skew"),
        (_K(lower=1.0), "zero skew"),
        (_K(last=(0.0, 0.0, 2.0)), "last row"),
        (_K(last=(1e-3, 0.0, 1.0)), "last row"),
        (_K(fx=1.0, cx=2e6), "focal lengths from the principal point"),
        (_K(fy=1e-3, cy=1e3 + 1.0), "focal lengths from the principal point"),
    ],
)
def test_exception_camera_matrix_outside_the_policy(K, message):
    """Every op that uses K rejects matrices outside the documented policy, naming ``camera_matrix``."""
    depth = torch.ones(1, 1, 4, 5, dtype=torch.float64)
    calls = [
        lambda: unproject_depth(depth, K),
        lambda: normalized_grid(4, 5, K),
        lambda: rigid_flow(depth, torch.eye(4, dtype=torch.float64)[None], K),
        lambda: motion_maps(torch.zeros(1, 2, 4, 5, dtype=torch.float64), depth, K),
    ]
    if "principal point" not in message:  # project_points has no image to check the reach of
        calls.append(lambda: project_points(torch.ones(1, 3, 4, 5, dtype=torch.float64), K))
    for call in calls:
        with pytest.raises(ValueError, match=f"camera_matrix.*{message}"):
            call()


def test_camera_matrix_policy_boundaries_are_accepted():
    depth = torch.ones(1, 1, 4, 5, dtype=torch.float64)
    for K in (
        _K(fx=1e-3, fy=1e-3, cx=2.0, cy=1.5),  # the smallest focal length, pixels 2e3 focal lengths out
        _K(skew=100.0 * 1e-6, lower=90.0 * 1e-6),  # zero skew up to rounding (1e-5 of the focal length)
        _K(last=(1e-6, -1e-6, 1.0 + 1e-6)),
        _K(fx=1.0, cx=1e6),  # the principal point 1e6 focal lengths from pixel 0
    ):
        points, valid = unproject_depth(depth, K)
        assert valid.all() and torch.isfinite(points).all()
        assert torch.isfinite(motion_maps(torch.ones(1, 2, 4, 5, dtype=torch.float64), depth, K)).all()


def test_valid_depth_bounds():
    depth = torch.tensor([1e-30, 1.0, 1e10, 1.000001e10, 1e30, 0.0, -1.0, float("nan"), float("inf")])
    expected = torch.tensor([True, True, True, False, False, False, False, False, False])
    assert (valid_depth(depth) == expected).all()
    assert (valid_depth(depth.float()) == expected).all()
