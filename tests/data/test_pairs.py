"""Pair sampling and the sample schema helpers."""

from __future__ import annotations

import pytest
import torch

from movo.data.pairs import EVERY_SECOND_FRAME, make_pairs
from movo.sample import resize_depth, resize_flow, resize_image, validate_sample


def test_make_pairs_strides_and_steps():
    assert make_pairs({"a": 4, "b": 3}) == [("a", 0, 1), ("a", 1, 2), ("a", 2, 3), ("b", 0, 1), ("b", 1, 2)]
    assert make_pairs({"a": 6}, stride=2) == [("a", 0, 2), ("a", 1, 3), ("a", 2, 4), ("a", 3, 5)]
    # The paper's "every second frame": the subsampled sequence 0, 2, 4, ... paired consecutively.
    assert make_pairs({"a": 7}, **EVERY_SECOND_FRAME) == [("a", 0, 2), ("a", 2, 4), ("a", 4, 6)]
    assert make_pairs({"a": 1}) == []


@pytest.mark.parametrize("kwargs", [{"stride": 0}, {"step": -1}, {"stride": 1.5}, {"stride": True}])
def test_make_pairs_rejects_bad_arguments(kwargs):
    with pytest.raises(ValueError, match=next(iter(kwargs))):
        make_pairs({"a": 5}, **kwargs)


def _sample(h=4, w=6):
    return {
        "image": torch.rand(3, h, w),
        "image_next": torch.rand(3, h, w),
        "depth": torch.rand(1, h, w),
        "valid": torch.ones(1, h, w, dtype=torch.bool),
        "camera_matrix": torch.eye(3),
        "T_rel": torch.eye(4),
        "pose": torch.zeros(6),
        "sequence": "00",
        "frame": 3,
    }


def test_validate_sample_accepts_and_rejects():
    validate_sample(_sample())
    bad = _sample()
    del bad["pose"]
    with pytest.raises(KeyError, match="pose"):
        validate_sample(bad)
    bad = _sample()
    bad["depth"] = torch.rand(1, 4, 5)
    with pytest.raises(ValueError, match="depth"):
        validate_sample(bad)
    bad = _sample()
    bad["valid"] = bad["valid"].float()
    with pytest.raises(ValueError, match="bool"):
        validate_sample(bad)
    bad = _sample()
    bad["image"] = bad["image"].double()
    with pytest.raises(ValueError, match="float32"):
        validate_sample(bad)
    bad = _sample()
    bad["image"] = bad["image"] * 300
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        validate_sample(bad)
    no_ground_truth = _sample()
    del no_ground_truth["T_rel"], no_ground_truth["pose"]
    validate_sample({**no_ground_truth, "timestamp": torch.tensor(1.5, dtype=torch.float64)})
    with pytest.raises(ValueError, match="timestamp"):
        validate_sample({**no_ground_truth, "timestamp": torch.tensor(1.5)})  # float32 loses ms at 1e9 s
    with pytest.raises(ValueError, match="timestamp"):
        validate_sample({**no_ground_truth, "timestamp": 1.5})


def test_convention_resize_flow_scales_displacements():
    flow = torch.stack([torch.full((4, 8), 2.0), torch.full((4, 8), -1.0)])
    out = resize_flow(flow, (2, 2))
    assert out.shape == (2, 2, 2)
    assert torch.all(out[0] == 0.5) and torch.all(out[1] == -0.5)  # du·(2/8), dv·(2/4)
    valid = torch.zeros(1, 4, 8, dtype=torch.bool)
    valid[..., :4] = True
    _, v = resize_flow(flow, (2, 2), valid)
    assert v.dtype == torch.bool and v[0, :, 0].all() and not v[0, :, 1].any()


def test_convention_resize_is_pixel_centre_aligned():
    # A 1-column-wide ramp image u -> u: after halving, the new pixel u' covers old pixels 2u', 2u'+1,
    # whose centre is (u' + 0.5)·2 − 0.5 = 2u' + 0.5 (the pixel-centre rule of docs/conventions.md). A
    # symmetric (antialiasing) filter reproduces a linear ramp at the sample position, away from the clamped
    # borders.
    ramp = torch.arange(8.0).view(1, 1, 8).expand(3, 2, 8) / 10
    out = resize_image(ramp, (1, 4))
    torch.testing.assert_close(out[0, 0, 1:3], torch.tensor([2.5, 4.5]) / 10)
    depth = torch.arange(8.0).view(1, 1, 8).expand(1, 2, 8)
    assert resize_depth(depth, (1, 4))[0, 0].tolist() == [1.0, 3.0, 5.0, 7.0]  # nearest at centres, no mixing
