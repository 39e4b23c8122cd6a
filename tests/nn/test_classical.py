"""LeastSquaresPose: the parameter-free solver "model" on batches of the sample schema."""

import pytest
import torch

from movo.geometry import pose_from_vector, pose_to_vector, rigid_flow
from movo.nn import LeastSquaresPose
from movo.testing import assert_close


def _batch():
    vector = torch.tensor([[0.05, -0.02, 0.2, 0.01, 0.03, -0.02], [0.0, 0.0, -0.1, 0.0, -0.05, 0.0]])
    camera_matrix = torch.tensor([[60.0, 0.0, 19.5], [0.0, 60.0, 14.5], [0.0, 0.0, 1.0]]).expand(2, 3, 3)
    depth = 2.0 + torch.rand(2, 1, 30, 40, generator=torch.Generator().manual_seed(0))
    flow, valid = rigid_flow(depth.double(), pose_from_vector(vector.double()), camera_matrix.double())
    batch = {
        "flow": flow.float(),
        "depth": depth,
        "camera_matrix": camera_matrix,
        "valid": valid,
        "pose": vector,
    }
    return batch


def test_convention_recovers_the_pose_vector():
    batch = _batch()
    model = LeastSquaresPose()
    pose = model(batch)
    assert pose.shape == (2, 6) and pose.dtype == torch.float32
    assert_close(pose, batch["pose"], rtol=0, atol=1e-5)
    assert list(model.parameters()) == []
    assert model.solve(batch).shape == (2, 4, 4)


def test_convention_valid_mask_is_used():
    batch = _batch()
    batch["flow"] = batch["flow"].clone()
    batch["flow"][:, :, :10] += 50.0
    batch["valid"] = batch["valid"].clone()
    batch["valid"][:, :, :10] = False
    assert_close(LeastSquaresPose()(batch), batch["pose"], rtol=0, atol=1e-5)
    ignoring = LeastSquaresPose(use_valid=False, huber_delta=None)(batch)
    assert (ignoring - batch["pose"]).abs().max() > 1e-3


def test_exception_missing_keys():
    with pytest.raises(KeyError, match="camera_matrix"):
        LeastSquaresPose()({"flow": torch.zeros(1, 2, 4, 4), "depth": torch.ones(1, 1, 4, 4)})
    with pytest.raises(TypeError, match="batch dict"):
        LeastSquaresPose()(torch.zeros(1, 2, 4, 4))


def test_real_tum_desk_pairs_with_estimated_flow(data_root):
    """Kinect depth + DIS flow on TUM fr1/desk: the solver's error is a fraction of the motion itself.

    Consecutive frames move about 1 cm and 1.3 degrees; predicting no motion would err by all of it.
    """
    pytest.importorskip("cv2")
    from movo.data import TumRgbd
    from movo.data.flow_estimators import OpenCVDISFlow

    root = data_root / "real" / "tum_rgbd" / "rgbd_dataset_freiburg1_desk_9frames"
    dataset = TumRgbd(root, flow=OpenCVDISFlow(preset="medium"), image_size=(240, 320))
    model = LeastSquaresPose(iterations=30)
    for index in (0, 2, 5):
        sample = dataset[index]
        batch = {k: v[None] for k, v in sample.items() if isinstance(v, torch.Tensor)}
        pose = model(batch)[0].double()
        truth = sample["pose"].double()
        translation_error = (pose[:3] - truth[:3]).norm()
        rotation_error = (pose[3:] - truth[3:]).norm()
        assert translation_error < 0.5 * truth[:3].norm(), (index, translation_error, truth[:3].norm())
        assert rotation_error < 0.35 * truth[3:].norm(), (index, rotation_error, truth[3:].norm())


def test_the_baseline_and_movo_odometry_share_one_solver_and_its_defaults():
    from movo.geometry import LeastSquaresSolver
    from movo.vo import LeastSquaresMethod

    # one set of defaults: the network baseline, the odometry method and the solver agree on every setting
    defaults = LeastSquaresSolver().config()
    assert LeastSquaresPose().solver.config() == LeastSquaresMethod().config() == defaults
    assert LeastSquaresSolver().config()["sample_stride"] == "auto"
    # and one computation: the same poses on the same batch (the baseline returns them as 6-DoF vectors)
    generator = torch.Generator().manual_seed(0)
    K = torch.tensor([[[60.0, 0, 31.5], [0, 60, 23.5], [0, 0, 1]]])
    batch = {
        "flow": torch.randn(2, 2, 48, 64, generator=generator),
        "depth": 2 + torch.rand(2, 1, 48, 64, generator=generator),
        "camera_matrix": K.expand(2, 3, 3),
    }
    torch.testing.assert_close(
        LeastSquaresPose()(batch).double(), pose_to_vector(LeastSquaresMethod()(batch)).float().double()
    )
