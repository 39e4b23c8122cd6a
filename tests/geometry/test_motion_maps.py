"""Tests of movo.geometry.motion_maps: the defining property, an independent transcription, degenerate
pixels, dtypes, gradients, the layer's cache, torch.compile and bad inputs."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from movo.geometry import (
    MOTION_MAP_CHANNELS,
    PAPER_4_CHANNELS,
    MotionMapLayer,
    inverse_pose,
    motion_maps,
    pose_from_vector,
    rigid_flow,
    to_paper_convention,
)
from movo.testing import assert_close, gradcheck

EPS = 1e-3  # the default singularity threshold of motion_maps


def _random_camera(generator: torch.Generator, height: int, width: int, batch: int = 1) -> torch.Tensor:
    """Realistic pinhole intrinsics: horizontal FOV 40-100 degrees, near-square pixels, off-centre c."""
    cameras = []
    for _ in range(batch):
        fov = math.radians(40 + 60 * torch.rand((), generator=generator, dtype=torch.float64).item())
        fx = width / 2 / math.tan(fov / 2)
        fy = fx * (0.9 + 0.2 * torch.rand((), generator=generator, dtype=torch.float64).item())
        cx = (width - 1) / 2 + (torch.rand((), generator=generator).item() - 0.5) * 0.2 * width
        cy = (height - 1) / 2 + (torch.rand((), generator=generator).item() - 0.5) * 0.2 * height
        cameras.append(torch.tensor([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]], dtype=torch.float64))
    return torch.stack(cameras)


def _random_scene(seed: int, batch: int = 1):
    generator = torch.Generator().manual_seed(seed)
    height = int(torch.randint(16, 64, (), generator=generator))
    width = int(torch.randint(24, 112, (), generator=generator))
    depth = 1 + 79 * torch.rand(batch, 1, height, width, generator=generator, dtype=torch.float64)
    return depth, _random_camera(generator, height, width, batch), generator


# DoF index of the 6-vector -> the channels that must equal it.
_DOF_CHANNELS = {0: ("t_x",), 1: ("t_y",), 2: ("t_z|x", "t_z|y"), 3: ("r_x",), 4: ("r_y",), 5: ("r_z",)}


def test_convention_channel_order():
    assert MOTION_MAP_CHANNELS == ("t_x", "t_y", "t_z|x", "t_z|y", "r_x", "r_y", "r_z")
    assert PAPER_4_CHANNELS == ("t_x", "t_y", "r_x", "r_y")


@pytest.mark.parametrize("dof", range(6), ids=["t_x", "t_y", "t_z", "r_x", "r_y", "r_z"])
@pytest.mark.parametrize("magnitude", ["small", "large"])
@pytest.mark.parametrize("seed", [0, 1])
def test_convention_single_dof_map_equals_the_dof(dof, magnitude, seed, device):
    """The defining property (docs/conventions.md): one non-zero DoF -> its map equals it where valid."""
    depth, K, generator = _random_scene(100 * dof + 10 * seed + (magnitude == "large"), batch=2)
    depth, K = depth.to(device), K.to(device)
    scale = {"small": 1e-3, "large": 1.5} if dof < 3 else {"small": 1e-4, "large": 0.3}
    sign = 1.0 if torch.rand((), generator=generator) < 0.5 else -1.0
    value = sign * scale[magnitude] * (0.5 + torch.rand((), generator=generator, dtype=torch.float64).item())
    vector = torch.zeros(2, 6, dtype=torch.float64)
    vector[:, dof] = value
    flow, valid = rigid_flow(depth, pose_from_vector(vector.to(device)), K)
    maps, mask = motion_maps(flow, depth, K, channels=_DOF_CHANNELS[dof], return_mask=True)
    for c in range(maps.shape[1]):
        ok = mask[:, c] & valid[:, 0]
        assert ok.float().mean() > 0.7, "too few valid pixels to test anything"
        assert_close(maps[:, c][ok], torch.full_like(maps[:, c][ok], value), atol=1e-9, rtol=1e-9)


def _reference_maps(flow, depth, K, eps=EPS, fill=0.0):
    """Per-pixel transcription of docs/conventions.md's table, angle differences in the two-atan form."""
    flow, depth, K = flow.numpy(), depth.numpy(), K.numpy()
    batch, _, height, width = flow.shape
    maps = np.full((batch, 7, height, width), fill)
    mask = np.zeros((batch, 7, height, width), dtype=bool)
    for b in range(batch):
        fx, fy, cx, cy = K[b, 0, 0], K[b, 1, 1], K[b, 0, 2], K[b, 1, 2]
        for v in range(height):
            for u in range(width):
                du, dv, d = flow[b, 0, v, u], flow[b, 1, v, u], depth[b, 0, v, u]
                if not (math.isfinite(du) and math.isfinite(dv)):
                    continue
                x, y = (u - cx) / fx, (v - cy) / fy
                dx, dy = du / fx, dv / fy
                xp, yp = x + dx, y + dy
                maps[b, 4, v, u], mask[b, 4, v, u] = math.atan(yp) - math.atan(y), True
                maps[b, 5, v, u], mask[b, 5, v, u] = math.atan(x) - math.atan(xp), True
                if math.hypot(x, y) >= eps and math.hypot(xp, yp) >= eps:
                    maps[b, 6, v, u] = -math.atan2(x * yp - y * xp, x * xp + y * yp)
                    mask[b, 6, v, u] = True
                if not (math.isfinite(d) and d > 0):
                    continue
                maps[b, 0, v, u], mask[b, 0, v, u] = -d * dx, True
                maps[b, 1, v, u], mask[b, 1, v, u] = -d * dy, True
                if abs(xp) >= eps:
                    maps[b, 2, v, u], mask[b, 2, v, u] = d * dx / xp, True
                if abs(yp) >= eps:
                    maps[b, 3, v, u], mask[b, 3, v, u] = d * dy / yp, True
    return torch.from_numpy(maps), torch.from_numpy(mask)


def test_general_motion_matches_per_pixel_transcription():
    depth, K, generator = _random_scene(7, batch=2)
    vector = torch.randn(2, 6, generator=generator, dtype=torch.float64) * torch.tensor(
        [0.3, 0.1, 1.0, 0.03, 0.05, 0.02], dtype=torch.float64
    )
    flow, _ = rigid_flow(depth, pose_from_vector(vector), K)
    maps, mask = motion_maps(flow, depth, K, return_mask=True)
    expected, expected_mask = _reference_maps(flow, depth, K)
    assert (mask == expected_mask).all()
    assert_close(maps, expected, atol=1e-10, rtol=1e-9)


def test_arbitrary_flow_with_invalid_entries_matches_transcription():
    """The formulas hold for any flow, not only rigid ones; invalid inputs follow the documented rules."""
    generator = torch.Generator().manual_seed(8)
    K = torch.tensor([[[40.0, 0.0, 6.0], [0.0, 44.0, 4.0], [0.0, 0.0, 1.0]]], dtype=torch.float64)
    flow = torch.randn(1, 2, 9, 13, generator=generator, dtype=torch.float64) * 3
    depth = 1 + 50 * torch.rand(1, 1, 9, 13, generator=generator, dtype=torch.float64)
    depth[0, 0, 0, :4] = torch.tensor([0.0, -2.0, float("nan"), float("inf")])
    flow[0, 0, 1, 1] = float("nan")
    flow[0, 1, 2, 2] = float("-inf")
    flow[0, :, 4, 6] = 0.0  # the principal point, not moving: r_z degenerate
    flow[0, 0, 3, 9] = -3 * 40.0 / 40.0  # x' = 0 exactly: t_z|x degenerate
    maps, mask = motion_maps(flow, depth, K, return_mask=True, fill_value=-7.0)
    expected, expected_mask = _reference_maps(flow, depth, K, fill=-7.0)
    assert (mask == expected_mask).all()
    assert not mask[0, 6, 4, 6] and not mask[0, 2, 3, 9] and not mask[0, :, 1, 1].any()
    assert_close(maps, expected, atol=1e-10, rtol=1e-9)


def test_convention_hand_values():
    # Pixel (u, v) = (15, 2) with fx = 10, cx = 10: x = 0.5. At d = 10 a forward motion t_z = 1 moves it to
    # x' = 0.5 * 10 / 9, du = 10 * (x' - x) = 5 / 9: t_z|x = d * (du / fx) / x' = 1.
    K = torch.tensor([[[10.0, 0.0, 10.0], [0.0, 10.0, 2.0], [0.0, 0.0, 1.0]]], dtype=torch.float64)
    flow = torch.zeros(1, 2, 3, 16, dtype=torch.float64)
    flow[0, 0, 2, 15] = 5.0 / 9.0
    depth = torch.full((1, 1, 3, 16), 10.0, dtype=torch.float64)
    maps = motion_maps(flow, depth, K)
    assert_close(maps[0, 2, 2, 15], torch.tensor(1.0, dtype=torch.float64))
    assert_close(maps[0, 0, 2, 15], torch.tensor(-10.0 * 5.0 / 90.0, dtype=torch.float64))
    # A vertical flow of fy * (tan(0.1 + atan(y)) - y) at x = 0 reads r_x = 0.1; r_y there is 0.
    y = (2 - 2.0) / 10.0
    flow[0, 1, 2, 10] = 10.0 * (math.tan(0.1 + math.atan(y)) - y)
    maps = motion_maps(flow, depth, K)
    assert_close(maps[0, 4, 2, 10], torch.tensor(0.1, dtype=torch.float64))
    assert_close(maps[0, 5, 2, 10], torch.tensor(0.0, dtype=torch.float64))


def _degenerate_inputs(dtype=torch.float64):
    """A grid through the principal point, the singular row/column, and invalid depth and flow."""
    K = torch.tensor([[[20.0, 0.0, 4.0], [0.0, 20.0, 3.0], [0.0, 0.0, 1.0]]], dtype=torch.float64)
    flow = torch.zeros(1, 2, 7, 9, dtype=torch.float64)
    flow[:, 0] = 0.5
    flow[:, 1] = -0.25
    flow[0, :, 3, 4] = 0.0  # the principal point, static
    flow[0, 0, 5, 3] = 1.0  # lands on the singular column x' = 0
    flow[0, 1, 2, 7] = 1.0  # lands on the singular row y' = 0
    flow[0, 0, 6, 8] = float("nan")
    depth = torch.full((1, 1, 7, 9), 5.0, dtype=torch.float64)
    depth[0, 0, 0, :4] = torch.tensor([0.0, float("nan"), float("inf"), -1.0])
    return flow.to(dtype), depth.to(dtype), K


def test_convention_degenerate_pixels_are_filled_and_masked():
    flow, depth, K = _degenerate_inputs()
    maps, mask = motion_maps(flow, depth, K, return_mask=True, fill_value=123.0)
    assert torch.isfinite(maps).all()
    assert (maps[~mask] == 123.0).all()
    assert not mask[0, 6, 3, 4]  # r_z at the principal point
    assert not mask[0, 2, 5, 3] and mask[0, 3, 5, 3]  # t_z|x on the column x' = 0, t_z|y fine
    assert not mask[0, 3, 2, 7] and mask[0, 2, 2, 7]
    assert not mask[0, :4, 0, :4].any() and mask[0, 4:6, 0, :4].all()  # rotation maps need no depth
    assert not mask[0, :, 6, 8].any()
    # The default fill 0 without a mask request gives the same maps, 0 at every degenerate entry.
    plain = motion_maps(flow, depth, K)
    assert (plain[~mask] == 0).all()
    assert_close(plain[mask], maps[mask])


@pytest.mark.parametrize("dtype", [torch.float64, torch.float32, torch.float16, torch.bfloat16])
def test_finite_gradients_everywhere(dtype, device):
    flow, depth, K = (t.to(device) for t in _degenerate_inputs(dtype))
    flow.requires_grad_(True)
    depth.requires_grad_(True)
    maps, mask = motion_maps(flow, depth, K.to(dtype), return_mask=True)
    assert maps.dtype == dtype and torch.isfinite(maps).all()
    (maps * torch.linspace(-1, 1, 7, dtype=dtype, device=device).view(1, 7, 1, 1)).sum().backward()
    assert torch.isfinite(flow.grad).all() and torch.isfinite(depth.grad).all()
    assert (depth.grad[0, 0, 0, :4] == 0).all()  # invalid depth gets no gradient
    assert (flow.grad[0, :, 6, 8] == 0).all()
    assert flow.grad.abs().sum() > 0 and depth.grad.abs().sum() > 0


@pytest.mark.parametrize("dtype", [torch.float16, torch.bfloat16])
def test_half_precision_inputs_match_float32(dtype):
    depth, K, generator = _random_scene(11)
    vector = torch.tensor([[0.1, -0.05, 0.5, 0.01, 0.02, -0.01]], dtype=torch.float64)
    flow, _ = rigid_flow(depth, pose_from_vector(vector), K)
    reference, mask = motion_maps(flow.float(), depth.float(), K.float(), return_mask=True)
    half, half_mask = motion_maps(flow.to(dtype), depth.to(dtype), K, return_mask=True)
    assert half.dtype == dtype and torch.isfinite(half).all()
    # Compare where the inputs' rounding cannot flip a mask (away from the singular row/column).
    ok = mask & half_mask
    assert ok.float().mean() > 0.9
    rounded, _ = motion_maps(flow.to(dtype).float(), depth.to(dtype).float(), K.float(), return_mask=True)
    assert_close(half.float()[ok], rounded[ok], rtol=1e-2, atol=1e-3)  # only the output rounding differs


def test_half_precision_output_is_clamped_to_finite():
    # Values beyond float16's range (65504) saturate instead of becoming inf.
    K = torch.tensor([[[1000.0, 0.0, 1.0], [0.0, 1000.0, 0.0], [0.0, 0.0, 1.0]]])
    flow = torch.zeros(1, 2, 1, 2)
    flow[0, 0, 0, 0] = 3.0  # x = -0.001, x' = 0.002: t_z|x = 60000 * 0.003 / 0.002 = 90000
    flow[0, 0, 0, 1] = 1500.0  # x = 0, dx = 1.5: t_x = -60000 * 1.5 = -90000
    depth = torch.full((1, 1, 1, 2), 60000.0)
    maps = motion_maps(flow.half(), depth.half(), K, channels=["t_z|x", "t_x"])
    assert torch.isfinite(maps).all()
    assert maps[0, 0, 0, 0] == torch.finfo(torch.float16).max
    assert maps[0, 1, 0, 1] == -torch.finfo(torch.float16).max
    assert maps[0, 0, 0, 1] == 60000.0  # in range: unchanged


def test_channel_subset_equals_slice_of_full():
    depth, K, generator = _random_scene(12, batch=2)
    flow = torch.randn(2, 2, *depth.shape[-2:], generator=generator, dtype=torch.float64)
    full, full_mask = motion_maps(flow, depth, K, return_mask=True)
    for channels in (PAPER_4_CHANNELS, ["r_z", "t_x"], [6], ("t_z|y",), [0, 1, 2, 3, 4, 5, 6]):
        index = [c if isinstance(c, int) else MOTION_MAP_CHANNELS.index(c) for c in channels]
        maps, mask = motion_maps(flow, depth, K, channels=channels, return_mask=True)
        assert maps.shape == (2, len(index), *depth.shape[-2:])
        assert_close(maps, full[:, index])
        assert (mask == full_mask[:, index]).all()


@pytest.mark.parametrize(("batch", "height", "width"), [(1, 1, 1), (1, 5, 3), (3, 8, 21), (4, 17, 6)])
def test_batch_sizes_and_non_square_images(batch, height, width, dtype, device):
    generator = torch.Generator().manual_seed(batch * 100 + height)
    flow = torch.randn(batch, 2, height, width, generator=generator).to(device, dtype)
    depth = (1 + 10 * torch.rand(batch, 1, height, width, generator=generator)).to(device, dtype)
    K = _random_camera(generator, height, width, batch).to(device, dtype)
    maps = motion_maps(flow, depth, K)
    assert maps.shape == (batch, 7, height, width) and maps.dtype == dtype and maps.device == device
    for b in range(batch):  # every sample is decomposed with its own camera
        assert_close(maps[b : b + 1], motion_maps(flow[b : b + 1], depth[b : b + 1], K[b : b + 1]))


def test_non_contiguous_inputs():
    depth, K, generator = _random_scene(13, batch=2)
    height, width = depth.shape[-2:]
    flow = torch.randn(2, 2, height, width, generator=generator, dtype=torch.float64)
    expected = motion_maps(flow, depth, K)
    flow_nc = flow.permute(0, 1, 3, 2).contiguous().permute(0, 1, 3, 2)  # H and W strides swapped
    depth_nc = torch.cat((depth, depth), dim=1)[:, ::2]
    K_nc = K.transpose(1, 2).contiguous().transpose(1, 2)
    assert not flow_nc.is_contiguous() and not depth_nc.is_contiguous() and not K_nc.is_contiguous()
    assert_close(motion_maps(flow_nc, depth_nc, K_nc), expected)
    # A flow stored channels-last (B, H, W, 2) and viewed as (B, 2, H, W).
    flow_last = flow.permute(0, 2, 3, 1).contiguous().permute(0, 3, 1, 2)
    assert_close(motion_maps(flow_last, depth, K), expected)


def test_gradcheck_motion_maps():
    generator = torch.Generator().manual_seed(14)
    K = torch.tensor([[[8.0, 0.0, 1.3], [0.0, 9.0, 1.7], [0.0, 0.0, 1.0]]], dtype=torch.float64)
    flow = torch.randn(1, 2, 3, 4, generator=generator, dtype=torch.float64) * 0.5
    depth = 1 + 5 * torch.rand(1, 1, 3, 4, generator=generator, dtype=torch.float64)
    depth[0, 0, 0, 0] = -1.0  # an invalid pixel (away from the 0 boundary): locally constant, zero gradient
    assert gradcheck(lambda f, d: motion_maps(f, d, K), (flow, depth))
    assert gradcheck(lambda f, d: MotionMapLayer(channels=PAPER_4_CHANNELS)(f, d, K), (flow, depth))


def test_module_equals_functional_and_caches_the_grid(device):
    depth, K, generator = _random_scene(15, batch=2)
    flow = torch.randn(2, 2, *depth.shape[-2:], generator=generator, dtype=torch.float64).to(device)
    depth, K = depth.to(device), K.to(device)
    layer = MotionMapLayer(channels=["t_x", "r_z"], return_mask=True, fill_value=-1.0)
    maps, mask = layer(flow, depth, K)
    expected, expected_mask = motion_maps(
        flow, depth, K, channels=["t_x", "r_z"], return_mask=True, fill_value=-1.0
    )
    assert_close(maps, expected)
    assert (mask == expected_mask).all()
    assert layer.out_channels == 2 and layer.channel_names == ("t_x", "r_z")
    grid = layer._grid
    layer(flow * 2, depth, K.clone())  # same H, W, K: the cached grid is reused
    assert layer._grid is grid and grid.device == device
    K_other = K.clone()
    K_other[:, 0, 2] += 1.0
    maps_other, _ = layer(flow, depth, K_other)  # another K: rebuilt, and the result follows the new K
    assert layer._grid is not grid
    assert_close(maps_other, motion_maps(flow, depth, K_other, channels=["t_x", "r_z"], fill_value=-1.0))
    small = layer(flow[:1, :, :5, :7], depth[:1, :, :5, :7], K[:1])[0]
    assert_close(
        small, motion_maps(flow[:1, :, :5, :7], depth[:1, :, :5, :7], K[:1], channels=[0, 6], fill_value=-1.0)
    )


def test_module_passes_gradient_to_learned_intrinsics():
    depth, K, generator = _random_scene(16)
    flow = torch.randn(1, 2, *depth.shape[-2:], generator=generator, dtype=torch.float64)
    K = K.clone().requires_grad_(True)
    MotionMapLayer()(flow, depth, K).sum().backward()
    assert K.grad is not None and torch.isfinite(K.grad).all() and K.grad.abs().sum() > 0


@pytest.mark.filterwarnings("ignore:`torch.jit.script_method` is deprecated:DeprecationWarning")
def test_compiled_equals_eager():
    torch._dynamo.reset()
    depth, K, generator = _random_scene(17, batch=2)
    depth, K = depth[..., :12, :20].float(), K.float()
    flow = torch.randn(2, 2, 12, 20, generator=generator)
    flow[0, 0, 0, 0] = float("nan")
    depth[1, 0, 1, 1] = 0.0
    # Finite but extreme: flows far beyond 1e6 focal lengths and depths beyond 1e10 m are invalid in both.
    flow[1, 0, 2, 3], flow[0, 1, 5, 5], flow[1, :, 6, 7] = 3e38, -1e30, 1e5
    depth[0, 0, 3, 3], depth[1, 0, 4, 4], depth[0, 0, 7, 8] = 1e30, 3e38, 1e10
    layer = MotionMapLayer(return_mask=True)
    compiled = torch.compile(layer, fullgraph=True)
    results = []
    for fn in (compiled, layer):
        f, d = flow.clone().requires_grad_(True), depth.clone().requires_grad_(True)
        maps, mask = fn(f, d, K)
        (maps * torch.linspace(-1, 1, 7).view(1, 7, 1, 1)).sum().backward()
        results.append((maps.detach(), mask, f.grad, d.grad))
    (maps, mask, grad_flow, grad_depth), expected = results
    assert not mask[1, :, 2, 3].any() and not mask[0, :4, 3, 3].any() and mask[0, :2, 7, 8].all()
    assert torch.isfinite(maps).all() and torch.isfinite(grad_flow).all() and torch.isfinite(grad_depth).all()
    assert (mask == expected[1]).all()
    assert_close(maps, expected[0])
    assert_close(grad_flow, expected[2])
    assert_close(grad_depth, expected[3])


def test_to_paper_convention_is_the_opposite_motion():
    """The paper's maps describe the scene moving relative to a static camera: the inverse motion."""
    depth, K, _ = _random_scene(18)
    for dof, channel in ((0, "t_x"), (3, "r_x"), (5, "r_z")):
        vector = torch.zeros(1, 6, dtype=torch.float64)
        vector[0, dof] = 0.05
        T_rel = pose_from_vector(vector)
        flow, _ = rigid_flow(depth, T_rel, K)
        flow_inverse, _ = rigid_flow(depth, inverse_pose(T_rel), K)
        paper = to_paper_convention(motion_maps(flow, depth, K, channels=[channel]))
        inverse, mask = motion_maps(flow_inverse, depth, K, channels=[channel], return_mask=True)
        assert_close(paper[mask], torch.full_like(paper[mask], -0.05), atol=1e-9, rtol=0)
        assert_close(inverse[mask], torch.full_like(inverse[mask], -0.05), atol=1e-9, rtol=0)
    assert_close(to_paper_convention(to_paper_convention(flow)), flow)


def _meta_like(x: torch.Tensor) -> torch.Tensor:
    return torch.empty_like(x, device="meta")


def test_exception_bad_inputs_name_the_argument():
    flow = torch.zeros(2, 2, 4, 5)
    depth = torch.ones(2, 1, 4, 5)
    K = torch.eye(3).expand(2, 3, 3)
    cases = [
        ((flow[:, :1], depth, K), ValueError, "flow"),
        ((flow[0], depth, K), ValueError, "flow"),
        ((flow, depth[:, :, :3], K), ValueError, "depth"),
        ((flow, depth.expand(2, 2, 4, 5), K), ValueError, "depth"),
        ((flow, depth[:1], K), ValueError, "depth"),
        ((flow, depth, K[0]), ValueError, "camera_matrix"),
        ((flow, depth, torch.eye(4).expand(2, 4, 4)), ValueError, "camera_matrix"),
        ((flow, depth, K[:1]), ValueError, "camera_matrix"),
        ((flow.long(), depth, K), TypeError, "flow"),
        ((flow, depth.int(), K), TypeError, "depth"),
        ((flow, depth, K.to(torch.int64)), TypeError, "camera_matrix"),
        ((flow.numpy(), depth, K), TypeError, "flow"),
        ((flow, _meta_like(depth), K), ValueError, "depth"),
        ((flow, depth, _meta_like(K)), ValueError, "camera_matrix"),
    ]
    for args, error, name in cases:
        with pytest.raises(error, match=name):
            motion_maps(*args)
        with pytest.raises(error, match=name):
            MotionMapLayer()(*args)
    with pytest.raises(ValueError, match="channels"):
        motion_maps(flow, depth, K, channels=["t_w"])
    with pytest.raises(ValueError, match="channels"):
        MotionMapLayer(channels=[7])
    with pytest.raises(ValueError, match="channels"):
        motion_maps(flow, depth, K, channels=[])
    for eps in (0.0, 9e-7, float("nan"), float("inf"), "0.1"):  # eps >= 1e-6 keeps d t_z / d du finite
        with pytest.raises(ValueError, match="eps"):
            motion_maps(flow, depth, K, eps=eps)
        with pytest.raises(ValueError, match="eps"):
            MotionMapLayer(eps=eps)
    with pytest.raises(ValueError, match="grid"):
        motion_maps(flow, depth, K, grid=torch.zeros(2, 2, 4, 4))
    for bad in (float("nan"), 2e6):  # a grid must hold finite coordinates within +-1e6, like K's pixels
        grid = torch.zeros(2, 2, 4, 5)
        grid[1, 0, 2, 3] = bad
        with pytest.raises(ValueError, match="grid"):
            motion_maps(flow, depth, K, grid=grid)


_specials = st.sampled_from([0.0, -0.0, 1e-8, -1e-3, float("nan"), float("inf"), float("-inf"), 1e4])


@settings(max_examples=30, deadline=None)
@given(
    batch=st.integers(1, 3),
    height=st.integers(1, 9),
    width=st.integers(1, 9),
    seed=st.integers(0, 2**16),
    special=_specials,
    dtype=st.sampled_from([torch.float32, torch.float64, torch.float16, torch.bfloat16]),
)
def test_property_finite_values_masks_and_gradients(batch, height, width, seed, special, dtype):
    generator = torch.Generator().manual_seed(seed)
    flow = torch.randn(batch, 2, height, width, generator=generator) * 5
    depth = torch.rand(batch, 1, height, width, generator=generator) * 80
    flow.view(-1)[seed % flow.numel()] = special
    depth.view(-1)[seed % depth.numel()] = special
    K = _random_camera(generator, height, width, batch).float()
    flow, depth = flow.to(dtype).requires_grad_(True), depth.to(dtype).requires_grad_(True)
    maps, mask = motion_maps(flow, depth, K, return_mask=True)
    assert maps.shape == mask.shape == (batch, 7, height, width) and maps.dtype == dtype
    assert torch.isfinite(maps).all() and (maps[~mask] == 0).all()
    maps.float().sum().backward()
    assert torch.isfinite(flow.grad).all() and torch.isfinite(depth.grad).all()


def test_exception_non_positive_focal_length():
    flow, depth = torch.zeros(1, 2, 4, 5), torch.ones(1, 1, 4, 5)
    for fx, fy in ((0.0, 1.0), (1.0, -2.0), (float("nan"), 1.0)):
        K = torch.tensor([[[fx, 0.0, 2.0], [0.0, fy, 2.0], [0.0, 0.0, 1.0]]])
        with pytest.raises(ValueError, match="camera_matrix"):
            motion_maps(flow, depth, K)
        with pytest.raises(ValueError, match="camera_matrix"):
            MotionMapLayer()(flow, depth, K)


def test_module_grid_follows_the_compute_dtype():
    # float32 flow with float64 depth computes in float64: the cached grid must not round to float32.
    depth, K, generator = _random_scene(19)
    flow = torch.randn(1, 2, *depth.shape[-2:], generator=generator, dtype=torch.float64)
    layer = MotionMapLayer()
    for flow_dtype in (torch.float32, torch.float64):
        maps = layer(flow.to(flow_dtype), depth, K)
        assert maps.dtype == torch.float64 and layer._grid.dtype == torch.float64
        assert_close(maps, motion_maps(flow.to(flow_dtype), depth, K), atol=1e-12, rtol=1e-12)


def test_hand_written_backward_equals_autograd():
    """The custom backward (used when K needs no gradient) matches autograd of the forward expressions."""
    flow, depth, K = _degenerate_inputs()
    generator = torch.Generator().manual_seed(20)
    flow = flow + 0.3 * torch.randn(flow.shape, generator=generator, dtype=torch.float64)
    weights = torch.randn(1, 7, 1, 1, generator=generator, dtype=torch.float64)
    grads = []
    for K_grad in (False, True):
        f, d = flow.clone().requires_grad_(True), depth.clone().requires_grad_(True)
        k = K.clone().requires_grad_(K_grad)
        (motion_maps(f, d, k, fill_value=0.5) * weights).sum().backward()
        grads.append((f.grad, d.grad))
    assert_close(grads[0][0], grads[1][0], atol=1e-12, rtol=1e-10)
    assert_close(grads[0][1], grads[1][1], atol=1e-12, rtol=1e-10)
    for channels in (["t_z|y"], ["r_x", "t_x"]):  # subsets leave the other terms out
        f = flow.clone().requires_grad_(True)
        motion_maps(f, depth, K, channels=channels).sum().backward()
        f_ref = flow.clone().requires_grad_(True)
        motion_maps(f_ref, depth, K.clone().requires_grad_(True), channels=channels).sum().backward()
        assert_close(f.grad, f_ref.grad, atol=1e-12, rtol=1e-10)
