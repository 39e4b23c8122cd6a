"""solve_pose: recovery from exact flow and depth, robustness to outliers, masks, degenerate input, errors."""

import math

import pytest
import torch

from movo.geometry import pose_to_vector, solve_pose
from movo.geometry.pose_solver import reprojection_residuals
from movo.testing import assert_close
from tests.helpers import rigid_scene

POSES = torch.tensor(
    [
        [0.10, -0.05, 0.30, 0.02, -0.03, 0.01],
        [0.00, 0.00, 0.50, 0.00, 0.10, 0.00],
        [-0.20, 0.10, -0.10, 0.05, 0.05, -0.10],
    ],
    dtype=torch.float64,
)


def _scene(dtype=torch.float64, height=24, width=32, seed=0):
    flow, depth, camera_matrix, valid, T_rel = rigid_scene(POSES, height, width, seed)
    return flow.to(dtype), depth.to(dtype), camera_matrix.to(dtype), valid, T_rel


def test_convention_exact_flow_and_depth_recover_the_pose():
    flow, depth, camera_matrix, valid, T_rel = _scene()
    estimate = solve_pose(flow, depth, camera_matrix, valid)
    assert estimate.shape == (3, 4, 4) and estimate.dtype == torch.float64
    assert not estimate.requires_grad  # no autograd graph without inputs that need one
    assert_close(estimate, T_rel, rtol=0, atol=1e-9)


def test_convention_gauss_newton_converges_quadratically_on_exact_data():
    # The update G <- exp(xi) G matches the Jacobian of the left perturbation: Newton-like convergence,
    # the error roughly squaring per step (about 1e-1, 1e-2, 1e-5, 1e-9, 1e-14 here); an update applied
    # on the other side still converges, but only linearly (about 1e-5 after five steps).
    flow, depth, camera_matrix, valid, T_rel = _scene()

    def error_after(steps: int) -> float:
        estimate = solve_pose(flow, depth, camera_matrix, valid, iterations=steps, tolerance=0.0)
        return (estimate - T_rel).abs().max().item()

    assert error_after(2) > 1e-4  # two steps are not enough: the test sees the rate, not only the limit
    assert error_after(5) < 1e-10


def test_convention_pure_translation_by_hand():
    # Fronto-parallel plane at 10 m, f = 100: a camera moving 0.1 m right sees every pixel move by
    # -f * t_x / Z = -1 pixel.
    camera_matrix = torch.tensor(
        [[[100.0, 0.0, 7.5], [0.0, 100.0, 5.5], [0.0, 0.0, 1.0]]], dtype=torch.float64
    )
    flow = torch.zeros(1, 2, 12, 16, dtype=torch.float64)
    flow[:, 0] = -1.0
    depth = torch.full((1, 1, 12, 16), 10.0, dtype=torch.float64)
    expected = torch.eye(4, dtype=torch.float64)[None].clone()
    expected[0, 0, 3] = 0.1
    assert_close(solve_pose(flow, depth, camera_matrix, iterations=30), expected, rtol=0, atol=1e-8)


def test_convention_float32_solved_in_float64():
    flow, depth, camera_matrix, valid, T_rel = _scene(torch.float32)
    estimate = solve_pose(flow, depth, camera_matrix, valid)
    assert estimate.dtype == torch.float32
    # only the rounding of the float32 inputs remains
    assert_close(estimate.double(), T_rel, rtol=0, atol=1e-5)


def test_convention_robust_to_outliers():
    flow, depth, camera_matrix, valid, T_rel = _scene()
    generator = torch.Generator().manual_seed(1)
    outliers = torch.rand(depth.shape, generator=generator, dtype=torch.float64) < 0.15
    noise = 20.0 * torch.randn(flow.shape, generator=generator, dtype=torch.float64)
    corrupted = torch.where(outliers, flow + noise, flow)
    truth = pose_to_vector(T_rel)
    robust = (pose_to_vector(solve_pose(corrupted, depth, camera_matrix, valid, iterations=50)) - truth).abs()
    plain = (
        pose_to_vector(solve_pose(corrupted, depth, camera_matrix, valid, huber_delta=None)) - truth
    ).abs()
    assert robust.max() < 0.02
    assert robust.max() < plain.max() / 5
    # masking the outliers out restores the exact pose
    masked = solve_pose(corrupted, depth, camera_matrix, valid & ~outliers)
    assert_close(masked, T_rel, rtol=0, atol=1e-9)


def test_convention_invalid_pixels_are_ignored():
    flow, depth, camera_matrix, valid, T_rel = _scene()
    depth = depth.clone()
    flow = flow.clone()
    depth[:, :, :4] = 0.0
    depth[:, :, 4:6] = float("nan")
    flow[:, :, 6:8] = float("inf")
    flow[:, :, 4:8] += 100.0  # garbage where the depth or the flow is unusable
    assert_close(solve_pose(flow, depth, camera_matrix), T_rel, rtol=0, atol=1e-9)


def test_convention_degenerate_input_returns_initial_pose():
    flow = torch.zeros(2, 2, 8, 8, dtype=torch.float64)
    depth = torch.zeros(2, 1, 8, 8, dtype=torch.float64)
    camera_matrix = torch.eye(3, dtype=torch.float64).expand(2, 3, 3).clone()
    estimate = solve_pose(flow, depth, camera_matrix)
    assert torch.isfinite(estimate).all()
    assert_close(estimate, torch.eye(4, dtype=torch.float64).expand(2, 4, 4))


def test_convention_initial_pose_is_used():
    flow, depth, camera_matrix, valid, T_rel = _scene()
    zero_steps = solve_pose(flow, depth, camera_matrix, valid, iterations=0, initial_T_rel=T_rel)
    assert_close(zero_steps, T_rel)
    assert_close(solve_pose(flow, depth, camera_matrix, valid, iterations=0), torch.eye(4).expand(3, 4, 4))


def test_residuals_vanish_at_the_true_pose():
    flow, depth, camera_matrix, valid, T_rel = _scene()
    residual, mask = reprojection_residuals(flow, depth, camera_matrix, T_rel, valid)
    assert residual.shape == (3, 2, 24, 32) and mask.shape == (3, 1, 24, 32)
    assert residual.abs().max() < 1e-9
    identity = torch.eye(4, dtype=torch.float64).expand(3, 4, 4)
    residual, _ = reprojection_residuals(flow, depth, camera_matrix, identity, valid)
    assert_close(residual, torch.where(valid, -flow, torch.zeros_like(flow)))


def test_gradients_are_finite():
    flow, depth, camera_matrix, valid, _ = _scene()
    flow = flow.clone().requires_grad_(True)
    depth = depth.clone().requires_grad_(True)
    pose_to_vector(solve_pose(flow, depth, camera_matrix, valid)).sum().backward()
    assert torch.isfinite(flow.grad).all() and flow.grad.abs().sum() > 0
    assert torch.isfinite(depth.grad).all()


def test_exception_shapes_name_the_argument():
    flow, depth, camera_matrix, valid, _ = _scene()
    with pytest.raises(ValueError, match="flow"):
        solve_pose(flow[:, :1], depth, camera_matrix)
    with pytest.raises(ValueError, match="depth"):
        solve_pose(flow, depth[:, :, :5], camera_matrix)
    with pytest.raises(ValueError, match="camera_matrix"):
        solve_pose(flow, depth, camera_matrix[:1])
    with pytest.raises(ValueError, match="valid"):
        solve_pose(flow, depth, camera_matrix, valid[:, :, :3])
    with pytest.raises(ValueError, match="huber_delta"):
        solve_pose(flow, depth, camera_matrix, huber_delta=-1.0)
    with pytest.raises(ValueError, match="iterations"):
        solve_pose(flow, depth, camera_matrix, iterations=-1)
    with pytest.raises(TypeError, match="flow"):
        solve_pose(flow.long(), depth, camera_matrix)
    assert math.isfinite(solve_pose(flow, depth, camera_matrix, huber_delta=math.inf).sum().item())


def test_closed_form_exponential_matches_kornia():
    from kornia.geometry.liegroup import Se3

    from movo.geometry.pose_solver import _se3_exp

    generator = torch.Generator().manual_seed(0)
    for scale in (2.0, 1e-2, 1e-6, 0.0):
        xi = scale * torch.randn(7, 6, generator=generator, dtype=torch.float64)
        assert_close(_se3_exp(xi), Se3.exp(xi).matrix(), rtol=0, atol=1e-15)


def test_convention_sample_stride_uses_every_sth_pixel():
    flow, depth, camera_matrix, valid, T_rel = _scene()
    assert_close(solve_pose(flow, depth, camera_matrix, valid, sample_stride=3), T_rel, rtol=0, atol=1e-9)
    # garbage on every pixel the stride-2 grid (rows and columns 1, 3, 5, ...) skips changes nothing
    corrupted = flow.clone()
    corrupted[:, :, 0::2] += 50.0
    corrupted[:, :, :, 0::2] += 50.0
    assert_close(
        solve_pose(corrupted, depth, camera_matrix, valid, sample_stride=2), T_rel, rtol=0, atol=1e-9
    )
    assert not torch.allclose(solve_pose(corrupted, depth, camera_matrix, valid), T_rel, atol=1e-3)


def test_convention_prior_alone_gives_the_prior():
    # no usable pixel: the prior decides (and a sample is solvable with fewer than 6 pixels)
    flow, depth, camera_matrix, _, T_rel = _scene()
    estimate = solve_pose(
        flow,
        torch.zeros_like(depth),
        camera_matrix,
        prior_T_rel=T_rel,
        prior_information=torch.eye(6, dtype=torch.float64),
    )
    assert_close(estimate, T_rel, rtol=0, atol=1e-9)


def test_se3_exp_of_one_twist_without_a_graph_equals_kornia():
    # the solvers' one-pair steps take a float path: the same matrix as the batched tensor path
    from kornia.geometry.liegroup import Se3

    from movo.geometry.pose_solver import _se3_exp, _se3_exp_one

    torch.manual_seed(0)
    for scale in (0.0, 1e-7, 1e-3, 0.1, 1.0, 3.0):
        xi = torch.randn(8, 6, dtype=torch.float64) * scale
        batched = _se3_exp(xi)  # the tensor path (B > 1)
        for b in range(8):
            one = _se3_exp(xi[b : b + 1])
            assert torch.allclose(one, _se3_exp_one(xi[b : b + 1]), rtol=0, atol=0)
            assert torch.allclose(one, batched[b : b + 1], rtol=0, atol=5e-15)
            assert torch.allclose(one, Se3.exp(xi[b : b + 1]).matrix(), rtol=0, atol=5e-15)


@pytest.mark.parametrize("angle", [0.0, 1e-6, 1e-3, 0.09, 0.11, 0.5, 2.0, 2.99, 3.05])
def test_se3_log_of_one_pose_inverts_the_exponential_as_kornia(angle):
    # the direct method's fusion takes the twist between two estimates: the float path against Kornia's
    # Se3.log (and the exponential it inverts), on both sides of its small-angle series (0.1 rad) and of
    # its hand-over to Kornia (3 rad)
    from kornia.geometry.liegroup import Se3

    from movo.geometry.pose_solver import _se3_exp, _se3_log_one

    generator = torch.Generator().manual_seed(1)
    for _ in range(20):
        xi = torch.randn(1, 6, dtype=torch.float64, generator=generator)
        rotation = xi[:, 3:]
        xi[:, 3:] = rotation / rotation.norm() * angle
        T = _se3_exp(xi)
        log = _se3_log_one(T)
        assert log.shape == (6,)
        assert torch.allclose(log, Se3.from_matrix(T).log()[0], rtol=0, atol=5e-14)
        assert torch.allclose(log, xi[0], rtol=0, atol=5e-12)
