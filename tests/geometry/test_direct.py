"""movo.geometry.align_rgbd: direct photometric + geometric RGB-D alignment.

The pairs are rendered in closed form: a textured, tilted plane seen from two poses (ray-plane
intersection per pixel), so intensities and depth of both frames are exactly consistent with the pose.
"""

import math

import pytest
import torch

from movo.geometry import (
    align_rgbd,
    inverse_pose,
    pose_from_vector,
    pose_to_vector,
    rgbd_residuals,
    solve_pose,
)
from movo.geometry.flow import rigid_flow

K = torch.tensor([[[120.0, 0.0, 79.5], [0.0, 120.0, 59.5], [0.0, 0.0, 1.0]]], dtype=torch.float64)
SIZE = (120, 160)


def texture(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """Smooth intensity in [0.1, 0.9] of a point (x, y) on the plane (metres)."""
    return (
        0.5 + 0.15 * torch.sin(5 * x + 2 * y) + 0.15 * torch.cos(4 * y - 2 * x) + 0.1 * torch.sin(8 * x * y)
    )


def render(T_w_c: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(1, 3, H, W) image and (1, 1, H, W) depth of camera T_w_c looking at the plane z = 2 + 0.3 x."""
    height, width = SIZE
    v, u = torch.meshgrid(
        torch.arange(height, dtype=torch.float64), torch.arange(width, dtype=torch.float64), indexing="ij"
    )
    rays = torch.stack([(u - K[0, 0, 2]) / K[0, 0, 0], (v - K[0, 1, 2]) / K[0, 1, 1], torch.ones_like(u)], -1)
    R, t = T_w_c[:3, :3], T_w_c[:3, 3]
    directions = rays @ R.T  # H x W x 3, world
    normal = torch.tensor([-0.3, 0.0, 1.0], dtype=torch.float64)
    s = (2.0 - normal @ t) / (directions @ normal)  # ray parameter; the camera z of the point is s
    points = t + s[..., None] * directions
    image = texture(points[..., 0], points[..., 1])
    return image.expand(3, height, width)[None].clone(), s[None, None].clone()


def pair(motion: list[float]) -> tuple[torch.Tensor, ...]:
    T_rel = pose_from_vector(torch.tensor([motion], dtype=torch.float64))
    image, depth = render(torch.eye(4, dtype=torch.float64))
    image_next, depth_next = render(T_rel[0])
    return image, image_next, depth, depth_next, T_rel


def errors(T: torch.Tensor, T_true: torch.Tensor) -> tuple[float, float]:
    e = pose_to_vector(inverse_pose(T_true) @ T)[0]
    return float(e[:3].norm()), float(e[3:].norm())


MOTION = [0.03, -0.02, 0.05, 0.02, -0.015, 0.01]  # metres and radians (about 1.5 deg)


@pytest.mark.parametrize("geometric_weight", [0.0, 1.0])
def test_converges_to_the_truth_on_an_exact_pair(geometric_weight):
    image, image_next, depth, depth_next, T_true = pair(MOTION)
    start = torch.eye(4, dtype=torch.float64)[None]
    assert errors(start, T_true)[0] > 0.05
    result = align_rgbd(
        image,
        image_next,
        depth,
        K,
        depth_next=depth_next,
        geometric_weight=geometric_weight,
        iterations=30,
        tolerance=1e-12,
    )
    t_error, r_error = errors(result.T_rel, T_true)
    # the floor is bilinear interpolation of frame t+1 (about 2e-4 in intensity on this texture)
    assert t_error < 1e-4 and r_error < 3e-5  # of a 6 cm, 1.8 deg motion
    assert float(result.inlier_fraction[0]) > 0.7
    assert float(result.photometric_rmse[0]) < 1e-3
    residuals, defined = rgbd_residuals(image, image_next, depth, K, result.T_rel)
    assert float(residuals[defined].pow(2).mean().sqrt()) < 1e-3  # the minimised quantity: ~0 at the truth


def test_depth_term_alone_constrains_the_motion():
    # a flat grey image: the photometric term has no gradient; the plane's depth still fixes the
    # translation along its normal (sliding along the plane stays unobservable)
    image, image_next, depth, depth_next, T_true = pair([0.0, 0.0, 0.05, 0.0, 0.0, 0.0])
    flat = torch.full_like(image, 0.5)
    normal = torch.tensor([-0.3, 0.0, 1.0], dtype=torch.float64) / math.hypot(0.3, 1.0)
    result = align_rgbd(
        flat, flat, depth, K, depth_next=depth_next, geometric_weight=1.0, iterations=30, tolerance=1e-12
    )
    assert abs(float(result.T_rel[0, :3, 3] @ normal) - 0.05 / math.hypot(0.3, 1.0)) < 1e-4
    photometric_only = align_rgbd(flat, flat, depth, K, depth_next=depth_next, geometric_weight=0.0)
    assert float(photometric_only.T_rel[0, :3, 3].norm()) < 1e-9  # nothing to align: stays at the start


def test_refines_a_solve_on_biased_flow():
    # flow scaled by 0.97 (a typical estimator bias on large motion) biases the flow solve; the direct
    # alignment started there compares the images themselves and removes the bias
    image, image_next, depth, depth_next, T_true = pair(MOTION)
    flow, _ = rigid_flow(depth.float(), T_true.float(), K.float())
    biased = solve_pose(0.97 * flow.double(), depth, K, iterations=30)
    refined = align_rgbd(image, image_next, depth, K, depth_next=depth_next, initial_T_rel=biased).T_rel
    t_biased, r_biased = errors(biased, T_true)
    t_refined, r_refined = errors(refined, T_true)
    assert t_biased > 1e-3
    assert t_refined < 0.05 * t_biased and r_refined < 0.05 * r_biased


def test_blur_and_noise_do_better_than_the_flow_solve_on_blurred_flow():
    torch.manual_seed(0)
    image, image_next, depth, depth_next, T_true = pair(MOTION)
    kernel = torch.ones(3, 1, 1, 5, dtype=torch.float64) / 5  # horizontal motion blur, 5 px

    def blur(x):
        return torch.nn.functional.conv2d(
            torch.nn.functional.pad(x, (2, 2, 0, 0), mode="replicate"), kernel, groups=3
        )

    image_b = blur(image) + 0.01 * torch.randn_like(image)
    image_next_b = blur(image_next) + 0.01 * torch.randn_like(image)
    noisy_depth = depth * (1 + 0.005 * torch.randn_like(depth))
    flow, _ = rigid_flow(depth.float(), T_true.float(), K.float())
    flow = 0.97 * flow.double() + 0.3 * torch.randn_like(flow.double())
    start = solve_pose(flow, noisy_depth, K, iterations=30)
    refined = align_rgbd(
        image_b, image_next_b, noisy_depth, K, depth_next=depth_next, initial_T_rel=start
    ).T_rel
    assert errors(refined, T_true)[0] < 0.5 * errors(start, T_true)[0]


@pytest.mark.parametrize("geometric_weight", [0.0, 1.0])
def test_a_brightness_change_is_estimated_with_the_pose(geometric_weight):
    # frame t+1 brighter by a gain of 1.08 and a bias of 0.03 (auto exposure): the plain photometric term
    # takes the change for motion; with brightness=True the pose and the change are both recovered
    image, image_next, depth, depth_next, T_true = pair(MOTION)
    brighter = 1.08 * image_next + 0.03
    options = {"depth_next": depth_next, "geometric_weight": geometric_weight, "iterations": 10}
    plain = align_rgbd(image, brighter, depth, K, **options)
    compensated = align_rgbd(image, brighter, depth, K, brightness=True, **options)
    assert torch.equal(plain.brightness, torch.tensor([[1.0, 0.0]], dtype=torch.float64))
    assert torch.allclose(
        compensated.brightness, torch.tensor([[1.08, 0.03]], dtype=torch.float64), atol=1e-3
    )
    t_plain, _ = errors(plain.T_rel, T_true)
    t_error, r_error = errors(compensated.T_rel, T_true)
    assert t_plain > 4e-3
    assert t_error < 2e-4 and r_error < 1e-4
    # unchanged brightness: the estimate stays at (1, 0) and the pose at the plain alignment's
    same = align_rgbd(image, image_next, depth, K, brightness=True, **options)
    assert torch.allclose(same.brightness, torch.tensor([[1.0, 0.0]], dtype=torch.float64), atol=1e-3)
    assert errors(same.T_rel, T_true)[0] < 2e-4


def test_the_information_with_brightness_is_the_poses_marginal():
    # an unknown gain and bias can only take information away from the pose: H_pose - H_marginal >= 0
    # (one step from the truth: both systems are built from the same residuals and weights)
    image, image_next, depth, depth_next, T_true = pair(MOTION)
    options = {"depth_next": depth_next, "iterations": (0, 0, 1), "initial_T_rel": T_true}
    full = align_rgbd(image, image_next, depth, K, **options).information[0]
    marginal = align_rgbd(image, image_next, depth, K, brightness=True, **options).information[0]
    assert torch.allclose(marginal, marginal.T, rtol=1e-8, atol=1e-8)
    assert float(torch.linalg.eigvalsh(marginal).min()) > 0
    assert float(torch.linalg.eigvalsh(full - marginal).min()) > -1e-6 * float(torch.trace(full))
    assert float(torch.trace(full - marginal)) > 0


def test_keeps_the_start_without_usable_pixels():
    image, image_next, depth, depth_next, T_true = pair(MOTION)
    start = pose_from_vector(torch.tensor([[0.01, 0, 0, 0, 0, 0]], dtype=torch.float64))
    result = align_rgbd(image, image_next, torch.zeros_like(depth), K, initial_T_rel=start)
    assert torch.equal(result.T_rel, start)
    assert float(result.inlier_fraction[0]) == 0.0


def test_batch_equals_single_pairs():
    a = pair(MOTION)
    b = pair([-0.02, 0.01, 0.03, -0.01, 0.02, 0.0])
    batched = align_rgbd(
        *(torch.cat([x, y]) for x, y in zip(a[:3], b[:3], strict=True)),
        K.expand(2, 3, 3),
        depth_next=torch.cat([a[3], b[3]]),
    )
    single = align_rgbd(*b[:3], K, depth_next=b[3])
    assert torch.equal(batched.T_rel[1:], single.T_rel)


def test_differentiable_in_depth():
    image, image_next, depth, depth_next, T_true = pair(MOTION)
    depth = depth.clone().requires_grad_(True)
    T = align_rgbd(image, image_next, depth, K, depth_next=depth_next, iterations=5).T_rel
    (T[0, :3, 3].sum()).backward()
    assert (
        depth.grad is not None
        and bool(torch.isfinite(depth.grad).all())
        and float(depth.grad.abs().sum()) > 0
    )


@pytest.mark.parametrize(
    ("option", "value", "match"),
    [
        ("levels", 0, "levels"),
        ("iterations", -1, "iterations"),
        ("geometric_weight", -1.0, "geometric_weight"),
        ("nu", 0.0, "nu"),
        ("geometric_weight", math.nan, "geometric_weight"),
    ],
)
def test_bad_options_are_named(option, value, match):
    image, image_next, depth, depth_next, _ = pair(MOTION)
    with pytest.raises(ValueError, match=match):
        align_rgbd(image, image_next, depth, K, **{option: value})


def test_bad_shapes_are_named():
    image, image_next, depth, depth_next, _ = pair(MOTION)
    with pytest.raises(ValueError, match="depth"):
        align_rgbd(image, image_next, depth[:, :, :10], K)


def test_information_is_symmetric_positive_definite_and_grows_with_pixels():
    image, image_next, depth, depth_next, _ = pair(MOTION)
    few = align_rgbd(image, image_next, depth, K, depth_next=depth_next, max_pixels=1000).information[0]
    many = align_rgbd(image, image_next, depth, K, depth_next=depth_next, max_pixels=8000).information[0]
    for H in (few, many):
        assert torch.allclose(H, H.T, rtol=1e-10, atol=1e-10)
        assert float(torch.linalg.eigvalsh(H).min()) > 0
    assert float(torch.trace(many)) > 3 * float(torch.trace(few))  # summed over about 6x the pixels


def test_frame_cache_gives_the_same_result_and_is_reused():
    image, image_next, depth, depth_next, _ = pair(MOTION)
    plain = align_rgbd(image, image_next, depth, K, depth_next=depth_next)
    cache: dict = {}
    first = align_rgbd(image, image_next, depth, K, depth_next=depth_next, frame_cache=cache)
    entries = {key: value[2] for key, value in cache.items()}
    second = align_rgbd(image, image_next, depth, K, depth_next=depth_next, frame_cache=cache)
    assert torch.equal(plain.T_rel, first.T_rel) and torch.equal(first.T_rel, second.T_rel)
    # frame t's grey and depth levels, frame t+1's and its stack
    assert len(entries) == 5 and all(cache[key][2] is value for key, value in entries.items())  # reused
    # frame t+1 as frame t of the next pair: its levels are taken from the cache, with the same result
    backwards = align_rgbd(image_next, image, depth_next, K, depth_next=depth, frame_cache=cache)
    assert len(cache) == 6  # one new entry: frame t's stack
    assert torch.equal(backwards.T_rel, align_rgbd(image_next, image, depth_next, K, depth_next=depth).T_rel)
    # levels are kept per working precision: frame t+1's, built in float64 for a float64 frame t, are not
    # served to a float32 frame t
    single = image_next.float(), depth_next.float()
    align_rgbd(image, single[0], depth, K, depth_next=single[1], frame_cache=cache)
    reused = align_rgbd(*single[:1], image.float(), single[1], K, depth_next=depth.float(), frame_cache=cache)
    plain_single = align_rgbd(*single[:1], image.float(), single[1], K, depth_next=depth.float())
    assert torch.equal(reused.T_rel, plain_single.T_rel)
    depth_next.mul_(1.01)  # an input changed in place is not taken from the cache
    changed = align_rgbd(image, image_next, depth, K, depth_next=depth_next, frame_cache=cache)
    assert not torch.equal(changed.T_rel, first.T_rel)
    assert torch.equal(changed.T_rel, align_rgbd(image, image_next, depth, K, depth_next=depth_next).T_rel)
