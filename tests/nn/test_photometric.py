"""PhotometricLoss: minimal at the true pose (exact, synthetic and real pairs), gradients, masks."""

from __future__ import annotations

import math
import warnings

import pytest
import torch

from movo.geometry import pose_from_vector, pose_to_vector
from movo.nn import PhotometricLoss, photometric_error, photometric_loss

CM, DEG = 0.01, math.radians(1.0)


def _camera(height: int, width: int, focal: float = 20.0, dtype=torch.float32) -> torch.Tensor:
    return torch.tensor(
        [[[focal, 0.0, (width - 1) / 2], [0.0, focal, (height - 1) / 2], [0.0, 0.0, 1.0]]], dtype=dtype
    )


def _smooth_image(height: int, width: int, dtype=torch.float32) -> torch.Tensor:
    v, u = torch.meshgrid(torch.arange(height, dtype=dtype), torch.arange(width, dtype=dtype), indexing="ij")
    channels = [
        0.5 + 0.3 * torch.sin(0.7 * u + 0.3 * v),
        0.5 + 0.3 * torch.cos(0.5 * v - 0.2 * u),
        0.5 + 0.2 * torch.sin(0.4 * u * 0.5 + 0.6 * v),
    ]
    return torch.stack(channels)[None]


def _batch(sample: dict) -> dict:
    return {k: v[None] if torch.is_tensor(v) else v for k, v in sample.items()}


def _perturbed(T_rel: torch.Tensor, dof: int, amount: float) -> torch.Tensor:
    vector = pose_to_vector(T_rel.double()).clone()
    vector[:, dof] += amount
    return pose_from_vector(vector).to(T_rel.dtype)


def test_convention_integer_shift_of_a_plane_is_reconstructed_exactly():
    # Fronto-parallel plane at 2 m, camera 0.2 m to the right, f = 20: the scene moves 2 px left, so frame
    # t+1 is frame t shifted by 2 columns; the warp reproduces frame t exactly where it lands inside.
    height, width = 10, 16
    image = _smooth_image(height, width)
    image_next = torch.zeros_like(image)
    image_next[..., : width - 2] = image[..., 2:]
    T_rel = torch.eye(4)[None]
    T_rel[0, 0, 3] = 0.2
    depth = torch.full((1, 1, height, width), 2.0)
    loss, maps = photometric_loss(
        image, image_next, depth, T_rel, _camera(height, width), auto_mask=False, return_maps=True
    )
    # pixels u >= 2 land at u - 2 (inside) and are reconstructed exactly; u < 2 leave the image and cost
    # their unwarped error
    expected = torch.ones(1, 1, height, width, dtype=torch.bool)
    expected[..., :2] = False
    assert torch.equal(maps["geometric"], expected)
    assert maps["error"][..., 2:].abs().max() < 1e-5
    unwarped = photometric_error(image, image_next)[..., :2]
    assert loss.item() == pytest.approx(unwarped.sum().item() / (height * width), rel=1e-5)
    wrong = T_rel.clone()
    wrong[0, 0, 3] = 0.1
    assert photometric_loss(image, image_next, depth, wrong, _camera(height, width), auto_mask=False) > 0.01


def test_convention_no_kept_pixel_gives_exact_zero_with_finite_gradient():
    image = torch.rand(1, 3, 8, 8)
    pose = torch.tensor([[0.1, 0.0, 0.0, 0.0, 0.0, 0.0]], requires_grad=True)
    loss = photometric_loss(
        image, torch.rand(1, 3, 8, 8), torch.zeros(1, 1, 8, 8), pose_from_vector(pose), _camera(8, 8)
    )
    loss.backward()
    assert loss.item() == 0.0 and torch.equal(pose.grad, torch.zeros_like(pose))


def test_convention_auto_mask_drops_pixels_the_unwarped_frame_explains():
    # Static camera (frame t+1 equals frame t) while the pose claims a motion: every warped error is above
    # the unwarped one (0), so the automatic mask keeps nothing; without it the loss is positive.
    image = _smooth_image(12, 16)
    depth = torch.full((1, 1, 12, 16), 2.0)
    T_rel = pose_from_vector(torch.tensor([[0.05, 0.0, 0.0, 0.0, 0.0, 0.0]]))
    K = _camera(12, 16)
    assert photometric_loss(image, image, depth, T_rel, K, auto_mask=True).item() == 0.0
    assert photometric_loss(image, image, depth, T_rel, K, auto_mask=False).item() > 0.01


def test_convention_sending_every_pixel_out_of_view_costs_the_unwarped_error():
    image, image_next = _smooth_image(12, 16), _smooth_image(12, 16).roll(1, dims=-1)
    depth, K = torch.full((1, 1, 12, 16), 2.0), _camera(12, 16)
    pose = torch.tensor([[50.0, 0.0, 0.0, 0.0, 0.0, 0.0]], requires_grad=True)
    loss = photometric_loss(image, image_next, depth, pose_from_vector(pose), K)
    loss.backward()
    assert loss.item() == pytest.approx(photometric_error(image, image_next).mean().item(), rel=1e-5)
    assert torch.equal(pose.grad, torch.zeros_like(pose))
    truth = pose_from_vector(torch.tensor([[-0.1, 0.0, 0.0, 0.0, 0.0, 0.0]]))  # flow +1 px: what roll did
    assert photometric_loss(image, image_next, depth, truth, K) < 0.5 * loss


def test_masks_pass_no_gradient_from_pixels_without_depth_or_outside_the_image():
    height, width = 12, 16
    image = _smooth_image(height, width).requires_grad_(True)
    image_next = _smooth_image(height, width).roll(1, dims=-1)
    depth = torch.full((1, 1, height, width), 2.0)
    depth[..., 3:6, 5:9] = 0.0  # a hole
    depth[..., 8, 10] = float("nan")
    depth.requires_grad_(True)
    T_rel = pose_from_vector(torch.tensor([[0.35, 0.0, 0.0, 0.0, 0.0, 0.02]]))  # about 3.5 px: columns leave
    loss, maps = photometric_loss(
        image, image_next, depth, T_rel, _camera(height, width), auto_mask=False, return_maps=True
    )
    loss.backward()
    dropped = ~maps["geometric"]
    measured = torch.isfinite(depth.detach()) & (depth.detach() > 0)
    assert (~measured).sum() == 13 and (dropped & measured).sum() >= 2 * height  # both kinds are present
    assert torch.all(image.grad[dropped.expand(-1, 3, -1, -1)] == 0)
    assert torch.all(depth.grad[dropped] == 0) and torch.isfinite(depth.grad).all()
    assert image.grad[maps["geometric"].expand(-1, 3, -1, -1)].abs().sum() > 0
    # changing the pixels without depth does not change the loss
    image2 = image.detach().clone()
    image2[(~measured).expand(-1, 3, -1, -1)] = 0.123
    again = photometric_loss(
        image2, image_next, depth.detach(), T_rel, _camera(height, width), auto_mask=False
    )
    assert again.item() == pytest.approx(loss.item(), abs=1e-7)


@pytest.mark.parametrize("axis, shift", [(0, 2), (0, -2), (1, 2), (1, -2)])
def test_convention_pixels_landing_beyond_the_last_column_or_row_are_outside(axis, shift):
    # Fronto-parallel plane at 2 m, f = 20: a camera translation of -0.1 * shift m along x (axis 0) or y
    # (axis 1) moves every pixel by exactly `shift` px. Pixel centres run 0 .. W-1 (0 .. H-1): a pixel
    # that lands on W (H) or beyond, or below 0, is outside the image.
    height, width = 10, 16
    image = _smooth_image(height, width)
    T_rel = torch.eye(4)[None]
    T_rel[0, axis, 3] = -0.1 * shift
    depth = torch.full((1, 1, height, width), 2.0)
    _, maps = photometric_loss(
        image, image, depth, T_rel, _camera(height, width), auto_mask=False, return_maps=True
    )
    index = torch.arange(width if axis == 0 else height)
    inside = (index + shift >= 0) & (index + shift <= len(index) - 1)
    expected = (inside.view(1, 1, 1, width) if axis == 0 else inside.view(1, 1, height, 1)).expand(
        1, 1, height, width
    )
    assert torch.equal(maps["geometric"], expected)


def test_convention_invalid_pixels_count_as_pixels_without_depth():
    height, width = 12, 16
    image = _smooth_image(height, width)
    image_next = _smooth_image(height, width).roll(1, dims=-1)
    depth = 2.0 + 0.1 * _smooth_image(height, width)[:, :1]
    valid = torch.ones(1, 1, height, width, dtype=torch.bool)
    valid[..., 2:7, 3:11] = False
    T_rel = pose_from_vector(torch.tensor([[-0.08, 0.01, 0.0, 0.0, 0.0, 0.01]]))
    K = _camera(height, width)
    loss, maps = photometric_loss(image, image_next, depth, T_rel, K, valid, return_maps=True)
    assert not maps["geometric"][~valid].any()
    without_depth = photometric_loss(image, image_next, torch.where(valid, depth, 0.0), T_rel, K)
    assert loss.item() == pytest.approx(without_depth.item(), rel=1e-6)
    assert loss.item() != pytest.approx(photometric_loss(image, image_next, depth, T_rel, K).item(), rel=1e-3)


def test_gradcheck_pose_float64():
    height, width = 8, 10
    image = _smooth_image(height, width, torch.float64)
    image_next = _smooth_image(height, width, torch.float64).roll(1, dims=-2) * 0.9 + 0.05
    depth = 2.0 + 0.1 * _smooth_image(height, width, torch.float64)[:, :1]
    K = _camera(height, width, focal=8.0, dtype=torch.float64)

    def loss_of_pose(vector):
        return photometric_loss(image, image_next, depth, pose_from_vector(vector), K, auto_mask=False)

    vector = torch.tensor(
        [[0.013, -0.021, 0.017, 0.011, -0.007, 0.009]], dtype=torch.float64, requires_grad=True
    )
    assert torch.autograd.gradcheck(loss_of_pose, (vector,), eps=1e-6, atol=1e-6)


def test_gradcheck_depth_float64():
    height, width = 6, 7
    image = _smooth_image(height, width, torch.float64)
    image_next = _smooth_image(height, width, torch.float64).roll(1, dims=-1)
    K = _camera(height, width, focal=8.0, dtype=torch.float64)
    T_rel = pose_from_vector(torch.tensor([[0.05, 0.01, 0.02, 0.01, 0.02, 0.0]], dtype=torch.float64))
    depth = (2.0 + 0.1 * _smooth_image(height, width, torch.float64)[:, :1]).requires_grad_(True)

    def loss_of_depth(d):
        return photometric_loss(image, image_next, d, T_rel, K, auto_mask=False)

    assert torch.autograd.gradcheck(loss_of_depth, (depth,), eps=1e-6, atol=1e-6)


def test_module_equals_functional_and_reads_the_batch():
    from movo.data import SyntheticDataset

    batch = _batch(SyntheticDataset("indoor", sequence_length=3, image_size=(24, 40), seed=3)[0])
    T_rel = _perturbed(batch["T_rel"], 2, 0.05)
    expected = photometric_loss(
        batch["image"], batch["image_next"], batch["depth"], T_rel, batch["camera_matrix"], batch["valid"]
    )
    assert PhotometricLoss()(batch, T_rel).item() == pytest.approx(expected.item())
    with pytest.raises(KeyError, match="depth"):
        PhotometricLoss()({k: v for k, v in batch.items() if k != "depth"}, T_rel)
    with pytest.raises(KeyError, match="depth_next"):
        PhotometricLoss(depth_weight=1.0)({k: v for k, v in batch.items() if k != "depth_next"}, T_rel)


def test_pyramid_is_the_mean_of_the_levels_on_resized_batches():
    from movo.data import SyntheticDataset
    from movo.sample import resize_sample

    batch = _batch(SyntheticDataset("indoor", sequence_length=3, image_size=(24, 40), seed=3)[0])
    T_rel = _perturbed(batch["T_rel"], 4, 0.05)
    single = PhotometricLoss()
    half = resize_sample(
        {k: batch[k] for k in ("image", "image_next", "depth", "valid", "camera_matrix")}, (12, 20)
    )
    expected = (single(batch, T_rel) + single(half, T_rel)) / 2
    assert PhotometricLoss(scales=2)(batch, T_rel).item() == pytest.approx(expected.item(), rel=1e-6)
    assert single(half, T_rel).item() != pytest.approx(single(batch, T_rel).item(), rel=1e-3)


@pytest.mark.parametrize("bad", [{"alpha": 1.5}, {"window_size": 4}, {"depth_weight": -1.0}, {"scales": 0}])
def test_exception_bad_arguments(bad):
    with pytest.raises(ValueError, match=next(iter(bad))):
        PhotometricLoss(**bad)


def test_exception_shapes():
    image = torch.rand(1, 3, 8, 8)
    with pytest.raises(ValueError, match="depth"):
        photometric_loss(image, image, torch.ones(1, 1, 8, 9), torch.eye(4)[None], _camera(8, 8))
    with pytest.raises(ValueError, match="image_next"):
        photometric_loss(
            image, torch.rand(1, 3, 8, 9), torch.ones(1, 1, 8, 8), torch.eye(4)[None], _camera(8, 8)
        )


def _assert_minimal_at_truth(batch: dict, loss: PhotometricLoss, amounts=(CM, DEG)) -> None:
    truth = loss(batch, batch["T_rel"]).item()
    for dof in range(6):
        step = amounts[0] if dof < 3 else amounts[1]
        for sign in (1.0, -1.0):
            perturbed = loss(batch, _perturbed(batch["T_rel"], dof, sign * step)).item()
            assert perturbed > truth, f"DoF {dof} {sign * step:+.4f}: {perturbed:.5f} <= truth {truth:.5f}"


def test_synthetic_pair_minimal_at_truth_and_growing_with_each_dof():
    from movo.data import SyntheticDataset

    dataset = SyntheticDataset("indoor", sequence_length=6, image_size=(48, 80), seed=1, stride=2)
    batch = _batch(dataset[0])
    loss = PhotometricLoss(auto_mask=False)
    truth = loss(batch, batch["T_rel"]).item()
    # near zero: what remains is the resampling error of point-sampled texture (< 1/30 of the intensities)
    assert truth < 0.03
    for dof in range(6):
        steps = (0.01, 0.03, 0.1) if dof < 3 else (math.radians(0.5), math.radians(1.5), math.radians(5))
        values = [loss(batch, _perturbed(batch["T_rel"], dof, s)).item() for s in steps]
        assert truth < values[0] < values[1] < values[2], (dof, truth, values)
    # Under the automatic mask, the per-pixel minimum with the unwarped error favours poses near the
    # identity when the true motion is itself below a centimetre (this pair: t_z = 5e-6 m), so the check
    # uses 2 cm there.
    _assert_minimal_at_truth(batch, PhotometricLoss(auto_mask=True), amounts=(2 * CM, DEG))


def test_depth_consistency_is_zero_for_the_true_pose_and_exact_depth():
    from movo.data import SyntheticDataset

    batch = _batch(SyntheticDataset("indoor", sequence_length=3, image_size=(24, 40), seed=2)[0])
    geometric = PhotometricLoss(alpha=0.0, auto_mask=False, depth_weight=1.0)
    photometric = PhotometricLoss(alpha=0.0, auto_mask=False)
    truth = geometric(batch, batch["T_rel"]) - photometric(batch, batch["T_rel"])
    assert truth.item() < 2e-3  # exact depth: bilinear sampling across depth edges is what remains
    moved = _perturbed(batch["T_rel"], 2, 0.2)
    assert (geometric(batch, moved) - photometric(batch, moved)).item() > 5 * truth.item() + 1e-3


def test_real_tum_pair_minimal_at_truth(data_root):
    from movo.data import TumRgbd

    root = data_root / "real" / "tum_rgbd" / "rgbd_dataset_freiburg1_rpy_200frames"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        dataset = TumRgbd(root, image_size=(120, 160), stride=2, depth_scale=5000.0)
    for index in (0, len(dataset) // 2):
        batch = _batch(dataset[index])
        _assert_minimal_at_truth(batch, PhotometricLoss())


def test_real_kitti_pair_minimal_at_truth(data_root):
    pytest.importorskip("cv2")
    from movo.data import KittiOdometry

    root = data_root / "real" / "kitti_odom_01_000000-000050"
    dataset = KittiOdometry(root, camera=0, depth="stereo", image_size=(94, 310))
    loss = PhotometricLoss()
    for index in (10, 45):
        batch = _batch(dataset[index])
        batch["image"] = batch["image"].expand(-1, 3, -1, -1)
        batch["image_next"] = batch["image_next"].expand(-1, 3, -1, -1)
        truth = loss(batch, batch["T_rel"]).item()
        # Rotations are resolved below 1 degree and the lateral / vertical translation below 10 cm. Along
        # t_z (1 m forward per frame) the photometric minimum sits 5-10 cm beyond the ground truth on
        # every pair of this excerpt. That is the depth's scale, not the loss: scaling depth by s moves a
        # forward motion's minimum to t / s, and StereoSGBM's road depth on these pairs lies 3-9 % below
        # a flat road seen from KITTI's 1.65 m mounting height (median over the bottom fifth of rows:
        # ratio 0.914 on pair 10, 0.972 on pair 45); matching at the full 1241x376 resolution and
        # resizing nearest leaves the minimum where it is (+5 cm, +10 cm). So the check there is that the
        # minimum over a grid lies within [0, +15] cm of the truth, and 10 cm (not 1 cm) for t_x, t_y.
        for dof in (0, 1, 3, 4, 5):
            step = 10 * CM if dof < 3 else DEG
            for sign in (1.0, -1.0):
                assert loss(batch, _perturbed(batch["T_rel"], dof, sign * step)).item() > truth, (index, dof)
        offsets = [-0.2, -0.1, -0.05, 0.0, 0.05, 0.1, 0.15, 0.25, 0.35]
        values = [loss(batch, _perturbed(batch["T_rel"], 2, d)).item() for d in offsets]
        assert 0.0 <= offsets[values.index(min(values))] <= 0.15, (index, values)


def _pair(height=12, width=16, batch=1):
    image = _smooth_image(height, width).expand(batch, -1, -1, -1).clone()
    image_next = image.roll(1, dims=-1)
    depth = (2.0 + 0.1 * _smooth_image(height, width)[:, :1]).expand(batch, -1, -1, -1).clone()
    T_rel = pose_from_vector(torch.tensor([[-0.08, 0.01, 0.0, 0.0, 0.0, 0.01]] * batch))
    return image, image_next, depth, T_rel, _camera(height, width).expand(batch, 3, 3)


@pytest.mark.parametrize("auto_mask", [True, False])
def test_exception_a_non_finite_pose_gives_nan_never_a_value(auto_mask):
    image, image_next, depth, T_rel, K = _pair(batch=3)
    nan_pose = pose_from_vector(torch.full((1, 6), float("nan")))
    assert torch.isnan(photometric_loss(image, image_next, depth, nan_pose.expand(3, 4, 4), K)).item()
    one_bad = T_rel.clone()
    one_bad[1] = nan_pose[0]  # one NaN pose in a batch
    loss = PhotometricLoss(auto_mask=auto_mask)(
        {"image": image, "image_next": image_next, "depth": depth, "camera_matrix": K}, one_bad
    )
    assert torch.isnan(loss).item()
    finite = photometric_loss(image, image_next, depth, T_rel, K, auto_mask=auto_mask)
    assert torch.isfinite(finite).item()


def test_convention_non_finite_pixels_count_as_pixels_without_depth():
    image, image_next, depth, T_rel, K = _pair()
    patch = torch.zeros(1, 1, 12, 16, dtype=torch.bool)
    patch[..., 3:6, 4:9] = True
    for bad in (float("nan"), float("inf")):
        damaged = torch.where(patch, torch.full_like(image, bad), image).requires_grad_()
        loss = photometric_loss(damaged, image_next, depth, T_rel, K)
        # the patch is unknown: as if it had no depth (its values never enter the loss)
        masked = photometric_loss(torch.where(patch, 0.3, image), image_next, depth, T_rel, K, valid=~patch)
        assert torch.isfinite(loss) and loss.item() == pytest.approx(masked.item(), rel=1e-6)
        loss.backward()
        assert torch.isfinite(damaged.grad).all() and (damaged.grad[patch.expand_as(image)] == 0).all()
    # in frame t+1, at the identity pose (each pixel samples itself): the patch's pixels are unknown
    identity = torch.eye(4)[None]
    damaged_next = torch.where(patch, torch.full_like(image, float("nan")), image_next)
    loss = photometric_loss(image, damaged_next, depth, identity, K, auto_mask=False)
    masked = photometric_loss(
        image, torch.where(patch, 0.3, image_next), depth, identity, K, valid=~patch, auto_mask=False
    )
    assert torch.isfinite(loss) and loss.item() == pytest.approx(masked.item(), rel=1e-6)


@pytest.mark.parametrize("dtype", [torch.float16, torch.bfloat16])
def test_half_precision_pyramid_on_the_cpu(dtype):
    from movo.sample import resize_image

    image, image_next, depth, T_rel, K = _pair(height=24, width=32)
    # the pyramid's resize of half images: the float32 resize up to the half dtype's rounding (2^-8)
    resized = resize_image(image.to(dtype), (6, 8))
    assert resized.dtype == dtype
    torch.testing.assert_close(resized.float(), resize_image(image, (6, 8)), atol=2**-8, rtol=0)
    half = {"image": image, "image_next": image_next, "depth": depth}
    half = {k: v.to(dtype) for k, v in half.items()} | {"camera_matrix": K}
    loss = PhotometricLoss(scales=3)(half, T_rel.to(dtype))
    assert loss.dtype == dtype and torch.isfinite(loss)


def test_exception_an_unbatched_pose_is_named():
    image, image_next, depth, T_rel, K = _pair()
    with pytest.raises(ValueError, match=r"T_rel must have shape \(B, 4, 4\)"):
        photometric_loss(image, image_next, depth, torch.eye(4), K)
