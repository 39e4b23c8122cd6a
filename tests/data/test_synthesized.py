"""SynthesizedPairs: drawn motions, forward-warped second views that agree with the rigid flow."""

from __future__ import annotations

import pytest
import torch

from movo.data import SynthesizedPairs, SyntheticDataset
from movo.data.synthesized import forward_warp, motion_statistics
from movo.geometry import pose_from_vector, rigid_flow

PRIOR = {"mean": [0.0, 0.0, 0.02, 0.0, 0.0, 0.0], "std": [0.02, 0.01, 0.03, 0.01, 0.02, 0.005]}


@pytest.fixture(scope="module")
def source():
    return SyntheticDataset("indoor", sequence_length=4, image_size=(45, 80), seed=4)


def test_convention_pose_and_views_agree_with_rigid_flow_where_visible(source):
    pairs = SynthesizedPairs(source, motion_prior=PRIOR, flow_estimator=None, seed=1)
    sample = pairs[1]
    torch.testing.assert_close(sample["T_rel"], pose_from_vector(sample["pose"].double()[None])[0].float())
    flow, inside = rigid_flow(sample["depth"][None], sample["T_rel"][None], sample["camera_matrix"][None])
    valid = sample["valid"][0]
    assert valid.float().mean() > 0.6 and not (valid & ~inside[0, 0]).any()
    torch.testing.assert_close(sample["flow"][:, valid], flow[0][:, valid], atol=1e-4, rtol=0)
    # every visible pixel of frame t is found, with its colour, at its rounded rigid-flow target
    v, u = torch.nonzero(valid, as_tuple=True)
    u_next = (u + flow[0, 0, v, u]).round().long()
    v_next = (v + flow[0, 1, v, u]).round().long()
    torch.testing.assert_close(
        sample["image_next"][:, v_next, u_next], sample["image"][:, v, u], rtol=0, atol=0
    )
    assert (sample["depth_next"][0, v_next, u_next] > 0).all()


def test_convention_z_buffer_keeps_the_nearest_point_and_leaves_holes():
    # Two columns of frame t land on the same pixel after a 1-px shift only where depth differs: a near
    # pixel (1 m) moves 2 px, far pixels (2 m) move 1 px; the near one must win the shared target.
    K = torch.tensor([[20.0, 0.0, 3.0], [0.0, 20.0, 0.0], [0.0, 0.0, 1.0]])
    T_rel = torch.eye(4)
    T_rel[0, 3] = 0.1  # 0.1 m right: 2 px left at 1 m, 1 px left at 2 m
    image = torch.arange(1.0, 8.0).view(1, 1, 7)
    depth = torch.full((1, 1, 7), 2.0)
    depth[0, 0, 4] = 1.0  # pixel 4 -> 2, pixel 3 -> 2 as well (far): the near one wins
    image_next, depth_next, visible = forward_warp(image, depth, T_rel, K)
    assert image_next[0, 0].tolist() == [2.0, 3.0, 5.0, 0.0, 6.0, 7.0, 0.0]
    assert visible[0, 0].tolist() == [False, True, True, False, True, True, True]
    assert depth_next[0, 0, 2].item() == pytest.approx(1.0) and depth_next[0, 0, 3].item() == 0.0


def test_draws_are_seeded_per_item_and_follow_the_prior(source):
    pairs = SynthesizedPairs(source, motion_prior=PRIOR, flow_estimator=None, seed=3, pairs_per_frame=100)
    assert len(pairs) == 100 * len(source)
    assert torch.equal(pairs.draw(5), SynthesizedPairs(source, PRIOR, None, seed=3).draw(5))
    assert not torch.equal(pairs.draw(5), pairs.draw(6))
    draws = torch.stack([pairs.draw(i) for i in range(2000)])
    std = torch.tensor(PRIOR["std"], dtype=torch.float64)
    torch.testing.assert_close(
        draws.mean(0), torch.tensor(PRIOR["mean"], dtype=torch.float64), atol=0.1 * std.max(), rtol=0
    )
    torch.testing.assert_close(draws.std(0), std, rtol=0.1, atol=0)


def test_dis_flow_on_a_synthesized_pair_is_close_to_the_rigid_flow(source):
    pytest.importorskip("cv2")
    pairs = SynthesizedPairs(source, motion_prior=PRIOR, flow_estimator="dis", seed=0)
    sample = pairs[0]
    flow, _ = rigid_flow(sample["depth"][None], sample["T_rel"][None], sample["camera_matrix"][None])
    error = (sample["flow"] - flow[0]).norm(dim=0)[sample["valid"][0]]
    assert error.median() < 0.5


def test_motion_statistics_of_the_synthetic_table(source):
    stats = motion_statistics(source)
    poses = torch.stack([source[i]["pose"].double() for i in range(len(source))])
    assert stats["mean"] == pytest.approx(poses.mean(0).tolist())
    assert stats["std"] == pytest.approx(poses.std(0).tolist())


@pytest.mark.parametrize(
    "prior, match",
    [([0.1] * 5, "6 entries"), ({"mean": [0.0] * 6}, "std"), ([0.1] * 5 + [-1.0], ">= 0")],
)
def test_exception_bad_prior(source, prior, match):
    with pytest.raises(ValueError, match=match):
        SynthesizedPairs(source, motion_prior=prior)


def test_exception_source_without_depth():
    class NoDepth(torch.utils.data.Dataset):
        def __len__(self):
            return 1

        def __getitem__(self, index):
            return {"image": torch.rand(3, 4, 4), "camera_matrix": torch.eye(3)}

    with pytest.raises(KeyError, match="depth"):
        SynthesizedPairs(NoDepth(), motion_prior=[0.01] * 6, flow_estimator=None)[0]
