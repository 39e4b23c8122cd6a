"""Input representations: channels and values worked out by hand, resizing, scaling, gradients, errors."""

import math

import pytest
import torch

from movo.geometry import depth_flow, disparity_from_depth, motion_maps, pose_from_vector, rigid_flow
from movo.nn import (
    REPRESENTATIONS,
    FlowRepresentation,
    MotionMapRepresentation,
    PoseRegressor,
    build_representation,
)
from movo.nn.representations import normalize_per_sample
from movo.sample import resize_sample
from movo.testing import assert_close

K = torch.tensor([[[40.0, 0.0, 7.5], [0.0, 30.0, 5.5], [0.0, 0.0, 1.0]]], dtype=torch.float64)


def _batch(height=12, width=16, seed=0, dtype=torch.float64):
    generator = torch.Generator().manual_seed(seed)

    def rand(*shape):
        return torch.rand(*shape, generator=generator, dtype=dtype)

    return {
        "image": rand(1, 3, height, width),
        "image_next": rand(1, 3, height, width),
        "depth": 1.0 + 4.0 * rand(1, 1, height, width),
        "depth_next": 1.0 + 4.0 * rand(1, 1, height, width),
        "flow": 2.0 * rand(1, 2, height, width) - 1.0,
        "valid": rand(1, 1, height, width) > 0.2,
        "camera_matrix": K.to(dtype),
    }


def _rigid_batch(vector, height=12, width=16, depth=None):
    T_rel = pose_from_vector(torch.tensor([vector], dtype=torch.float64))
    if depth is None:
        depth = 2.0 + torch.rand(
            1, 1, height, width, generator=torch.Generator().manual_seed(3), dtype=torch.float64
        )
    flow, valid = rigid_flow(depth, T_rel, K)
    return {"flow": flow, "depth": depth, "camera_matrix": K.clone(), "valid": valid}


@pytest.mark.parametrize(
    "name, channels",
    [
        ("flow", 2),
        ("flow_disparity", 3),
        ("motion_maps", 7),
        ("motion_maps_4", 4),
        ("rgbd", 10),
        ("flow_depth_flow", 3),
    ],
)
def test_cardinality(name, channels):
    representation = build_representation(name)
    assert representation.out_channels == channels
    out = representation(_batch())
    assert out.shape == (1, channels, 12, 16)
    assert torch.isfinite(out).all()
    assert set(REPRESENTATIONS) >= {name}


def test_convention_flow_passes_through_and_zeros_non_finite():
    batch = _batch()
    flow = batch["flow"].clone()
    flow[0, 0, 0, 0] = float("nan")
    flow[0, 1, 2, 3] = float("inf")
    out = FlowRepresentation()({"flow": flow})
    assert out[0, 0, 0, 0] == 0 and out[0, 1, 2, 3] == 0
    finite = torch.isfinite(flow)
    assert torch.equal(out[finite], flow[finite])


def test_convention_disparity_by_hand():
    depth = torch.tensor([2.0, 0.0, float("nan"), -1.0, float("inf"), 0.5]).view(1, 1, 1, 6)
    expected = torch.tensor([0.5, 0.0, 0.0, 0.0, 0.0, 2.0]).view(1, 1, 1, 6)
    assert_close(disparity_from_depth(depth), expected)
    flow = torch.arange(12.0).view(1, 2, 1, 6)
    out = build_representation("flow_disparity")({"flow": flow, "depth": depth})
    assert_close(out, torch.cat([flow, expected], dim=1))


@pytest.mark.parametrize("dof", range(6))
def test_convention_single_dof_motion_maps(dof):
    """The defining property, through the representation: the DoF's map equals its value."""
    vector = [0.0] * 6
    vector[dof] = 0.05 if dof >= 3 else 0.2
    batch = _rigid_batch(vector)
    maps = build_representation("motion_maps")(batch)
    _, mask = motion_maps(batch["flow"], batch["depth"], batch["camera_matrix"], return_mask=True)
    channel = {0: 0, 1: 1, 2: 2, 3: 4, 4: 5, 5: 6}[dof]
    usable = mask[:, channel] & batch["valid"][:, 0]
    assert usable.sum() > 100
    assert_close(
        maps[:, channel][usable], torch.full_like(maps[:, channel][usable], vector[dof]), atol=1e-9, rtol=0
    )
    if dof == 2:  # t_z has two maps
        usable = mask[:, 3] & batch["valid"][:, 0]
        assert_close(maps[:, 3][usable], torch.full_like(maps[:, 3][usable], 0.2), atol=1e-9, rtol=0)


def test_convention_motion_maps_4_are_tx_ty_rx_ry():
    batch = _batch()
    seven = build_representation("motion_maps")(batch)
    four = build_representation("motion_maps_4")(batch)
    assert torch.equal(four, seven[:, [0, 1, 4, 5]])
    assert build_representation("motion_maps_4").channels == ("t_x", "t_y", "r_x", "r_y")
    assert torch.equal(MotionMapRepresentation(channels=["r_z", 0])(batch), seven[:, [6, 0]])
    expected = motion_maps(batch["flow"], batch["depth"], batch["camera_matrix"])
    assert torch.equal(seven, expected)


def test_convention_rgbd_layout_by_hand():
    batch = _batch(height=3, width=4)
    batch["depth"][0, 0, 0, 0] = 0.0
    batch["depth_next"][0, 0, 1, 1] = float("nan")
    out = build_representation("rgbd")(batch)
    assert torch.equal(out[:, 0:3], batch["image"]) and torch.equal(out[:, 3:6], batch["image_next"])
    assert out[0, 6, 0, 0] == 0 and out[0, 6, 2, 3] == batch["depth"][0, 0, 2, 3]
    assert out[0, 7, 1, 1] == 0 and out[0, 7, 0, 0] == batch["depth_next"][0, 0, 0, 0]
    # normalized camera coordinates: x = (u - 7.5) / 40, y = (v - 5.5) / 30
    assert_close(out[0, 8, 0], (torch.arange(4.0, dtype=torch.float64) - 7.5) / 40)
    assert_close(out[0, 9, :, 0], (torch.arange(3.0, dtype=torch.float64) - 5.5) / 30)
    no_next = build_representation("rgbd", use_depth_next=False)
    assert no_next.out_channels == 9 and no_next(batch).shape[1] == 9
    disparity = build_representation("rgbd", disparity=True)(batch)
    assert_close(disparity[0, 6, 2, 3], 1.0 / batch["depth"][0, 0, 2, 3])


def test_convention_depth_flow_by_hand():
    depth_next = torch.tensor([[1.0, 2.0, 3.0, 4.0], [5.0, 6.0, 0.0, 8.0]]).view(1, 1, 2, 4)
    depth = torch.ones(1, 1, 2, 4)
    depth[0, 0, 1, 0] = 0.0  # unknown depth of frame t
    flow = torch.zeros(1, 2, 2, 4)
    flow[:, 0] = 1.0
    delta, valid = depth_flow(depth, depth_next, flow)
    # d_{t+1}(u + 1) - d_t(u): row 0 (2-1, 3-1, 4-1, outside);
    # row 1 (depth_t unknown, 0 unknown, 8-1, outside)
    assert torch.equal(valid[0, 0], torch.tensor([[True, True, True, False], [False, False, True, False]]))
    assert_close(delta[0, 0], torch.tensor([[1.0, 2.0, 3.0, 0.0], [0.0, 0.0, 7.0, 0.0]]))
    flow[:, 0] = 0.5  # half-way samples average two neighbours, both must be known
    delta, valid = depth_flow(torch.ones(1, 1, 2, 4), depth_next, flow)
    assert torch.equal(valid[0, 0], torch.tensor([[True, True, True, False], [True, False, False, False]]))
    assert_close(delta[0, 0], torch.tensor([[0.5, 1.5, 2.5, 0.0], [4.5, 0.0, 0.0, 0.0]]))
    out = build_representation("flow_depth_flow")(
        {"flow": flow, "depth": torch.ones(1, 1, 2, 4), "depth_next": depth_next}
    )
    assert torch.equal(out[:, :2], flow) and torch.equal(out[:, 2:], delta)


def test_convention_resize_scales_flow_and_intrinsics():
    batch = _batch(height=8, width=16)
    batch["flow"] = (
        torch.tensor([4.0, -2.0], dtype=torch.float64).view(1, 2, 1, 1).expand(1, 2, 8, 16).clone()
    )
    batch["depth"][..., :, 5:9] = 0.0  # invalid stripe
    batch["depth"][..., :, :5] = 5.0
    batch["depth"][..., :, 9:] = 5.0
    resized = resize_sample(batch, (4, 4))
    assert_close(
        resized["flow"], torch.tensor([1.0, -1.0], dtype=torch.float64).view(1, 2, 1, 1).expand(1, 2, 4, 4)
    )
    # fx * 0.25, cx -> (7.5 + 0.5) * 0.25 - 0.5 = 1.5; fy * 0.5, cy -> (5.5 + 0.5) * 0.5 - 0.5 = 2.5
    expected_K = torch.tensor([[[10.0, 0.0, 1.5], [0.0, 15.0, 2.5], [0.0, 0.0, 1.0]]], dtype=torch.float64)
    assert_close(resized["camera_matrix"], expected_K)
    depth = resized["depth"]
    assert ((depth == 0) | ((depth - 5.0).abs() < 1e-9)).all()  # no blend of valid and invalid depth
    assert (depth == 0).any() and (depth > 0).any()
    assert resized["image"].shape == (1, 3, 4, 4) and resized["valid"].dtype == torch.bool
    same = resize_sample(batch, (8, 16))
    assert same["flow"] is batch["flow"]


def test_convention_resized_motion_maps_keep_the_defining_property():
    # plane at 4 m, pure t_x: the flow is constant, so the resized t_x map still equals t_x
    depth = torch.full((1, 1, 24, 32), 4.0, dtype=torch.float64)
    batch = _rigid_batch([0.3, 0, 0, 0, 0, 0], height=24, width=32, depth=depth)
    maps = build_representation("motion_maps", input_size=(6, 10))(batch)
    assert maps.shape == (1, 7, 6, 10)
    assert_close(maps[:, 0], torch.full((1, 6, 10), 0.3, dtype=torch.float64), atol=1e-9, rtol=0)


def test_convention_resized_motion_maps_keep_the_defining_property_at_depth_edges():
    # Two planes, 2 m and 6 m, and a pure t_x: the flow jumps where the depth does. A resized pixel is one
    # input pixel's (flow, depth), so the t_x map is still t_x everywhere; flow and depth interpolated
    # separately would mix the planes at the edge (t_x of a mix is not the mix of t_x).
    depth = torch.full((1, 1, 24, 32), 2.0, dtype=torch.float64)
    depth[..., 13:] = 6.0
    batch = _rigid_batch([0.3, 0, 0, 0, 0, 0], height=24, width=32, depth=depth)
    assert batch["valid"].all()
    for size in ((10, 12), (12, 16), (30, 40)):
        maps = build_representation("motion_maps", channels=["t_x", "t_y"], input_size=size)(batch)
        assert_close(maps[:, 0], torch.full((1, *size), 0.3, dtype=torch.float64), atol=1e-9, rtol=0)
        assert_close(maps[:, 1], torch.zeros(1, *size, dtype=torch.float64), atol=1e-9, rtol=0)


def test_a_pair_gets_the_same_input_resized_by_its_reader_or_by_its_representation(tmp_path):
    # One resize policy: the reader's image_size and the representation's input_size give the network
    # the same numbers for the same pair.
    from torch.utils.data import DataLoader

    from movo.data import KittiOdometry, SyntheticDataset, write_kitti

    write_kitti(
        tmp_path, SyntheticDataset("indoor", sequence_length=3, image_size=(24, 32), seed=2, depth_holes=0.3)
    )
    size = (10, 12)
    native = next(iter(DataLoader(KittiOdometry(tmp_path, camera=2, flow="files"), batch_size=2)))
    small = next(
        iter(DataLoader(KittiOdometry(tmp_path, camera=2, flow="files", image_size=size), batch_size=2))
    )
    assert (native["depth"] == 0).any()  # holes: unknown depth must stay unknown
    for name in ("flow", "flow_disparity", "motion_maps", "rgbd", "flow_depth_flow"):
        resized = build_representation(name, input_size=size)(native)
        direct = build_representation(name)(small)
        assert_close(resized, direct, atol=1e-5, rtol=1e-5)  # K: the reader rescales it in float64


def test_convention_normalize_per_sample():
    flow = torch.stack([torch.full((2, 3, 4), 3.0), torch.full((2, 3, 4), -4.0)], dim=1)  # B x 2 x 3 x 4
    flow[1] *= 10.0
    out = FlowRepresentation(normalize=True)({"flow": flow})
    expected = torch.stack([torch.ones(3, 4), -torch.ones(3, 4)])  # RMS of a constant c is |c|
    assert_close(out[0], expected, atol=1e-6, rtol=1e-6)
    assert_close(out[1], expected, atol=1e-6, rtol=1e-6)
    ramp = torch.tensor([3.0, 4.0]).view(1, 1, 1, 2).expand(1, 2, 1, 2)
    assert_close(
        FlowRepresentation(normalize=True)({"flow": ramp})[0, 0, 0],
        torch.tensor([3.0, 4.0]) / math.sqrt(12.5),
    )


def test_convention_scale_and_mask_invalid():
    flow = torch.ones(1, 2, 2, 2)
    out = FlowRepresentation(scale=[0.5, 2.0])({"flow": flow})
    assert torch.equal(out[:, 0], torch.full((1, 2, 2), 0.5)) and torch.equal(
        out[:, 1], torch.full((1, 2, 2), 2.0)
    )
    assert torch.equal(FlowRepresentation(scale=3.0)({"flow": flow}), 3 * flow)
    valid = torch.tensor([[True, False], [False, True]]).view(1, 1, 2, 2)
    masked = FlowRepresentation(mask_invalid=True)({"flow": flow, "valid": valid})
    assert torch.equal(masked, flow * valid)


def test_gradients_reach_a_flow_network_through_motion_maps():
    torch.manual_seed(0)
    batch = _batch(dtype=torch.float32)
    flow_net = torch.nn.Conv2d(6, 2, 3, padding=1)
    depth_net = torch.nn.Conv2d(3, 1, 3, padding=1)
    batch["flow"] = flow_net(torch.cat([batch["image"], batch["image_next"]], dim=1))
    batch["depth"] = 1.0 + torch.nn.functional.softplus(depth_net(batch["image"]))
    batch["camera_matrix"] = K.float()
    representation = build_representation("motion_maps", input_size=(8, 8))
    network = PoseRegressor(7, input_size=(8, 8))
    network(representation(batch)).square().sum().backward()
    for module in (flow_net, depth_net):
        grad = module.weight.grad
        assert grad is not None and torch.isfinite(grad).all() and grad.abs().sum() > 0


def test_exception_keys_shapes_names():
    with pytest.raises(KeyError, match="depth"):
        build_representation("motion_maps")({"flow": torch.zeros(1, 2, 4, 4)})
    with pytest.raises(ValueError, match=r"batch\['flow'\]"):
        build_representation("flow")({"flow": torch.zeros(1, 3, 4, 4)})
    with pytest.raises(ValueError, match="camera_matrix"):
        build_representation("rgbd")({**_batch(), "camera_matrix": torch.eye(3)})
    with pytest.raises(ValueError, match="unknown representation 'optical'"):
        build_representation("optical")
    with pytest.raises(ValueError, match="scale"):
        FlowRepresentation(scale=[1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="input_size"):
        FlowRepresentation(input_size=(0, 4))
    with pytest.raises(ValueError, match="channels"):
        build_representation("motion_maps", channels=["t_w"])
    with pytest.raises(TypeError, match=r"batch\['flow'\] must be a tensor"):
        build_representation("flow")({"flow": [[0.0]]})
    mixed = {**_batch(), "depth": torch.ones(1, 1, 6, 8)}
    with pytest.raises(ValueError, match=r"batch\['depth'\] has spatial size \(6, 8\)"):
        build_representation("flow_disparity")(mixed)
    with pytest.raises(ValueError, match=r"batch\['camera_matrix'\] has batch size 2"):
        build_representation("motion_maps")({**_batch(), "camera_matrix": K.expand(2, 3, 3)})
    with pytest.raises(TypeError, match="batch dict"):
        FlowRepresentation()(torch.zeros(1, 2, 4, 4))
    with pytest.raises(ValueError, match="in_channels=7"):
        PoseRegressor(7, input_size=(12, 16))(build_representation("flow")(_batch(dtype=torch.float32)))


_EXPORT_KEYS = ("flow", "depth", "depth_next", "image", "image_next", "camera_matrix")


class _Exported(torch.nn.Module):
    """Representation + network with tensor arguments, as an exporter wraps them."""

    def __init__(self, representation, network):
        super().__init__()
        self.representation = representation
        self.network = network

    def forward(self, flow, depth, depth_next, image, image_next, camera_matrix):
        batch = dict(zip(_EXPORT_KEYS, (flow, depth, depth_next, image, image_next, camera_matrix)))
        return self.network(self.representation(batch))


def _export_args():
    batch = _batch(height=24, width=32, dtype=torch.float32)
    batch["camera_matrix"] = torch.tensor([[[30.0, 0.0, 15.5], [0.0, 30.0, 11.5], [0.0, 0.0, 1.0]]])
    return tuple(batch[k] for k in _EXPORT_KEYS)


@pytest.mark.filterwarnings("ignore::DeprecationWarning", "ignore::torch.jit.TracerWarning")
@pytest.mark.parametrize(
    "name, network",
    [("flow_disparity", "plain"), ("motion_maps", "gated"), ("rgbd", "rtn"), ("flow_depth_flow", "3dflow")],
)
def test_trace_equals_eager(name, network):
    from movo.nn import build_network

    representation = build_representation(name, input_size=(12, 16))
    model = _Exported(representation, build_network(network, representation.out_channels, (12, 16))).eval()
    args = _export_args()
    model(*args)  # warm caches (MotionMapLayer keeps the grid of the last intrinsics)
    traced = torch.jit.trace(model, args)
    assert_close(traced(*args), model(*args))
    # the intrinsics are an input of the traced graph, not a constant of the example
    other = args[:-1] + (torch.tensor([[[20.0, 0.0, 10.0], [0.0, 25.0, 9.0], [0.0, 0.0, 1.0]]]),)
    assert_close(traced(*other), model(*other))


def test_torch_export_keeps_intrinsics_an_input():
    representation = build_representation("motion_maps", input_size=(12, 16))
    model = _Exported(representation, PoseRegressor(7, input_size=(12, 16))).eval()
    args = _export_args()
    model(*args)
    exported = torch.export.export(model, args).module()
    other = args[:-1] + (torch.tensor([[[20.0, 0.0, 10.0], [0.0, 25.0, 9.0], [0.0, 0.0, 1.0]]]),)
    assert_close(exported(*args), model(*args))
    assert_close(exported(*other), model(*other))


@pytest.mark.filterwarnings("ignore::DeprecationWarning", "ignore::torch.jit.TracerWarning")
def test_onnx_export_of_resizing_motion_maps_matches_pytorch(tmp_path):
    pytest.importorskip("onnx")
    ort = pytest.importorskip("onnxruntime")
    representation = build_representation("motion_maps", input_size=(12, 16), antialias=False)
    model = _Exported(representation, PoseRegressor(7, input_size=(12, 16))).eval()
    args = _export_args()
    path = tmp_path / "model.onnx"
    torch.onnx.export(model, args, str(path), input_names=list(_EXPORT_KEYS), dynamo=False)
    session = ort.InferenceSession(str(path))
    feeds = dict(zip(_EXPORT_KEYS, (a.numpy() for a in args)))
    (out,) = session.run(None, {i.name: feeds[i.name] for i in session.get_inputs()})
    assert_close(torch.from_numpy(out), model(*args), rtol=1e-4, atol=1e-4)


def test_antialias_switch_changes_only_resized_images():
    batch = _batch(height=24, width=32)
    smooth = build_representation("rgbd", input_size=(6, 8))(batch)
    sharp = build_representation("rgbd", input_size=(6, 8), antialias=False)(batch)
    assert not torch.allclose(smooth[:, :6], sharp[:, :6])  # the two images
    assert torch.equal(smooth[:, 6:], sharp[:, 6:])  # depths and grids: never filtered
    flow = build_representation("flow", input_size=(6, 8))
    assert torch.equal(flow(batch), build_representation("flow", input_size=(6, 8), antialias=False)(batch))
    # without resizing the switch does nothing
    assert torch.equal(
        build_representation("rgbd", antialias=False)(batch), build_representation("rgbd")(batch)
    )


def test_gradcheck_float64():
    from movo.testing import gradcheck

    generator = torch.Generator().manual_seed(5)
    depth = 1.0 + torch.rand(1, 1, 3, 4, generator=generator, dtype=torch.float64)
    depth_next = 1.0 + torch.rand(1, 1, 3, 4, generator=generator, dtype=torch.float64)
    # fractional flows away from integer sample positions, where bilinear sampling is differentiable
    flow = 0.25 + 0.5 * torch.rand(1, 2, 3, 4, generator=generator, dtype=torch.float64)
    flow[:, 0, :, 3] = -0.6  # keep the last column inside the image
    flow[:, 1, 2, :] = -0.6
    assert gradcheck(disparity_from_depth, (depth,))
    assert gradcheck(lambda f, d, dn: depth_flow(d, dn, f)[0], (flow, depth, depth_next))
    assert gradcheck(normalize_per_sample, (flow,))
    camera_matrix = K.clone()
    assert gradcheck(
        lambda f, d: build_representation("motion_maps", input_size=(2, 2))(
            {"flow": f, "depth": d, "camera_matrix": camera_matrix}
        ),
        (flow, depth),
    )


@pytest.mark.parametrize("name", sorted(REPRESENTATIONS))
def test_batches_without_ground_truth_give_the_same_input(tmp_path, name):
    # A reader's batch of a sequence without poses has no T_rel / pose but a float64 timestamp (and the
    # sequence names and frames): every representation must give what it gives on the ground-truth batch.
    from torch.utils.data import DataLoader

    from movo.data import KittiOdometry, SyntheticDataset, write_kitti

    write_kitti(tmp_path, SyntheticDataset("indoor", sequence_length=4, image_size=(24, 32), seed=1))
    with_gt = next(iter(DataLoader(KittiOdometry(tmp_path, camera=2, flow="files"), batch_size=3)))
    (tmp_path / "poses" / "00.txt").unlink()
    without_gt = next(iter(DataLoader(KittiOdometry(tmp_path, ["00"], camera=2, flow="files"), batch_size=3)))
    assert "T_rel" in with_gt and "T_rel" not in without_gt and "pose" not in without_gt
    assert without_gt["timestamp"].dtype == torch.float64
    for input_size in (None, (12, 16)):
        representation = build_representation(name, input_size=input_size)
        expected = representation(with_gt)
        assert expected.shape[0] == 3 and torch.isfinite(expected).all()
        assert torch.equal(representation(without_gt), expected)
