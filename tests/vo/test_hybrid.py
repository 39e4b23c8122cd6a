"""The hybrid method and the pose prior of solve_pose: limits, normal equations, never worse than its
start."""

import json

import pytest
import torch
from kornia.geometry.liegroup import Se3

from movo.data import SyntheticDataset
from movo.geometry import pose_from_vector, pose_to_vector, solve_pose
from movo.geometry.pose_solver import pose_prior_residual, reprojection_residuals
from movo.testing import assert_close
from movo.vo import HybridMethod, LeastSquaresMethod, PriorCalibration, calibrate_prior, prior_information
from movo.vo.frames import collate_pairs
from tests.helpers import rigid_scene

POSES = torch.tensor(
    [[0.10, -0.05, 0.30, 0.02, -0.03, 0.01], [-0.20, 0.10, -0.10, 0.05, 0.05, -0.10]], dtype=torch.float64
)


def _scene(height=24, width=32, seed=0, noise=0.5):
    return rigid_scene(POSES, height, width, seed, noise)


class _Stub:
    """A 'network' returning fixed 6-DoF vectors."""

    def __init__(self, vectors):
        self.vectors = vectors

    def pose(self, batch):
        return self.vectors


def _perturb(T, seed, scale=0.05):
    generator = torch.Generator().manual_seed(seed)
    noise = scale * torch.randn(T.shape[0], 6, generator=generator, dtype=torch.float64)
    return T @ pose_from_vector(noise)


def test_prior_residual_jacobian_matches_finite_differences():
    T = pose_from_vector(POSES)
    prior = _perturb(T, seed=3, scale=0.3)  # rotations of ~0.5 rad apart: J_r^-1 far from identity
    _, jacobian = pose_prior_residual(T, prior)
    eps = 1e-6
    numeric = torch.zeros_like(jacobian)
    for k in range(6):
        step = torch.zeros(T.shape[0], 6, dtype=torch.float64)
        step[:, k] = eps
        # the solver's update: G <- exp(xi) G, i.e. T <- T exp(-xi)
        plus = pose_prior_residual(T @ Se3.exp(-step).matrix(), prior)[0]
        minus = pose_prior_residual(T @ Se3.exp(step).matrix(), prior)[0]
        numeric[:, :, k] = (plus - minus) / (2 * eps)
    assert_close(jacobian, numeric, rtol=0, atol=1e-7)


def test_prior_residual_by_hand():
    T = torch.eye(4, dtype=torch.float64)[None].clone()
    prior = pose_from_vector(torch.tensor([[0.1, 0.2, 0.3, 0.0, 0.0, 0.25]], dtype=torch.float64))
    residual, _ = pose_prior_residual(T, prior)
    # t - t0 and log(R0^T R) = log(Rz(-0.25)) = (0, 0, -0.25)
    assert_close(residual, torch.tensor([[-0.1, -0.2, -0.3, 0.0, 0.0, -0.25]], dtype=torch.float64))


def test_normal_equations_match_the_closed_form_first_order_solution():
    # Plain least squares with a prior: in the quadratic model around the pixel minimum x*, the minimiser
    # is x* + (H + L)^-1 L (x0 - x*) (L in the local coordinates), with H = J^T J / N from finite
    # differences of the residuals (exact flow: zero residuals at x*, so J^T J is the cost's Hessian).
    flow, depth, K, valid, _ = _scene(noise=0.0)
    minimum = solve_pose(flow, depth, K, valid, huber_delta=None, iterations=50, tolerance=1e-14)
    prior = (
        minimum
        @ Se3.exp(-1e-4 * torch.tensor([[1.0, -2.0, 0.5, 0.3, -0.4, 0.8]] * 2, dtype=torch.float64)).matrix()
    )
    information = torch.diag(torch.tensor([4e3, 2e3, 1e3, 3e4, 5e4, 2e4], dtype=torch.float64))
    estimate = solve_pose(
        flow,
        depth,
        K,
        valid,
        huber_delta=None,
        iterations=50,
        tolerance=1e-14,
        prior_T_rel=prior,
        prior_information=information,
    )
    eps = 1e-6
    for b in range(2):
        columns = []
        for k in range(6):
            step = torch.zeros(1, 6, dtype=torch.float64)
            step[0, k] = eps
            plus = reprojection_residuals(
                flow[b : b + 1],
                depth[b : b + 1],
                K[b : b + 1],
                minimum[b : b + 1] @ Se3.exp(-step).matrix(),
                valid[b : b + 1],
            )[0]
            minus = reprojection_residuals(
                flow[b : b + 1],
                depth[b : b + 1],
                K[b : b + 1],
                minimum[b : b + 1] @ Se3.exp(step).matrix(),
                valid[b : b + 1],
            )[0]
            columns.append(((plus - minus) / (2 * eps)).reshape(-1))
        J = torch.stack(columns, dim=1)
        H = J.T @ J / valid[b].sum()
        # local coordinates: T = minimum exp(-x); the prior is at x0 = 1e-4 * (1, -2, ...)
        x0 = 1e-4 * torch.tensor([1.0, -2.0, 0.5, 0.3, -0.4, 0.8], dtype=torch.float64)
        # the prior's residual near x0 is -diag(R, I) (x - x0): its information on x is P^T L P
        P = torch.block_diag(minimum[b, :3, :3], torch.eye(3, dtype=torch.float64))
        prior_on_x = P.T @ information @ P
        expected = torch.linalg.solve(H + prior_on_x, prior_on_x @ x0)
        local = -Se3.from_matrix(torch.linalg.inv(minimum[b]) @ estimate[b]).log()
        assert_close(local, expected, rtol=1e-3, atol=1e-9)


def test_weight_zero_is_least_squares_and_huge_weight_is_the_prior():
    flow, depth, K, valid, T_rel = _scene()
    batch = {"flow": flow, "depth": depth, "camera_matrix": K, "valid": valid}
    start = _perturb(T_rel, seed=1)
    network = _Stub(pose_to_vector(start))
    solver = LeastSquaresMethod(sample_stride=1, tolerance=1e-12, iterations=50)
    sigma = [0.01] * 3 + [0.005] * 3
    least_squares = solver(batch)
    assert_close(HybridMethod(network, sigma, 0.0, solver)(batch), least_squares, rtol=0, atol=1e-9)
    assert_close(HybridMethod(network, sigma, 1e9, solver)(batch), start, rtol=0, atol=1e-7)
    between = HybridMethod(network, sigma, 1e-2, solver)(batch)
    assert not torch.allclose(between, least_squares, atol=1e-6)
    assert not torch.allclose(between, start, atol=1e-6)


def _reprojection(batch, T_rel):
    """Mean reprojection error (pixels) of each pair."""
    residual, mask = reprojection_residuals(
        batch["flow"].double(),
        batch["depth"].double(),
        batch["camera_matrix"].double(),
        T_rel,
        batch["valid"],
    )
    return residual.norm(dim=1).sum(dim=(1, 2)) / mask.sum(dim=(1, 2, 3))


def test_convention_hybrid_never_worse_than_its_start_on_exact_synthetic_flow():
    # For any weight: in the prior's metric ||r(T, truth)||_L the hybrid is never further from the truth
    # than its start (the quadratic model's (H + L)^-1 L contraction), and its reprojection error is never
    # larger (it lowers pixel cost + prior, and the prior is 0 at the start). With the data term dominating
    # (weight 1e-8 here) translation and rotation errors are each no larger than the start's; in between,
    # the solver may trade one for the other along the t_x / r_y ambiguity of a narrow field of view.
    dataset = SyntheticDataset("indoor", num_sequences=3, sequence_length=9, image_size=(48, 64), seed=5)
    pairs = [dataset[i] for i in range(len(dataset))]
    truth = torch.stack([pair.pop("T_rel") for pair in pairs]).double()
    for pair in pairs:
        pair.pop("pose")
    batch = collate_pairs(pairs)
    sigma = torch.tensor([0.01] * 3 + [0.005] * 3, dtype=torch.float64)
    solver = LeastSquaresMethod(sample_stride=1)
    for seed, scale in ((0, 0.003), (1, 0.01), (2, 0.03)):
        start = _perturb(truth, seed=seed, scale=scale)
        start_error = pose_prior_residual(start, truth)[0]
        for weight in (1e-8, 1e-6, 1e-4, 1e-2, 1.0):
            estimate = HybridMethod(_Stub(pose_to_vector(start)), sigma.tolist(), weight, solver)(batch)
            error = pose_prior_residual(estimate, truth)[0]
            assert ((error / sigma).norm(dim=-1) <= (start_error / sigma).norm(dim=-1) + 1e-6).all()
            reprojection = _reprojection(batch, estimate)
            assert (reprojection <= _reprojection(batch, start) + 1e-9).all()
            if weight <= 1e-8:
                for index in (slice(0, 3), slice(3, 6)):
                    assert (error[:, index].norm(dim=-1) <= start_error[:, index].norm(dim=-1)).all()
    assert len(truth) == 24


def test_prior_information_scales_with_focal_length_and_validates():
    K = torch.tensor([[[100.0, 0, 16], [0, 200, 12], [0, 0, 1]]], dtype=torch.float64)
    information = prior_information([0.1, 0.1, 0.1, 0.01, 0.01, 0.01], 2.0, K)
    assert_close(
        information[0].diagonal(),
        2.0 * 100 * 200 * torch.tensor([100.0] * 3 + [1e4] * 3, dtype=torch.float64),
    )
    with pytest.raises(ValueError, match="sigma"):
        prior_information([0.1] * 5, 1.0, K)
    with pytest.raises(ValueError, match="weight"):
        prior_information([0.1] * 6, -1.0, K)


def test_exception_prior_arguments_name_the_argument():
    flow, depth, K, valid, T_rel = _scene()
    with pytest.raises(ValueError, match="prior_information"):
        solve_pose(flow, depth, K, prior_T_rel=T_rel)
    with pytest.raises(ValueError, match="prior_T_rel"):
        solve_pose(flow, depth, K, prior_information=torch.eye(6))
    with pytest.raises(ValueError, match="prior_information"):
        solve_pose(flow, depth, K, prior_T_rel=T_rel, prior_information=torch.eye(5))
    with pytest.raises(ValueError, match="sample_stride"):
        solve_pose(flow, depth, K, sample_stride=0)


def test_calibrate_prior_records_sigma_and_picks_a_candidate(tmp_path):
    from movo.data import build_flow_estimator

    dataset = SyntheticDataset("indoor", num_sequences=1, sequence_length=6, image_size=(48, 64), seed=90)
    truth = torch.stack([dataset[i]["pose"] for i in range(len(dataset))]).double()
    offset = torch.tensor([0.01, 0.0, 0.0, 0.0, 0.002, 0.0], dtype=torch.float64)
    network = _Stub(truth + offset)  # a network off by a known bias
    calibration = calibrate_prior(network, dataset, build_flow_estimator("dis"), weights=(0.0, 1.0, 1e6))
    assert_close(torch.tensor(calibration.sigma[0]), torch.tensor(0.01, dtype=torch.float64))
    assert calibration.sigma[1] < 1e-6
    assert set(calibration.scores) == {"0", "1", "1e+06"} and calibration.num_pairs == 5
    assert calibration.weight == min(
        calibration.scores, key=calibration.scores.get
    ) or calibration.weight in (0.0, 1.0, 1e6)
    assert calibration.scores[f"{calibration.weight:g}"] == min(calibration.scores.values())
    path = calibration.save(tmp_path / "prior.json")
    assert PriorCalibration.load(path) == calibration
    (tmp_path / "bad.json").write_text(json.dumps({"sigma": [1, 2], "weight": 1}))
    with pytest.raises(ValueError, match="bad.json"):
        PriorCalibration.load(tmp_path / "bad.json")


def test_calibrate_command_writes_a_prior_file(tmp_path, capsys):
    from lightning.pytorch import Trainer

    from movo.lightning.task import VisualOdometryTask
    from movo.vo.calibrate import main

    assert (
        main(
            [
                "--checkpoint",
                str(tmp_path / "missing.ckpt"),
                "--image-size",
                "24",
                "32",
                "--out",
                str(tmp_path / "p.json"),
            ]
        )
        == 2
    )
    assert "checkpoint not found" in capsys.readouterr().err
    task = VisualOdometryTask(network="gated", input="flow", input_size=(24, 32))
    trainer = Trainer(logger=False, enable_checkpointing=False, enable_progress_bar=False)
    trainer.strategy.connect(task)
    trainer.save_checkpoint(tmp_path / "tiny.ckpt")
    args = [
        "--checkpoint",
        str(tmp_path / "tiny.ckpt"),
        "--image-size",
        "48",
        "64",
        "--sequences",
        "1",
        "--sequence-length",
        "4",
        "--out",
        str(tmp_path / "prior.json"),
    ]
    assert main(args) == 0
    prior = PriorCalibration.load(tmp_path / "prior.json")
    assert prior.num_pairs == 3 and prior.source["seed"] == 90_000 and prior.source["image_size"] == [48, 64]
    assert prior.scores[f"{prior.weight:g}"] == min(prior.scores.values())


@pytest.mark.parametrize(
    "document, message",
    [
        ({"sigma": [0.01] * 6, "weight": float("nan")}, "weight must be a finite number >= 0, got nan"),
        ({"sigma": [0.01] * 5 + [float("inf")], "weight": 0.0}, "sigma must hold 6 positive finite numbers"),
    ],
)
def test_exception_prior_file_with_non_finite_numbers_is_named(tmp_path, document, message):
    path = tmp_path / "prior.json"
    path.write_text(json.dumps(document))  # json writes NaN / Infinity, and reads them back
    with pytest.raises(ValueError, match=f"{path}: {message}"):
        PriorCalibration.load(path)
