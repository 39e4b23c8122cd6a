"""Tests of movo.geometry.flow: rigid_flow against hand values and a per-point transcription; warping."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from movo.geometry import pose_from_vector, project_points, rigid_flow, unproject_depth, warp_by_flow
from movo.testing import assert_close, gradcheck


def _camera(fx=120.0, fy=110.0, cx=15.3, cy=9.7, dtype=torch.float64, batch=1):
    K = torch.tensor([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]], dtype=dtype)
    return K.expand(batch, 3, 3).clone()


def _reference_rigid_flow(
    depth: np.ndarray, T_rel: np.ndarray, K: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Point-by-point transcription: back-project, move into camera t+1, project."""
    height, width = depth.shape
    flow = np.zeros((2, height, width))
    valid = np.zeros((height, width), dtype=bool)
    R, t = T_rel[:3, :3], T_rel[:3, 3]
    K_inv = np.linalg.inv(K)
    for v in range(height):
        for u in range(width):
            d = depth[v, u]
            if not (np.isfinite(d) and d > 0):
                continue
            P = d * (K_inv @ np.array([u, v, 1.0]))
            Q = R.T @ (P - t)
            if Q[2] <= 1e-6:
                continue
            q = K @ (Q / Q[2])
            flow[:, v, u] = q[0] - u, q[1] - v
            valid[v, u] = True
    return flow, valid


def test_identity_motion_gives_zero_flow(dtype, device):
    depth = torch.rand(2, 1, 5, 7, dtype=dtype, device=device) * 10 + 1
    eye = torch.eye(4, dtype=dtype, device=device).expand(2, 4, 4)
    flow, valid = rigid_flow(depth, eye, _camera(dtype=dtype, batch=2).to(device))
    assert flow.shape == (2, 2, 5, 7) and flow.dtype == dtype and flow.device == device and valid.all()
    assert_close(flow, torch.zeros_like(flow), atol=1e-3 if dtype == torch.float32 else 1e-9, rtol=0)


def test_convention_sideways_motion_hand_value():
    # Camera moves +0.25 m along x (right): every point at depth 4 moves left by fx * 0.25 / 4 pixels.
    T_rel = pose_from_vector(torch.tensor([0.25, 0.0, 0.0, 0.0, 0.0, 0.0], dtype=torch.float64))[None]
    flow, valid = rigid_flow(torch.full((1, 1, 4, 6), 4.0, dtype=torch.float64), T_rel, _camera())
    assert valid.all()
    assert_close(flow[:, 0], torch.full((1, 4, 6), -120.0 * 0.25 / 4, dtype=torch.float64))
    assert_close(flow[:, 1], torch.zeros(1, 4, 6, dtype=torch.float64))


def test_convention_forward_motion_expands_from_principal_point():
    K = _camera(cx=3.0, cy=2.0)
    T_rel = pose_from_vector(torch.tensor([0.0, 0.0, 1.0, 0.0, 0.0, 0.0], dtype=torch.float64))[None]
    flow, _ = rigid_flow(torch.full((1, 1, 5, 7), 5.0, dtype=torch.float64), T_rel, K)
    assert_close(flow[0, :, 2, 3], torch.zeros(2, dtype=torch.float64))
    # u' - cx = (u - cx) * 5 / 4 for a fronto-parallel plane 5 m away after 1 m forward.
    assert_close(flow[0, 0, 2, 6], torch.tensor((6 - 3.0) * 0.25, dtype=torch.float64))
    assert flow[0, 0, 2, 0] < 0 and flow[0, 1, 0, 3] < 0


def test_rigid_flow_matches_point_by_point_projection(device):
    generator = torch.Generator().manual_seed(0)
    depth = torch.rand(2, 1, 6, 8, generator=generator, dtype=torch.float64) * 79 + 1
    depth[0, 0, 1, 2] = 0.0
    depth[1, 0, 3, 3] = float("nan")
    vector = torch.randn(2, 6, generator=generator, dtype=torch.float64) * torch.tensor(
        [0.5, 0.2, 1.0, 0.05, 0.1, 0.05], dtype=torch.float64
    )
    T_rel = pose_from_vector(vector)
    K = torch.stack((_camera()[0], _camera(fx=300.0, fy=280.0, cx=4.1, cy=2.2)[0]))
    flow, valid = rigid_flow(depth.to(device), T_rel.to(device), K.to(device))
    flow, valid = flow.cpu(), valid.cpu()
    for b in range(2):
        expected_flow, expected_valid = _reference_rigid_flow(
            depth[b, 0].numpy(), T_rel[b].numpy(), K[b].numpy()
        )
        assert (valid[b, 0].numpy() == expected_valid).all()
        assert_close(flow[b], torch.from_numpy(expected_flow))


def test_convention_points_behind_next_camera_are_invalid():
    depth = torch.tensor([[[[2.0, 10.0]]]], dtype=torch.float64)
    T_rel = pose_from_vector(torch.tensor([0.0, 0.0, 5.0, 0.0, 0.0, 0.0], dtype=torch.float64))[None]
    flow, valid = rigid_flow(depth, T_rel, _camera())
    assert valid.flatten().tolist() == [False, True]
    assert flow[0, :, 0, 0].tolist() == [0.0, 0.0]


def test_finite_gradients_with_invalid_depth():
    depth = torch.tensor([[[[3.0, 0.0, float("nan"), float("inf"), -1.0]]]], dtype=torch.float32)
    depth.requires_grad_(True)
    T_rel = pose_from_vector(torch.tensor([0.1, 0.0, 0.3, 0.01, 0.02, 0.0]))[None].requires_grad_(True)
    flow, valid = rigid_flow(depth, T_rel, _camera(dtype=torch.float32))
    flow.sum().backward()
    assert (
        torch.isfinite(flow).all() and torch.isfinite(depth.grad).all() and torch.isfinite(T_rel.grad).all()
    )
    assert valid.flatten().tolist() == [True, False, False, False, False]


def test_gradcheck_rigid_flow():
    depth = torch.rand(1, 1, 3, 4, dtype=torch.float64) * 10 + 1
    vector = torch.tensor([[0.2, -0.1, 0.5, 0.02, -0.03, 0.01]], dtype=torch.float64)
    assert gradcheck(lambda d, v: rigid_flow(d, pose_from_vector(v), _camera())[0], (depth, vector))


def test_warp_by_flow_undoes_rigid_motion_on_a_smooth_image():
    # Frame t+1 is a smooth function of its pixel; frame t is the same function at p + flow(p).
    K = _camera(fx=60.0, fy=60.0, cx=16.0, cy=12.0)
    T_rel = pose_from_vector(torch.tensor([0.1, 0.05, 0.2, 0.0, 0.01, 0.0], dtype=torch.float64))[None]
    flow, valid = rigid_flow(torch.full((1, 1, 24, 32), 6.0, dtype=torch.float64), T_rel, K)
    v, u = torch.meshgrid(torch.arange(24.0), torch.arange(32.0), indexing="ij")

    def texture(u, v):
        return torch.sin(0.2 * u) * torch.cos(0.15 * v)

    image_next = texture(u, v).to(torch.float64)[None, None]
    image = texture(u + flow[0, 0], v + flow[0, 1])[None, None]
    warped = warp_by_flow(image_next, flow)
    inside = (u + flow[0, 0] >= 0) & (u + flow[0, 0] <= 31) & (v + flow[0, 1] >= 0) & (v + flow[0, 1] <= 23)
    error = (warped - image)[0, 0][inside]
    assert inside.sum() > 400 and error.abs().max() < 0.01  # bilinear error of a smooth texture
    assert (warped - image)[0, 0][inside].abs().mean() < (image_next - image)[0, 0][inside].abs().mean() / 5


def test_warp_by_flow_zero_flow_is_identity_and_nan_flow_is_zero(device):
    image = torch.rand(2, 3, 5, 6, device=device)
    flow = torch.zeros(2, 2, 5, 6, device=device)
    assert_close(warp_by_flow(image, flow), image)
    flow[0, :, 1, 1] = float("nan")
    warped = warp_by_flow(image, flow)
    assert torch.isfinite(warped).all() and (warped[0, :, 1, 1] == 0).all()


def test_exception_bad_inputs_name_the_argument():
    K = _camera()
    depth = torch.ones(1, 1, 3, 4, dtype=torch.float64)
    eye = torch.eye(4, dtype=torch.float64)[None]
    with pytest.raises(ValueError, match="T_rel"):
        rigid_flow(depth, eye[0], K)
    with pytest.raises(ValueError, match="T_rel"):
        rigid_flow(depth, eye.expand(2, 4, 4), K)
    with pytest.raises(ValueError, match="camera_matrix"):
        rigid_flow(depth, eye, K[:, :2])
    with pytest.raises(TypeError, match="depth"):
        rigid_flow(depth.long(), eye, K)
    with pytest.raises(ValueError, match="flow"):
        warp_by_flow(torch.ones(1, 3, 3, 4), torch.zeros(1, 2, 3, 5))
    with pytest.raises(ValueError, match="flow"):
        warp_by_flow(torch.ones(1, 3, 3, 4), torch.zeros(1, 3, 3, 4))
    if torch.cuda.is_available():
        with pytest.raises(ValueError, match="T_rel"):
            rigid_flow(depth, eye.cuda(), K)


def test_exception_min_depth_must_be_finite_and_positive():
    K = _camera()
    depth = torch.ones(1, 1, 3, 4, dtype=torch.float64)
    eye = torch.eye(4, dtype=torch.float64)[None]
    for min_depth in (0.0, -1.0, float("nan"), float("inf"), True, "0.1", None):
        with pytest.raises(ValueError, match="min_depth"):
            rigid_flow(depth, eye, K, min_depth=min_depth)
        with pytest.raises(ValueError, match="min_depth"):
            project_points(torch.ones(1, 3, 3, 4, dtype=torch.float64), K, min_depth=min_depth)
    flow, valid = rigid_flow(depth, eye, K, min_depth=np.float32(0.5))  # any real number > 0
    assert valid.all() and (flow == 0).all()
    assert not rigid_flow(depth, eye, K, min_depth=1.0)[1].any()  # Z = 1 is not > 1


def test_exception_mismatched_devices_name_the_argument():
    depth = torch.ones(1, 1, 3, 4)
    with pytest.raises(ValueError, match="T_rel"):
        rigid_flow(depth, torch.empty(1, 4, 4, device="meta"), torch.eye(3)[None])
    with pytest.raises(ValueError, match="camera_matrix"):
        rigid_flow(depth, torch.eye(4)[None], torch.empty(1, 3, 3, device="meta"))
    with pytest.raises(ValueError, match="camera_matrix"):
        rigid_flow(depth, torch.eye(4)[None], torch.zeros(1, 3, 3))  # fx = fy = 0


@settings(max_examples=25, deadline=None)
@given(
    batch=st.integers(1, 3),
    height=st.integers(1, 8),
    width=st.integers(1, 8),
    seed=st.integers(0, 2**16),
    scale=st.sampled_from([1e-4, 0.1, 2.0]),
)
def test_property_rigid_flow_is_finite_and_inverts(batch, height, width, seed, scale):
    """Finite everywhere; and moving the matched points back with the inverse motion returns each pixel."""
    generator = torch.Generator().manual_seed(seed)
    depth = 0.5 + 50 * torch.rand(batch, 1, height, width, generator=generator, dtype=torch.float64)
    depth.view(-1)[seed % depth.numel()] = float("nan")
    vector = torch.randn(batch, 6, generator=generator, dtype=torch.float64) * scale
    vector[:, 3:] = vector[:, 3:].clamp(-0.5, 0.5)
    T_rel = pose_from_vector(vector)
    K = _camera(fx=30.0, fy=28.0, cx=width / 2, cy=height / 2).expand(batch, 3, 3)
    flow, valid = rigid_flow(depth, T_rel, K)
    assert torch.isfinite(flow).all() and (flow[~valid.expand_as(flow)] == 0).all()
    assert not valid.view(-1)[seed % depth.numel()]
    # Point P_t seen by camera t+1 at depth z' = (R^T (P_t - t))_z; the inverse motion brings it back.
    points = unproject_depth(depth, K)[0].reshape(batch, 3, -1)
    moved = T_rel[:, :3, :3].transpose(1, 2) @ (points - T_rel[:, :3, 3:])
    for b in range(batch):
        for i in torch.nonzero(valid[b, 0].reshape(-1)).flatten().tolist():
            v, u = divmod(i, width)
            q = K[b] @ (moved[b, :, i] / moved[b, 2, i])
            assert abs(q[0] - u - flow[b, 0, v, u]) < 1e-9 and abs(q[1] - v - flow[b, 1, v, u]) < 1e-9


def test_gradcheck_warp_by_flow():
    generator = torch.Generator().manual_seed(9)
    image = torch.rand(1, 2, 4, 5, generator=generator, dtype=torch.float64)
    flow = 0.25 + 0.5 * torch.rand(1, 2, 4, 5, generator=generator, dtype=torch.float64)  # off the pixel grid
    assert gradcheck(warp_by_flow, (image, flow))


def test_non_contiguous_inputs():
    generator = torch.Generator().manual_seed(10)
    depth = 1 + 20 * torch.rand(2, 1, 6, 9, generator=generator, dtype=torch.float64)
    T_rel = pose_from_vector(torch.randn(2, 6, generator=generator, dtype=torch.float64) * 0.1)
    K = _camera(batch=2)
    expected, _ = rigid_flow(depth, T_rel, K)
    depth_nc = depth.transpose(-1, -2).contiguous().transpose(-1, -2)
    T_nc = T_rel.transpose(1, 2).contiguous().transpose(1, 2)
    assert not depth_nc.is_contiguous() and not T_nc.is_contiguous()
    assert_close(rigid_flow(depth_nc, T_nc, K)[0], expected)
    image = torch.rand(2, 3, 6, 9, generator=generator, dtype=torch.float64)
    image_nc = image.transpose(-1, -2).contiguous().transpose(-1, -2)
    assert_close(warp_by_flow(image_nc, expected), warp_by_flow(image, expected))


@pytest.mark.filterwarnings("ignore:`torch.jit.script_method` is deprecated:DeprecationWarning")
def test_compiled_rigid_flow_equals_eager():
    torch._dynamo.reset()
    generator = torch.Generator().manual_seed(11)
    depth = 1 + 20 * torch.rand(2, 1, 6, 9, generator=generator)
    depth[0, 0, 0, 0] = 0.0
    T_rel = pose_from_vector(torch.randn(2, 6, generator=generator) * 0.1)
    K = _camera(dtype=torch.float32, batch=2)
    flow, valid = torch.compile(rigid_flow)(depth, T_rel, K)
    expected, expected_valid = rigid_flow(depth, T_rel, K)
    assert (valid == expected_valid).all()
    assert_close(flow, expected)
