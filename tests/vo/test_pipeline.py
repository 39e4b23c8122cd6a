"""movo.odometry and its parts: the pair stream (each frame once, no ground truth), methods, fused
networks."""

from __future__ import annotations

import numpy as np
import pytest
import torch

import movo
from movo.data import FramePairDataset, SyntheticDataset
from movo.geometry.least_squares import auto_stride
from movo.nn import GatedConv2d, PoseRegressor
from movo.testing import assert_close
from movo.vo import LeastSquaresMethod, NetworkMethod, PairStream, collate_pairs, odometry
from movo.vo.fusion import FusedGatedConv2d, fuse_gated_convolutions
from movo.vo.pipeline import relative_poses, to_trajectory


class _Frames(FramePairDataset):
    """Frames of a synthetic sequence behind the per-frame reader API, counting reads; no ground truth."""

    def __init__(self, source: SyntheticDataset, fail_at: int | None = None) -> None:
        super().__init__()
        self.source = source
        self.name = source.sequences[0]
        self._num_frames = {self.name: source.num_frames(self.name)}
        self._poses = {self.name: np.tile(np.eye(4), (self._num_frames[self.name], 1, 1))}
        self._finish()
        self.reads: list[int] = []
        self.fail_at = fail_at

    def load_image(self, sequence, frame):
        self.reads.append(frame)
        if frame == self.fail_at:
            raise OSError(f"cannot read frame {frame}")
        image = self.source.render(sequence, frame).image
        return (image.permute(1, 2, 0).numpy() * 255).round().astype(np.uint8)

    def native_size(self, sequence):
        return tuple(self.source.image_size)

    def native_camera_matrix(self, sequence):
        return self.source.camera_matrix.double().numpy()

    def load_depth(self, sequence, frame):
        return self.source.render(sequence, frame).depth.float()

    def relative_pose(self, sequence, frame, frame_next):
        raise AssertionError("the ground truth was read")

    def trajectory(self, sequence):
        raise AssertionError("the ground truth was read")


@pytest.fixture(scope="module")
def synthetic():
    return SyntheticDataset("indoor", sequence_length=7, image_size=(48, 64), seed=3)


def test_odometry_recovers_the_synthetic_trajectory_from_exact_flow(synthetic):
    trajectory = movo.odometry(synthetic, "least_squares", flow=None, batch_size=4)
    assert trajectory.format == "tum" and len(trajectory) == 7
    np.testing.assert_allclose(trajectory.timestamps, synthetic.timestamps(synthetic.sequences[0]))
    np.testing.assert_allclose(trajectory.poses, synthetic.trajectory(synthetic.sequences[0]), atol=1e-6)


def test_pair_stream_reads_each_frame_once_and_no_ground_truth(synthetic):
    dataset = _Frames(synthetic)
    pairs = list(PairStream(dataset, dataset.name, flow_estimator=lambda a, b: torch.zeros(2, *a.shape[1:])))
    assert sorted(dataset.reads) == list(range(7))
    assert [pair["frame"] for pair in pairs] == list(range(6))
    assert all("T_rel" not in pair and "pose" not in pair for pair in pairs)
    assert_close(pairs[0]["image_next"], pairs[1]["image"])
    assert pairs[0]["valid"].dtype == torch.bool and pairs[0]["depth"].shape == (1, 48, 64)
    # the trajectory of a dataset without per-frame ground truth: the method never needed it
    trajectory = odometry(dataset, "least_squares", flow="dis")
    assert trajectory.format == "kitti" and len(trajectory) == 7


def test_pair_stream_prefetch_gives_the_same_pairs_and_raises_reader_errors(synthetic):
    dataset = _Frames(synthetic)
    flow = movo.data.build_flow_estimator("dis")
    threaded = list(PairStream(dataset, dataset.name, flow, start=2, prefetch=3, workers=2))
    inline = list(PairStream(dataset, dataset.name, flow, start=2, prefetch=0))
    assert [p["frame"] for p in threaded] == [2, 3, 4, 5]
    for a, b in zip(threaded, inline):
        assert torch.equal(a["flow"], b["flow"]) and torch.equal(a["depth"], b["depth"])
    with pytest.raises(OSError, match="frame 4"):
        list(PairStream(_Frames(synthetic, fail_at=4), dataset.name, flow))
    with pytest.raises(ValueError, match="start"):
        PairStream(dataset, dataset.name, flow, start=6)


def test_relative_poses_resumes_from_done_poses(synthetic):
    name = synthetic.sequences[0]
    method = LeastSquaresMethod()
    whole = relative_poses(synthetic, name, method, batch_size=2)
    saved = []
    part = relative_poses(synthetic, name, method, done=whole[:3], batch_size=2, on_batch=saved.append)
    np.testing.assert_array_equal(part, whole)
    assert [len(s) for s in saved] == [5, 6]


def test_least_squares_result_does_not_depend_on_the_batch(synthetic):
    pairs = [synthetic[i] for i in range(4)]
    method = LeastSquaresMethod(sample_stride=2)
    together = method(collate_pairs(pairs))
    alone = torch.cat([method(collate_pairs([pair])) for pair in pairs])
    assert together.dtype == torch.float64 and torch.equal(together, alone)


def test_convention_least_squares_starts_at_initial(synthetic):
    batch = collate_pairs([synthetic[i] for i in range(2)])
    truth = batch["T_rel"].double()
    start = truth.clone()
    start[:, :3, 3] += 0.05
    # no iteration: the start itself (the identity without one); one step moves it towards the truth
    # (the start is a float32 pose: its rigid inverse, taken twice, is itself to about 1e-8)
    assert_close(LeastSquaresMethod(iterations=0).solve(batch, initial=start), start, rtol=0, atol=1e-7)
    identity = torch.eye(4, dtype=torch.float64).expand(2, 4, 4)
    assert_close(LeastSquaresMethod(iterations=0).solve(batch), identity, rtol=0, atol=1e-12)
    one_step = LeastSquaresMethod(iterations=1).solve(batch, initial=start)
    assert (one_step - truth).abs().max() < 0.1 * (start - truth).abs().max()


def test_auto_stride_keeps_the_pixel_budget():
    for size in ((240, 320), (480, 640), (376, 1241), (96, 320), (24, 32)):
        stride = auto_stride(size, 10_000)
        pixels = [-(-size[0] // s) * -(-size[1] // s) for s in (max(stride - 1, 1), stride)]
        assert pixels[1] <= 10_000 and (stride == 1 or pixels[0] > 10_000)


def test_chain_and_trajectory_formats():
    step = np.eye(4)
    step[:3, :3] = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # 90 deg about z
    step[0, 3] = 1.0
    poses = to_trajectory(np.stack([step, step])).poses
    # T_2 = step @ step: the second 1 m step is along the rotated x axis (the world's y)
    np.testing.assert_allclose(poses[2][:3, 3], [1.0, 1.0, 0.0], atol=1e-15)
    assert to_trajectory(np.stack([step])).frames.tolist() == [0, 1]
    with pytest.raises(ValueError, match="timestamps"):
        to_trajectory(np.stack([step]), timestamps=np.zeros(3))


def test_odometry_errors(synthetic):
    two = SyntheticDataset("indoor", num_sequences=2, sequence_length=3, image_size=(24, 32))
    with pytest.raises(ValueError, match="sequence="):
        odometry(two)
    with pytest.raises(KeyError, match="unknown sequence"):
        odometry(synthetic, sequence="nope")
    with pytest.raises(ValueError, match="method"):
        odometry(synthetic, "magic")
    with pytest.raises(ValueError, match="needs a checkpoint"):
        odometry(synthetic, "checkpoint")
    with pytest.raises(FileNotFoundError, match="never downloads"):
        odometry(synthetic, "hybrid", checkpoint="missing.ckpt", prior=([0.1] * 6, 1.0))


@pytest.mark.parametrize("gated, batch_norm", [(True, False), (False, False), (True, True)])
def test_fused_gated_convolution_equals_the_layer(gated, batch_norm):
    torch.manual_seed(0)
    layer = GatedConv2d(3, 8, kernel_size=5, stride=2, gated=gated, batch_norm=batch_norm)
    if batch_norm:  # running statistics away from (0, 1)
        layer.train()
        for _ in range(3):
            layer(torch.randn(4, 3, 12, 20) * 3 + 1)
    layer.eval()
    x = torch.randn(2, 3, 12, 20)
    assert_close(FusedGatedConv2d(layer)(x), layer(x), rtol=1e-5, atol=1e-6)


def test_fused_network_gives_the_same_poses():
    torch.manual_seed(0)
    network = PoseRegressor(7, input_size=(24, 80)).eval()
    fused = fuse_gated_convolutions(network)
    assert not any(isinstance(m, GatedConv2d) for m in fused.modules())
    assert any(isinstance(m, GatedConv2d) for m in network.modules())  # the original is untouched
    x = torch.randn(3, 7, 24, 80)
    assert_close(fused(x), network(x), rtol=1e-4, atol=1e-6)


def test_network_method_fused_and_plain_agree(synthetic):
    from movo.lightning.task import VisualOdometryTask

    torch.manual_seed(0)
    task = VisualOdometryTask(network="gated", input="motion_maps", input_size=(24, 32))
    batch = collate_pairs([synthetic[i] for i in range(3)])
    fused, plain = NetworkMethod(task), NetworkMethod(task, fuse=False)
    assert fused.image_size == (24, 32) and fused.needs_depth
    assert_close(fused.pose(batch), plain.pose(batch), rtol=1e-4, atol=1e-7)
    assert fused.config()["input_size"] == [24, 32]


def test_pair_stream_threads_end_when_the_consumer_stops(synthetic):
    import threading
    import time

    dataset = _Frames(synthetic)
    before = {t.name for t in threading.enumerate()}
    pairs = iter(PairStream(dataset, dataset.name, movo.data.build_flow_estimator("dis"), prefetch=1))
    assert next(pairs)["frame"] == 0
    pairs.close()  # the consumer stops after one pair
    deadline = time.time() + 5
    while time.time() < deadline and any(t.name.startswith("movo-") for t in threading.enumerate()):
        time.sleep(0.05)
    assert not any(t.name.startswith("movo-") for t in threading.enumerate()), before
