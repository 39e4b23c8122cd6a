"""Flow estimators and depth sources: conventions on known motions, accuracy on real data with GT."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy import ndimage
from torch import nn

from movo.data import depth_sources, flow_estimators
from movo.data.depth_sources import StereoSGBMDepth, TorchDepth, build_depth_source
from movo.data.flow_estimators import (
    OpenCVDISFlow,
    OpenCVFarnebackFlow,
    SkimageILKFlow,
    SkimageTVL1Flow,
    TorchFlow,
    build_flow_estimator,
)
from movo.data.io import image_to_tensor, read_flo, read_image

ESTIMATORS = {
    "tvl1": SkimageTVL1Flow,
    "ilk": SkimageILKFlow,
    "dis": lambda: OpenCVDISFlow("medium"),
    "farneback": OpenCVFarnebackFlow,
}


def _textured(height: int, width: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return ndimage.gaussian_filter(rng.random((height + 40, width + 40)), 2.0)


def _shifted_pair(du: float, dv: float, size=(96, 128)):
    """Frame t and frame t+1 in which every scene point moved by (du, dv) pixels (du: columns)."""
    base = _textured(*size)
    base = (base - base.min()) / (base.max() - base.min())
    # frame_next(p) = frame(p - d): content of pixel p of frame t is seen at p + d in frame t+1.
    moved = ndimage.shift(base, (dv, du), order=3, mode="reflect")
    crop = (slice(20, 20 + size[0]), slice(20, 20 + size[1]))
    to_tensor = lambda a: torch.from_numpy(np.repeat(a[crop][None], 3, 0)).float()  # noqa: E731
    return to_tensor(base), to_tensor(moved)


@pytest.mark.parametrize("name", sorted(ESTIMATORS))
def test_convention_flow_is_forward_du_dv(name):
    image, image_next = _shifted_pair(du=3.0, dv=-2.0)
    flow = ESTIMATORS[name]()(image, image_next)
    assert flow.shape == (2, 96, 128) and flow.dtype == torch.float32
    inner = flow[:, 16:-16, 16:-16]
    # A (v, u) swap gives (-2, 3); a backward flow gives (-3, 2): both are > 4 px away.
    assert abs(float(inner[0].median()) - 3.0) < 0.25
    assert abs(float(inner[1].median()) + 2.0) < 0.25


def test_flow_batched_equals_per_pair():
    a, b = _shifted_pair(1.0, 0.5)
    est = OpenCVDISFlow("fast")
    batched = est(torch.stack([a, b]), torch.stack([b, a]))
    assert batched.shape == (2, 2, 96, 128)
    torch.testing.assert_close(batched[0], est(a, b))
    torch.testing.assert_close(batched[1], est(b, a))


def test_flow_bad_inputs():
    est = OpenCVDISFlow("fast")
    with pytest.raises(ValueError, match="differ"):
        est(torch.rand(3, 8, 8), torch.rand(3, 8, 9))
    with pytest.raises(ValueError, match="image"):
        est(torch.rand(8, 8), torch.rand(8, 8))
    with pytest.raises(ValueError, match="preset"):
        OpenCVDISFlow("slow")
    with pytest.raises(ValueError, match="unknown flow estimator"):
        build_flow_estimator("raft")


def test_opencv_missing_is_a_clear_error(monkeypatch):
    monkeypatch.setattr(flow_estimators, "cv2", None)
    monkeypatch.setattr(depth_sources, "cv2", None)
    for cls in (OpenCVDISFlow, OpenCVFarnebackFlow, StereoSGBMDepth):
        with pytest.raises(ImportError, match="opencv"):
            cls()


def test_build_flow_estimator_and_config():
    est = build_flow_estimator("tvl1", num_iter=5)
    assert isinstance(est, SkimageTVL1Flow) and est.num_iter == 5
    assert est.config()["name"] == "tvl1" and est.config()["num_iter"] == 5
    assert build_depth_source("files") is None
    assert isinstance(build_depth_source("stereo", num_disparities=32), StereoSGBMDepth)
    with pytest.raises(ValueError, match="depth source"):
        build_depth_source("lidar")


#: Bounds on the mean EPE over GT-valid pixels of the Middlebury "other" pairs (displacements up to a few px;
#: the zero flow scores 1.3-3.7 px). Published classical results on these scenes are 0.1-0.4 px for TV-L1
#: class methods (Middlebury table); DIS-medium, TV-L1 and ILK measured 0.16-0.35 here, so 0.5 px leaves
#: room for library versions while a convention error (swap, sign, backward flow) scores > the zero flow.
#: Farneback is the least accurate (0.36-0.94 measured): bound 1.2 px and always < 60 % of the zero flow.
MIDDLEBURY_BOUND = {"dis": 0.5, "tvl1": 0.5, "ilk": 0.5, "farneback": 1.2}


@pytest.mark.parametrize("name", sorted(ESTIMATORS))
def test_flow_accuracy_on_middlebury(data_root, name):
    root = data_root / "real" / "middlebury_flow"
    estimator = ESTIMATORS[name]()
    for scene in ("RubberWhale", "Hydrangea", "Dimetrodon"):
        image = image_to_tensor(read_image(root / "other-data" / scene / "frame10.png"))
        image_next = image_to_tensor(read_image(root / "other-data" / scene / "frame11.png"))
        gt, valid = read_flo(root / "other-gt-flow" / scene / "flow10.flo")
        flow = estimator(image, image_next).numpy()
        epe = np.linalg.norm(flow - gt, axis=0)[valid].mean()
        zero = np.linalg.norm(gt, axis=0)[valid].mean()
        print(f"{name} {scene}: EPE {epe:.3f} px (zero flow {zero:.3f})")
        assert epe < MIDDLEBURY_BOUND[name], f"{scene}: EPE {epe:.3f}"
        assert epe < 0.6 * zero


def test_stereo_sgbm_on_middlebury_motorcycle():
    from skimage.data import stereo_motorcycle

    left, right, gt = stereo_motorcycle()  # Middlebury 2014 at 741x500, GT disparity 7-60 px
    sgbm = StereoSGBMDepth(num_disparities=64)
    disparity = sgbm.disparity(left, right)
    known = np.isfinite(gt)
    both = known & np.isfinite(disparity)
    error = np.abs(disparity - gt)[both]
    # SGBM leaves occlusions and the left band unmatched; ~85-87 % of the GT pixels get a disparity. On
    # those, semi-global matching is sub-pixel accurate at the median (0.18 px measured) and its "bad 2.0"
    # rate (Middlebury's metric) is ~6 %; a swapped left/right pair covers ~20 % with a median error ~20 px.
    assert both.sum() / known.sum() > 0.75
    assert np.median(error) < 0.5
    assert (error > 2.0).mean() < 0.12
    depth = sgbm(left, right, focal_length=100.0, baseline=0.2)
    assert depth.shape == (1, 500, 741)
    expected = np.where(np.isfinite(disparity), 100.0 * 0.2 / disparity, 0.0)
    np.testing.assert_allclose(depth[0].numpy(), expected, rtol=1e-6)
    swapped = sgbm.disparity(right, left)
    assert (known & np.isfinite(swapped)).sum() / known.sum() < 0.5


def test_stereo_sgbm_bad_arguments():
    with pytest.raises(ValueError, match="num_disparities"):
        StereoSGBMDepth(num_disparities=20)
    with pytest.raises(ValueError, match="block_size"):
        StereoSGBMDepth(block_size=4)
    with pytest.raises(ValueError, match="baseline"):
        StereoSGBMDepth(num_disparities=16)(np.zeros((8, 32)), np.zeros((8, 32)), 10.0, 0.0)


class _ShiftNet(nn.Module):
    """Predicts a constant flow (its parameter), for wrapping tests."""

    def __init__(self):
        super().__init__()
        self.flow = nn.Parameter(torch.tensor([1.5, -0.5]))

    def forward(self, image, image_next):
        b, _, h, w = image.shape
        return [torch.zeros(b, 2, h, w), self.flow.view(1, 2, 1, 1).expand(b, 2, h, w)]


def test_torch_flow_wraps_a_module(tmp_path):
    flow = TorchFlow(_ShiftNet())(torch.rand(3, 4, 5), torch.rand(3, 4, 5))
    assert flow.shape == (2, 4, 5)
    assert torch.all(flow[0] == 1.5) and torch.all(flow[1] == -0.5)
    weights = tmp_path / "shift.pt"
    net = _ShiftNet()
    net.flow.data = torch.tensor([4.0, 2.0])
    torch.save(net.state_dict(), weights)
    loaded = TorchFlow(_ShiftNet(), weights=weights)
    assert torch.all(loaded(torch.rand(1, 3, 4, 5), torch.rand(1, 3, 4, 5))[:, 0] == 4.0)
    assert loaded.config()["weights"] == str(weights)
    with pytest.raises(FileNotFoundError, match="missing.pt"):
        TorchFlow(_ShiftNet(), weights=tmp_path / "missing.pt")
    with pytest.raises(TypeError, match="nn.Module"):
        TorchFlow(lambda a, b: a)


def test_torch_flow_rejects_wrong_output_shape():
    class Bad(nn.Module):
        def forward(self, a, b):
            return a

    with pytest.raises(ValueError, match="expected"):
        TorchFlow(Bad())(torch.rand(3, 4, 5), torch.rand(3, 4, 5))


def test_torch_depth_depth_and_disparity_outputs():
    class Const(nn.Module):
        def forward(self, image):
            out = torch.full_like(image[:, :1], 2.0)
            out[..., 0, 0] = -1.0  # invalid prediction
            return out

    image = torch.rand(3, 4, 5)
    depth = TorchDepth(Const(), output="depth", scale=3.0)(image)
    assert depth.shape == (1, 4, 5) and float(depth[0, 1, 1]) == 6.0 and float(depth[0, 0, 0]) == 0.0
    depth = TorchDepth(Const(), output="disparity", scale=3.0)(image)
    assert float(depth[0, 1, 1]) == 1.5 and float(depth[0, 0, 0]) == 0.0
    with pytest.raises(ValueError, match="output"):
        TorchDepth(Const(), output="normals")


def test_movo_data_exports_every_public_front_end():
    import movo.data

    for module in (flow_estimators, depth_sources):
        for name in module.__all__:
            if name != "FLOW_ESTIMATORS":
                assert getattr(movo.data, name) is getattr(module, name), name


def test_exception_images_below_an_estimators_minimum_size_are_refused():
    # OpenCV's DIS crashes the process (segmentation fault) on 12x40 images: refused before it is called
    dis = OpenCVDISFlow("medium")
    for height, width in ((12, 40), (7, 5), (40, 12)):
        with pytest.raises(
            ValueError,
            match=f"dis flow needs images of at least 16 pixels on each side, got {height}x{width}",
        ):
            dis(torch.rand(3, height, width), torch.rand(3, height, width))
    assert dis(torch.rand(3, 16, 40), torch.rand(3, 16, 40)).shape == (2, 16, 40)
    assert build_flow_estimator("farneback")(torch.rand(3, 1, 5), torch.rand(3, 1, 5)).shape == (2, 1, 5)
