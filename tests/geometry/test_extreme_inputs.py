"""Fuzz tests of the geometry ops at extreme but finite inputs.

Every batch draws flow, depth, intrinsics, poses and dtypes over magnitudes from 1e-30 to the largest finite
value of the dtype (with some NaN / inf and invalid depth mixed in) and checks what docs/conventions.md
promises for every input: either a ``ValueError`` naming the argument (intrinsics outside the documented
domain), or finite outputs, ``fill_value`` exactly wherever the mask is false, and finite gradients with
respect to flow and depth, zero where nothing is valid. A sample runs in CI; ``test_fuzz_many_batches``
(marked slow) runs 10,000 batches of each op.
"""

from __future__ import annotations

import math
import os
import time

import pytest
import torch

from movo.geometry import motion_maps, pose_from_vector, rigid_flow, warp_by_flow
from movo.geometry._checks import MAX_NORMALIZED_COORDINATE, MIN_EPS, MIN_FOCAL_LENGTH
from movo.testing import assert_close

DTYPES = (torch.float32, torch.float64, torch.float16, torch.bfloat16)


def _log_uniform(generator: torch.Generator, shape, low: float, high: float) -> torch.Tensor:
    """float64 magnitudes spread evenly over the decades ``low .. high``."""
    exponent = math.log10(low) + (math.log10(high) - math.log10(low)) * torch.rand(
        shape, generator=generator, dtype=torch.float64
    )
    return 10.0**exponent


def _uniform(generator: torch.Generator, low: float, high: float) -> float:
    return low + (high - low) * torch.rand((), generator=generator, dtype=torch.float64).item()


def _to(x: torch.Tensor, dtype: torch.dtype) -> torch.Tensor:
    """Cast keeping finite values finite: magnitudes beyond the dtype's range saturate (NaN / inf stay)."""
    limit = torch.finfo(dtype).max
    x = x.double()
    return torch.where(torch.isfinite(x), x.clamp(-limit, limit), x).to(dtype)


def _sprinkle(generator: torch.Generator, x: torch.Tensor, values: list[float], rate: float) -> torch.Tensor:
    """``x`` with a fraction ``rate`` of its entries replaced by values drawn from ``values``."""
    hit = torch.rand(x.shape, generator=generator) < rate
    choice = torch.randint(len(values), x.shape, generator=generator)
    return torch.where(hit, torch.tensor(values, dtype=x.dtype)[choice], x)


def _extreme_field(generator: torch.Generator, shape, low: float, high: float) -> torch.Tensor:
    """Signed float64 values: a decade of magnitude per batch element, a spread around it, some extremes."""
    scale = _log_uniform(generator, (shape[0],) + (1,) * (len(shape) - 1), low, high)
    values = scale * torch.randn(shape, generator=generator, dtype=torch.float64)
    return _sprinkle(generator, values, [1e38, -1e38, 1e300, -1e300, 1e-30, -1e-30, 0.0], 0.05)


def _camera(generator: torch.Generator, batch: int, height: int, width: int, dtype: torch.dtype):
    """Intrinsics, per batch element: 40 % realistic; 40 % extreme inside the documented domain (focal lengths
    of 1e-3 .. 1e14 px, principal points up to the largest distance allowed); 20 % anything (focal lengths of
    1e-14 .. 1e14 px, principal points up to 1e14 px away, some skew), mostly outside the domain."""
    cameras = []
    for _ in range(batch):
        kind = torch.rand((), generator=generator).item()
        skew = 0.0
        if kind < 0.4:
            fx = width / 2 / math.tan(math.radians(_uniform(generator, 30.0, 120.0)) / 2)
            fy = fx * _uniform(generator, 0.9, 1.1)
            cx = (width - 1) / 2 + _uniform(generator, -0.1, 0.1) * width
            cy = (height - 1) / 2 + _uniform(generator, -0.1, 0.1) * height
        elif kind < 0.8:
            fx = _log_uniform(generator, (), MIN_FOCAL_LENGTH, 1e14).item()
            fy = max(MIN_FOCAL_LENGTH, fx * _log_uniform(generator, (), 1e-3, 1e3).item())
            reach = 0.99 * MAX_NORMALIZED_COORDINATE
            cx = _uniform(generator, -1, 1) * max(0.0, reach * fx - width) * _uniform(generator, 0, 1) ** 4
            cy = _uniform(generator, -1, 1) * max(0.0, reach * fy - height) * _uniform(generator, 0, 1) ** 4
        else:
            fx = _log_uniform(generator, (), 1e-14, 1e14).item()
            fy = fx * _log_uniform(generator, (), 1e-3, 1e3).item()
            cx = _uniform(generator, -1, 1) * _log_uniform(generator, (), 1e-2, 1e14).item()
            cy = _uniform(generator, -1, 1) * _log_uniform(generator, (), 1e-2, 1e14).item()
            skew = fx * float(torch.rand((), generator=generator) < 0.2)
        cameras.append(torch.tensor([[fx, skew, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]], dtype=torch.float64))
    return torch.stack(cameras).to(dtype)


def _refuses_camera(call) -> list[str]:
    """The problems of ``call()`` on a camera matrix outside the domain: none when it raises a ValueError
    that names ``camera_matrix``."""
    try:
        call()
    except ValueError as error:
        return [] if "camera_matrix" in str(error) else [f"error does not name camera_matrix: {error}"]
    return ["camera_matrix outside the domain accepted"]


def _camera_in_domain(K: torch.Tensor, height: int, width: int) -> bool:
    """The documented domain of ``camera_matrix`` (see ``movo.geometry._checks.check_intrinsics``)."""
    K = K.double()
    fx, fy, cx, cy = K[:, 0, 0], K[:, 1, 1], K[:, 0, 2], K[:, 1, 2]
    reach_x = torch.maximum(cx.abs(), (width - 1 - cx).abs()) / fx
    reach_y = torch.maximum(cy.abs(), (height - 1 - cy).abs()) / fy
    return bool(
        (K[:, 0, 1] == 0).all()
        and (fx >= MIN_FOCAL_LENGTH).all()
        and (fy >= MIN_FOCAL_LENGTH).all()
        and (reach_x <= MAX_NORMALIZED_COORDINATE).all()
        and (reach_y <= MAX_NORMALIZED_COORDINATE).all()
    )


def _shape(generator: torch.Generator) -> tuple[int, int, int]:
    return tuple(int(torch.randint(1, n, (), generator=generator)) for n in (4, 9, 9))


def _dtype(generator: torch.Generator) -> torch.dtype:
    return DTYPES[int(torch.randint(len(DTYPES), (), generator=generator))]


def _finite(name: str, x: torch.Tensor | None, problems: list[str]) -> None:
    if x is None:
        problems.append(f"{name} is None")
    elif not bool(torch.isfinite(x).all()):
        problems.append(f"{name}: {int((~torch.isfinite(x)).sum())} non-finite")


def fuzz_motion_maps(seed: int) -> list[str]:
    """One fuzzed batch of motion_maps; returns what went wrong (empty: nothing)."""
    generator = torch.Generator().manual_seed(seed)
    batch, height, width = _shape(generator)
    dtype = _dtype(generator)
    K = _camera(generator, batch, height, width, torch.float64 if seed % 3 == 0 else torch.float32)
    if seed % 5 == 0:
        K = _to(K, dtype) if dtype != torch.float16 else K
    flow = _extreme_field(generator, (batch, 2, height, width), 1e-6, 1e300)
    flow = _sprinkle(generator, flow, [float("nan"), float("inf"), -float("inf")], 0.02)
    depth = _log_uniform(generator, (batch, 1, 1, 1), 1e-30, 1e300) * torch.rand(
        batch, 1, height, width, generator=generator, dtype=torch.float64
    )
    depth = _sprinkle(generator, depth, [0.0, -1.0, 1e38, 1e300, float("nan"), float("inf")], 0.05)
    flow, depth = _to(flow, dtype), _to(depth, dtype)
    fill = [0.0, -7.0, 1e4][seed % 3]
    eps = [1e-3, MIN_EPS, 0.05][(seed // 3) % 3]
    k_grad = seed % 4 == 0  # learned intrinsics: autograd of the expressions instead of the hand-written pass
    flow.requires_grad_(True)
    depth.requires_grad_(True)
    K.requires_grad_(k_grad)
    problems: list[str] = []
    if not _camera_in_domain(K.detach(), height, width):
        return problems + _refuses_camera(
            lambda: motion_maps(flow, depth, K, return_mask=True, fill_value=fill, eps=eps)
        )
    maps, mask = motion_maps(flow, depth, K, return_mask=True, fill_value=fill, eps=eps)
    _finite("maps", maps, problems)
    if bool((maps[~mask] != fill).any()):
        problems.append(f"{int((maps[~mask] != fill).sum())} invalid entries differ from fill_value")
    weights = torch.randn(1, 7, 1, 1, generator=generator, dtype=torch.float64).to(maps.dtype)
    (maps * weights).float().sum().backward()
    _finite("flow.grad", flow.grad, problems)
    _finite("depth.grad", depth.grad, problems)
    if k_grad:
        _finite("camera_matrix.grad", K.grad, problems)
    nothing_valid = ~mask.any(dim=1, keepdim=True)
    if flow.grad is not None and bool(((flow.grad != 0) & nothing_valid).any()):
        problems.append("flow.grad non-zero where no map is valid")
    no_translation = ~mask[:, :4].any(dim=1, keepdim=True)
    if depth.grad is not None and bool(((depth.grad != 0) & no_translation).any()):
        problems.append("depth.grad non-zero where no translation map is valid")
    return [f"seed {seed} ({dtype}, k_grad={k_grad}): {p}" for p in problems]


def fuzz_rigid_flow(seed: int) -> list[str]:
    """One fuzzed batch of rigid_flow."""
    generator = torch.Generator().manual_seed(seed)
    batch, height, width = _shape(generator)
    dtype = _dtype(generator)
    K = _camera(generator, batch, height, width, torch.float32 if seed % 2 else torch.float64)
    depth = _log_uniform(generator, (batch, 1, 1, 1), 1e-30, 1e300) * torch.rand(
        batch, 1, height, width, generator=generator, dtype=torch.float64
    )
    depth = _sprinkle(generator, depth, [0.0, -1.0, 1e38, 1e300, float("nan"), float("inf")], 0.05)
    vector = torch.randn(batch, 6, generator=generator, dtype=torch.float64)
    vector[:, :3] *= _log_uniform(generator, (batch, 1), 1e-6, 1e300)
    vector[:, 3:] *= _log_uniform(generator, (batch, 1), 1e-6, 3.0)
    T_rel = _to(pose_from_vector(_to(vector, torch.float64)), dtype)
    depth = _to(depth, dtype).requires_grad_(True)
    min_depth = [1e-6, 1e-3, 0.5][seed % 3]
    problems: list[str] = []
    if not _camera_in_domain(K, height, width):
        return problems + _refuses_camera(lambda: rigid_flow(depth, T_rel, K, min_depth=min_depth))
    flow, valid = rigid_flow(depth, T_rel, K, min_depth=min_depth)
    _finite("flow", flow, problems)
    if bool(((flow != 0) & ~valid).any()):
        problems.append("invalid pixels with non-zero flow")
    weights = torch.randn(1, 2, 1, 1, generator=generator, dtype=torch.float64).to(flow.dtype)
    (flow * weights).float().sum().backward()
    _finite("depth.grad", depth.grad, problems)
    if depth.grad is not None and bool(((depth.grad != 0) & ~valid).any()):
        problems.append("depth.grad non-zero at invalid pixels")
    return [f"seed {seed} ({dtype}): {p}" for p in problems]


def fuzz_warp_by_flow(seed: int) -> list[str]:
    """One fuzzed batch of warp_by_flow."""
    generator = torch.Generator().manual_seed(seed)
    batch, height, width = _shape(generator)
    dtype = _dtype(generator)
    image = _to(torch.rand(batch, 2, height, width, generator=generator, dtype=torch.float64), dtype)
    flow = _extreme_field(generator, (batch, 2, height, width), 1e-6, 1e300)
    flow = _to(_sprinkle(generator, flow, [float("nan"), float("inf"), -float("inf")], 0.02), dtype)
    image.requires_grad_(True)
    flow.requires_grad_(True)
    mode = ["bilinear", "nearest"][seed % 2]
    padding = ["zeros", "border", "reflection"][seed % 3]
    problems: list[str] = []
    warped = warp_by_flow(image, flow, mode=mode, padding_mode=padding)
    _finite("warped", warped, problems)
    if bool(((warped < -1e-3) | (warped > 1 + 1e-2)).any()):
        problems.append("warped values outside the image's range [0, 1]")
    warped.float().sum().backward()
    _finite("image.grad", image.grad, problems)
    _finite("flow.grad", flow.grad, problems)
    return [f"seed {seed} ({dtype}, {mode}, {padding}): {p}" for p in problems]


def test_motion_maps_overflowing_flow_and_depth_are_invalid_and_filled(dtype):
    """Finite flow and depth whose products overflow: masked, exactly ``fill_value``, finite gradients.

    At the smallest accepted focal length (1e-3 px), pixel 0's flow of half the dtype's largest value lands
    at x' = inf in the old arithmetic (where 0 depth times inf gave NaN, kept with ``fill_value = 0``).
    """
    big = torch.finfo(dtype).max / 2
    K = torch.tensor([[[1e-3, 0.0, 1.0], [0.0, 1e-3, 0.0], [0.0, 0.0, 1.0]]], dtype=dtype)  # x = -1e3, 0, 1e3
    flow = torch.tensor([[[[big, 0.5, -1.0]], [[0.0, 0.0, 0.0]]]], dtype=dtype)  # x' = inf, 500, 0
    depth = torch.tensor([[[[0.0, 1e30, 5.0]]]], dtype=dtype)
    for fill in (0.0, -7.0):
        f, d = flow.clone().requires_grad_(True), depth.clone().requires_grad_(True)
        maps, mask = motion_maps(f, d, K, return_mask=True, fill_value=fill)
        expected_mask = torch.tensor(
            [[False, False, True], [False, False, True], [False, False, False], [False, False, False]]
            + [[False, True, True], [False, True, True], [False, False, False]]
        )
        assert (mask[0, :, 0] == expected_mask).all()
        assert torch.isfinite(maps).all() and (maps[~mask] == fill).all()
        assert_close(maps[0, 0, 0, 2], torch.tensor(5000.0, dtype=dtype))  # t_x = -d dx
        assert maps[0, 1, 0, 2] == 0.0  # t_y
        assert_close(maps[0, 5, 0, 1], torch.tensor(-math.atan2(500.0, 1.0), dtype=dtype))
        assert_close(maps[0, 5, 0, 2], torch.tensor(math.atan2(1000.0, 1.0), dtype=dtype))
        (maps * torch.linspace(-1, 1, 7, dtype=dtype).view(1, 7, 1, 1)).sum().backward()
        assert torch.isfinite(f.grad).all() and torch.isfinite(d.grad).all()
        assert (f.grad[..., 0] == 0).all() and (d.grad[..., :2] == 0).all()


def test_rigid_flow_half_precision_saturates_values_and_gradients():
    """float16: a flow of -5e5 px and its gradient 5e5 px/m saturate at -65504 / 65504 instead of inf."""
    K = torch.tensor([[[5e4, 0.0, 1.0], [0.0, 5e4, 1.0], [0.0, 0.0, 1.0]]])
    T_rel = torch.eye(4)[None]
    T_rel[0, 0, 3] = 10.0  # du = -fx t / d = -5e5 px, d du / d d = fx t / d^2 = 5e5
    depth = torch.ones(1, 1, 3, 3, dtype=torch.float16, requires_grad=True)
    flow, valid = rigid_flow(depth, T_rel.half(), K.half())
    limit = torch.finfo(torch.float16).max
    assert flow.dtype == torch.float16 and valid.all()
    assert (flow[:, 0] == -limit).all() and (flow[:, 1] == 0).all()
    flow[:, 0].float().sum().neg().backward()  # the saturated entries pass no gradient: 0
    assert torch.isfinite(depth.grad).all()
    depth.grad = None
    flow, _ = rigid_flow(
        depth, T_rel, K
    )  # float32 flow, float16 depth: the gradient saturates on the way back
    flow[:, 0].sum().backward()
    assert (depth.grad == limit).all()


def test_rigid_flow_extreme_depth_and_translation_are_finite():
    """Depths up to float32's largest value and a 1e30 m translation: finite flow and depth gradients."""
    K = torch.tensor([[[300.0, 0.0, 1.5], [0.0, 300.0, 1.0], [0.0, 0.0, 1.0]]])
    depth = torch.tensor([[[[1e-30, 1e-3, 3e38, 1e9], [2.0, 1e30, 5.0, 1e10]]]], requires_grad=True)
    for translation in ((0.1, -0.2, 0.3), (1e30, 0.0, -1e30), (0.0, 0.0, -3e38)):
        T_rel = pose_from_vector(torch.tensor([[*translation, 0.01, -0.02, 0.03]]))
        flow, valid = rigid_flow(depth, T_rel, K)
        assert torch.isfinite(flow).all() and (flow[~valid.expand_as(flow)] == 0).all()
        assert not valid[0, 0, 0, 2] and not valid[0, 0, 1, 1]  # depths beyond 1e10 m are unknown
        depth.grad = None
        flow.sum().backward()
        assert torch.isfinite(depth.grad).all() and (depth.grad[~valid] == 0).all()


@pytest.mark.parametrize("padding_mode", ["zeros", "border", "reflection"])
def test_warp_by_flow_extreme_flow_is_finite(padding_mode):
    """Flows of float32's largest magnitude (the old normalization overflowed to inf, and grid_sample's
    backward pass crashed on it with reflection padding)."""
    limit = torch.finfo(torch.float32).max
    image = torch.rand(3, 2, 1, 2, generator=torch.Generator().manual_seed(0), requires_grad=True)
    flow = torch.tensor([[[[-limit, limit]], [[-limit, -limit]]], [[[-limit, 1.0]], [[-limit, 0.0]]]])
    flow = torch.cat((flow, torch.full((1, 2, 1, 2), limit))).requires_grad_(True)
    warped = warp_by_flow(image, flow, padding_mode=padding_mode)
    assert torch.isfinite(warped).all()
    if padding_mode == "zeros":
        assert (warped[0] == 0).all() and (warped[2] == 0).all()
    warped.sum().backward()
    assert torch.isfinite(image.grad).all() and torch.isfinite(flow.grad).all()


FUZZERS = {"motion_maps": fuzz_motion_maps, "rigid_flow": fuzz_rigid_flow, "warp_by_flow": fuzz_warp_by_flow}


def _run(fuzzer, seeds) -> list[str]:
    problems = []
    for seed in seeds:
        problems += fuzzer(seed)
    return problems


@pytest.mark.parametrize("name", list(FUZZERS))
def test_fuzz_sample(name):
    """300 fuzzed batches per op (about a second each)."""
    problems = _run(FUZZERS[name], range(300))
    assert not problems, f"{len(problems)} problems, first: " + "; ".join(problems[:5])


@pytest.mark.slow
def test_fuzz_many_batches():
    """10,000 fuzzed batches of each op (``MOVO_SLOW=1``; about a minute per op on one core)."""
    count = int(os.environ.get("MOVO_FUZZ_BATCHES", "10000"))
    for name, fuzzer in FUZZERS.items():
        start = time.perf_counter()
        problems = _run(fuzzer, range(1000, 1000 + count))
        seconds = time.perf_counter() - start
        print(f"{name}: {count} batches in {seconds:.1f} s, {len(problems)} problems")
        assert not problems, f"{name}: {len(problems)} problems, first: " + "; ".join(problems[:5])
