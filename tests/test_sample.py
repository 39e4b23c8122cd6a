"""movo.sample: the one resize of a sample (values worked out by hand), the schema checks and their errors."""

import math

import pytest
import torch
import torch.nn.functional as F

from movo.sample import (
    SAMPLE_SHAPES,
    SPATIAL_KEYS,
    check_batch,
    resize_depth,
    resize_flow,
    resize_image,
    resize_sample,
    validate_sample,
)
from movo.testing import assert_close, assert_docstring_examples

K = torch.tensor([[40.0, 0.0, 15.5], [0.0, 30.0, 11.5], [0.0, 0.0, 1.0]])


def _sample(height=24, width=32, seed=0):
    generator = torch.Generator().manual_seed(seed)
    return {
        "image": torch.rand(3, height, width, generator=generator),
        "image_next": torch.rand(3, height, width, generator=generator),
        "depth": 1.0 + torch.rand(1, height, width, generator=generator),
        "depth_next": 1.0 + torch.rand(1, height, width, generator=generator),
        "flow": torch.randn(2, height, width, generator=generator),
        "valid": torch.rand(1, height, width, generator=generator) > 0.3,
        "camera_matrix": K.clone(),
        "T_rel": torch.eye(4),
        "pose": torch.zeros(6),
        "sequence": "00",
        "frame": 3,
    }


def _index_sample(height, width):
    """depth = flat index of the pixel, flow = (index, -index), valid = index is odd."""
    index = torch.arange(height * width, dtype=torch.float64).view(1, height, width)
    return {
        "depth": index.clone(),
        "flow": torch.cat([index, -index]),
        "valid": (index % 2 == 1),
        "camera_matrix": K.double(),
    }


def test_convention_nearest_reads_the_pixel_containing_each_centre():
    # Halving: new pixel u' covers old pixels 2u', 2u' + 1; its centre 2u' + 0.5 lies in pixel 2u' + 1.
    ramp = torch.arange(8.0).view(1, 1, 8)
    assert resize_depth(ramp, (1, 4))[0, 0].tolist() == [1.0, 3.0, 5.0, 7.0]
    # 10 -> 3: centres at (i + 0.5) * 10 / 3 = 1.67, 5.0 (a tie between pixels 4 and 5: the later), 8.33
    assert resize_depth(torch.arange(10.0).view(1, 1, 10), (1, 3))[0, 0].tolist() == [1.0, 5.0, 8.0]
    # 2 -> 5: centres 0.2, 0.6, 1.0 (tie: the later), 1.4, 1.8
    assert resize_depth(torch.tensor([[[3.0, 7.0]]]), (1, 5))[0, 0].tolist() == [3.0, 3.0, 7.0, 7.0, 7.0]


@pytest.mark.parametrize(
    ("size_in", "size_out"), [((376, 1241), (96, 320)), ((480, 640), (90, 160)), (9, 31)]
)
def test_nearest_is_pytorchs_nearest_exact(size_in, size_out):
    # the same pixels as F.interpolate(mode="nearest-exact") for the readers' sizes (it differs only where a
    # centre falls exactly on a boundary, where PyTorch's floating-point scale decides)
    size_in = size_in if isinstance(size_in, tuple) else (size_in, size_in)
    size_out = size_out if isinstance(size_out, tuple) else (size_out, size_out)
    depth = torch.rand(1, 1, *size_in)
    expected = F.interpolate(depth, size=size_out, mode="nearest-exact")
    assert torch.equal(resize_depth(depth, size_out), expected)


@pytest.mark.parametrize("size", [(10, 12), (7, 5), (48, 80), (24, 16)])
def test_depth_flow_and_valid_come_from_one_pixel(size):
    resized = resize_sample(_index_sample(24, 32), size)
    index = resized["depth"][0]
    assert torch.equal(resized["flow"][0], index * (size[1] / 32))  # du of that pixel, scaled
    assert torch.equal(resized["flow"][1], -index * (size[0] / 24))
    assert resized["valid"].dtype == torch.bool and torch.equal(resized["valid"][0], index % 2 == 1)
    rows, columns = index // 32, index % 32  # the pixel read: the one containing the output pixel's centre
    assert torch.equal(rows[:, 0], ((2 * torch.arange(size[0]) + 1) * 24 // (2 * size[0])).double())
    assert torch.equal(columns[0], ((2 * torch.arange(size[1]) + 1) * 32 // (2 * size[1])).double())


def test_convention_flow_scales_with_the_image_and_K_by_the_pixel_centre_rule():
    sample = {"flow": torch.tensor([4.0, -2.0]).view(2, 1, 1).expand(2, 24, 32).clone(), "camera_matrix": K}
    resized = resize_sample(sample, (12, 8))
    expected = torch.tensor([1.0, -1.0]).view(2, 1, 1).expand(2, 12, 8)  # du x 8/32, dv x 12/24
    assert torch.equal(resized["flow"], expected)
    # fx * 0.25 = 10, cx -> (15.5 + 0.5) * 0.25 - 0.5 = 3.5
    # fy * 0.5 = 15, cy -> (11.5 + 0.5) * 0.5 - 0.5 = 5.5
    assert_close(
        resized["camera_matrix"], torch.tensor([[10.0, 0.0, 3.5], [0.0, 15.0, 5.5], [0.0, 0.0, 1.0]])
    )


def test_unknown_values_neither_spread_nor_vanish():
    sample = _sample()
    sample["depth"][..., 10:14, :] = 0.0
    sample["flow"][..., :, 6:9] = math.nan
    resized = resize_sample(sample, (12, 16))
    # output row r reads row 2r + 1: rows 5 and 6 read the zero rows 11 and 13; column 3 the NaN column 7
    assert torch.equal(
        (resized["depth"] == 0)[0].any(dim=1), torch.isin(torch.arange(12), torch.tensor([5, 6]))
    )
    assert torch.equal(resized["flow"].isnan()[0].any(dim=0), torch.arange(16) == 3)
    assert (resized["depth"] > 0).sum() == 10 * 16 and resized["flow"].isnan().sum() == 2 * 12


def test_images_are_filtered_depths_are_not():
    sample = _sample()
    ramp = (torch.arange(32.0) / 40).view(1, 1, 32).expand(3, 24, 32)
    sample["image"] = ramp.clone()
    resized = resize_sample(sample, (12, 16))
    # a linear ramp stays linear under the symmetric filter: new pixel u' at old position 2u' + 0.5
    assert_close(resized["image"][0, 0, 1:-1], (2 * torch.arange(1.0, 15.0) + 0.5) / 40)
    sharp = resize_sample(sample, (12, 16), antialias=False)
    assert not torch.allclose(sharp["image_next"], resized["image_next"])
    for key in ("depth", "depth_next", "flow", "valid", "camera_matrix"):
        assert torch.equal(sharp[key], resized[key])
    assert resized["image"].min() >= 0 and resized["image"].max() <= 1


def test_batch_and_sample_resize_alike_and_other_keys_pass():
    sample = _sample()
    resized = resize_sample(sample, (10, 12))
    batch = {key: sample[key][None] for key in (*SPATIAL_KEYS, "camera_matrix")}
    batched = resize_sample(batch, (10, 12))
    for key in (*SPATIAL_KEYS, "camera_matrix"):
        assert torch.equal(batched[key][0], resized[key]), key
    assert resized["T_rel"] is sample["T_rel"] and resized["sequence"] == "00" and resized["frame"] == 3
    validate_sample(resized)
    same = resize_sample(sample, (24, 32))
    assert same is not sample and all(same[key] is sample[key] for key in sample)


def test_resize_is_differentiable_in_flow_and_depth():
    depth = torch.rand(1, 1, 6, 8, dtype=torch.float64, requires_grad=True)
    flow = torch.rand(1, 2, 6, 8, dtype=torch.float64, requires_grad=True)
    resized = resize_sample({"depth": depth, "flow": flow}, (3, 4))
    (resized["depth"].sum() + resized["flow"].sum()).backward()
    assert depth.grad.sum() == 12 and set(depth.grad.unique().tolist()) == {0.0, 1.0}
    assert_close(flow.grad[0, 0].sum(), torch.tensor(12 * 0.5, dtype=torch.float64))  # du scaled by 4/8


def test_resize_functions_keep_their_old_signatures():
    flow = torch.stack([torch.full((4, 8), 2.0), torch.full((4, 8), -1.0)])
    valid = torch.zeros(1, 4, 8, dtype=torch.bool)
    valid[..., :4] = True
    out, v = resize_flow(flow, (2, 2), valid)
    assert torch.equal(out, torch.tensor([0.5, -0.5]).view(2, 1, 1).expand(2, 2, 2))
    assert v.dtype == torch.bool and v[0, :, 0].all() and not v[0, :, 1].any()
    assert resize_image(torch.rand(3, 5, 6), (5, 6)).shape == (3, 5, 6)


def test_exception_sizes_and_keys_are_named():
    sample = _sample()
    with pytest.raises(ValueError, match=r"size must be \(H, W\) with ints >= 1, got \(0, 4\)"):
        resize_sample(sample, (0, 4))
    with pytest.raises(
        ValueError, match=r"sample\['depth'\] is \(12, 16\) \(H, W\) but sample\['image'\] is"
    ):
        resize_sample({**sample, "depth": torch.ones(1, 12, 16)}, (6, 8))
    with pytest.raises(ValueError, match="none of the keys"):
        resize_sample({"camera_matrix": K}, (6, 8))
    with pytest.raises(ValueError, match=r"depth must be \(C, H, W\) or \(B, C, H, W\)"):
        resize_depth(torch.ones(4, 5), (2, 2))


def test_check_batch_names_the_key_and_the_module():
    batch = {key: sample[None] for key, sample in _sample().items() if key in SAMPLE_SHAPES}
    check_batch(batch, ["flow", "depth", "camera_matrix", "valid"], "Net")
    with pytest.raises(
        KeyError, match=r"Net needs batch keys \['flow', 'disparity'\]; missing \['disparity'\]"
    ):
        check_batch(batch, ["flow", "disparity"], "Net")
    with pytest.raises(
        ValueError, match=r"batch\['flow'\] must have shape \(B, 2, H, W\), got \(2, 24, 32\)"
    ):
        check_batch({**batch, "flow": batch["flow"][0]}, ["flow"])
    with pytest.raises(
        ValueError, match=r"batch\['depth'\] has spatial size \(12, 32\), batch\['flow'\] has"
    ):
        check_batch({**batch, "depth": batch["depth"][..., ::2, :]}, ["flow", "depth"])
    with pytest.raises(ValueError, match=r"batch\['camera_matrix'\] has batch size 2, batch\['flow'\] has 1"):
        check_batch({**batch, "camera_matrix": K.expand(2, 3, 3)}, ["flow", "camera_matrix"])
    with pytest.raises(TypeError, match=r"batch\['flow'\] must be a tensor"):
        check_batch({"flow": [[0.0]]}, ["flow"])
    with pytest.raises(TypeError, match="Net expects a batch dict"):
        check_batch(batch["flow"], ["flow"], "Net")


def test_validate_sample_checks_batch_sizes_of_batches():
    batch = {key: value[None] for key, value in _sample().items() if key in SAMPLE_SHAPES}
    batch.update(sequence=["00"], frame=torch.tensor([3]))
    validate_sample(batch, batched=True)
    with pytest.raises(ValueError, match=r"sample\['T_rel'\] has batch size 2, sample\['image'\] has 1"):
        validate_sample({**batch, "T_rel": torch.eye(4).expand(2, 4, 4)}, batched=True)


def test_docstring_examples():

    import movo.sample

    assert_docstring_examples(movo.sample)


def test_valid_pixels_is_the_rule_of_the_conventions():
    from movo.sample import valid_pixels

    nan, inf = float("nan"), float("inf")
    # four pixels: good; NaN flow; masked by the flow's source; depth unknown (flow kept)
    flow = torch.tensor([[[1.0, nan, 2.0, 3.0]], [[0.5, 0.0, inf, -1.0]]])
    source = torch.tensor([[[True, True, False, True]]])
    depth = torch.tensor([[[2.0, 2.0, 2.0, 0.0]]])
    out, valid = valid_pixels(flow, depth, source)
    assert valid.tolist() == [[[True, False, False, False]]]
    assert out.tolist() == [[[1.0, 0.0, 0.0, 3.0]], [[0.5, 0.0, 0.0, -1.0]]]
    # batched, without depth: the flow's own validity only
    out, valid = valid_pixels(flow[None])
    assert valid.tolist() == [[[[True, False, False, True]]]]
    # without flow, depth alone decides (inf and beyond 1e10 m are no measurement)
    out, valid = valid_pixels(None, torch.tensor([[[1.0, inf, 1e11, -1.0]]]))
    assert out is None and valid.tolist() == [[[True, False, False, False]]]
    assert valid_pixels(None) == (None, None)
