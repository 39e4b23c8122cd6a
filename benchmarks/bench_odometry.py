"""Speed and accuracy of ``movo odometry`` against the per-pair loop, measured side by side in one run.

    MOVO_TEST_DATA=/path/to/test-data python benchmarks/bench_odometry.py [--frames 200] [--threads 1]
        [--checkpoint CKPT --prior PRIOR.json]

The reference is what a user wrote before ``movo odometry`` existed: for every pair ``dataset[i]`` of a
reader with the flow estimator inside (each frame read, decoded and resized twice, DIS run on the pair) and
:func:`movo.geometry.solve_pose` with its defaults on all pixels, one pair after the other. ``movo odometry``
(:func:`movo.odometry`) reads each frame once, decodes frames and computes flow in background threads
while the main thread solves, and solves on a regular subset of the pixels
(:data:`movo.geometry.least_squares.DEFAULT_MAX_PIXELS`) to a tolerance of 1e-8. Both run on TUM RGB-D fr1/rpy
(200 frames, Kinect depth) at 240x320, and, for the network, at 96x320. Frames per second = pairs / wall time
end to end (opening the reader excluded). Accuracy: the subset solve against the full solve on synthetic pairs
with exact flow and with DIS flow (mean |error| per DoF group against the truth), and ATE / RPE on the real
frames against their ground truth (withheld from the methods).

Without ``--checkpoint`` the network is an untrained gated motion-map network (speed only), the hybrid's
prior sigma = 0.01 m / 0.01 rad with weight 1e-6.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import torch

from movo.data import SyntheticDataset, TumRgbd, build_flow_estimator
from movo.geometry import pose_to_vector, solve_pose
from movo.metrics import Trajectory
from movo.metrics.evaluation import EvaluationSettings, evaluate_sequence
from movo.vo import (
    HybridMethod,
    LeastSquaresMethod,
    NetworkMethod,
    PriorCalibration,
    load_checkpoint,
    odometry,
)
from movo.vo.frames import collate_pairs
from movo.vo.pipeline import to_trajectory

TUM_RPY = "real/tum_rgbd/rgbd_dataset_freiburg1_rpy_200frames"


def _load() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


class _FirstFrames:
    """The first ``count`` frames of a one-sequence reader (everything else delegated to it)."""

    def __init__(self, dataset, count: int) -> None:
        self.dataset = dataset
        self.name = dataset.sequences[0]
        self.count = min(count, dataset.num_frames(self.name))

    def __getattr__(self, name):
        return getattr(self.dataset, name)

    def num_frames(self, sequence: str) -> int:
        return self.count

    def __len__(self) -> int:
        return self.count - 1

    def __getitem__(self, index: int):
        return self.dataset.make_sample(self.name, index, index + 1)

    def trajectory(self, sequence: str) -> np.ndarray:
        return self.dataset.trajectory(sequence)[: self.count]

    def frame_times(self) -> np.ndarray:
        times = getattr(self.dataset, "timestamps", None)
        times = times(self.name) if callable(times) else self.dataset.frame_timestamps[self.name]
        return np.asarray(times)[: self.count]

    def timestamps(self, sequence: str) -> np.ndarray:
        return self.frame_times()


def _tum(root: Path, size, flow=None, frames=None) -> _FirstFrames:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        dataset = TumRgbd(root, image_size=size, flow=flow)
    return _FirstFrames(dataset, frames or dataset.num_frames(dataset.sequences[0]))


def per_pair_loop(dataset, solve) -> tuple[np.ndarray, float]:
    """The reference: ``dataset[i]`` then ``solve(sample)`` pair after pair; (N-1, 4, 4) and seconds."""
    start = time.perf_counter()
    poses = []
    for index in range(len(dataset)):
        sample = dataset[index]
        for key in ("T_rel", "pose"):
            sample.pop(key)
        poses.append(solve(sample))
    return np.stack(poses), time.perf_counter() - start


def full_solve(sample) -> np.ndarray:
    batch = {k: v[None] for k, v in sample.items() if isinstance(v, torch.Tensor)}
    return (
        solve_pose(batch["flow"], batch["depth"], batch["camera_matrix"], batch["valid"])[0].double().numpy()
    )


def timed_odometry(dataset, method, **kwargs) -> tuple[np.ndarray, float]:
    start = time.perf_counter()
    trajectory = odometry(dataset, method, **kwargs)
    seconds = time.perf_counter() - start
    return np.linalg.inv(trajectory.poses[:-1]) @ trajectory.poses[1:], seconds


def trajectory_errors(dataset, T_rel) -> dict[str, float]:
    name = dataset.sequences[0]
    stamps = dataset.frame_times()
    gt = Trajectory(poses=dataset.trajectory(name), timestamps=stamps, format="tum")
    estimate = to_trajectory(T_rel, stamps)
    numbers = evaluate_sequence(name, gt, estimate, EvaluationSettings(align="se3")).headline()
    return {"ate": numbers["ate"], "rpe_t": numbers["rpe_t"], "rpe_r": numbers["rpe_r"]}


def synthetic_accuracy(flow_name: str | None, size=(240, 320)) -> tuple[dict, dict]:
    """Mean |error| (translation m, rotation rad) of the full and the subset solve on synthetic pairs."""
    noise = {"depth_noise": 0.0025, "depth_holes": 0.02} if flow_name else {}
    dataset = SyntheticDataset(
        "indoor", num_sequences=4, sequence_length=9, image_size=size, seed=4242, **noise
    )
    estimator = build_flow_estimator(flow_name) if flow_name else None
    errors = {"full": [], "subset": []}
    subset = LeastSquaresMethod()
    for index in range(len(dataset)):
        sample = dataset[index]
        truth = pose_to_vector(sample.pop("T_rel").double()[None])[0]
        sample.pop("pose")
        if estimator is not None:
            sample["flow"] = estimator(sample["image"], sample["image_next"])
            sample["valid"] = torch.isfinite(sample["flow"]).all(dim=0, keepdim=True) & (sample["depth"] > 0)
        full = pose_to_vector(torch.from_numpy(full_solve(sample))[None])[0]
        fast = pose_to_vector(subset(collate_pairs([sample])))[0]
        errors["full"].append((full - truth).abs())
        errors["subset"].append((fast - truth).abs())
    out = {}
    for name, values in errors.items():
        values = torch.stack(values)
        out[name] = {
            "t": float(values[:, :3].norm(dim=-1).mean()),
            "r": float(values[:, 3:].norm(dim=-1).mean()),
        }
    return out["full"], out["subset"]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--data", type=Path, default=os.environ.get("MOVO_TEST_DATA"), help="shared data root"
    )
    parser.add_argument("--frames", type=int, default=200, help="frames of fr1/rpy used")
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads (both sides)")
    parser.add_argument("--checkpoint", type=Path, help="a trained network for the hybrid (90x160 indoor)")
    parser.add_argument("--prior", type=Path, help="the hybrid's prior calibration")
    args = parser.parse_args(argv)
    if args.data is None:
        print("set MOVO_TEST_DATA or pass --data", file=sys.stderr)
        return 2
    torch.set_num_threads(args.threads)
    root = Path(args.data) / TUM_RPY
    print(
        f"movo odometry benchmark: TUM fr1/rpy, {args.frames} frames, torch threads {args.threads}, "
        f"{os.cpu_count()} cores, load average at start {_load()}"
    )
    dis = build_flow_estimator("dis")
    rows = []

    # -- least squares at 240x320 --------------------------------------------------------------------
    reference = _tum(root, (240, 320), flow=dis, frames=args.frames)
    plain = _tum(root, (240, 320), frames=args.frames)
    pairs = len(reference)
    loop_poses, loop_seconds = per_pair_loop(reference, full_solve)
    fast_poses, fast_seconds = timed_odometry(plain, "least_squares", flow=dis)
    rows.append(("least squares 240x320", pairs / loop_seconds, pairs / fast_seconds))
    accuracy = {
        "per-pair loop, full solve": trajectory_errors(reference, loop_poses),
        "movo odometry least_squares": trajectory_errors(plain, fast_poses),
    }

    # -- hybrid at 240x320 ------------------------------------------------------------------------------
    if args.checkpoint is not None:
        network = NetworkMethod(load_checkpoint(args.checkpoint), args.checkpoint)
    else:
        from movo.lightning.task import VisualOdometryTask

        torch.manual_seed(0)
        network = NetworkMethod(
            VisualOdometryTask(network="gated", input="motion_maps", input_size=(90, 160))
        )
    if args.prior is not None:
        prior = PriorCalibration.load(args.prior)
        sigma, weight = prior.sigma, prior.weight
    else:
        sigma, weight = [0.01] * 6, 1e-6
    hybrid = HybridMethod(network, sigma, weight)
    hybrid_poses, hybrid_seconds = timed_odometry(plain, hybrid, flow=dis)
    rows.append(("hybrid 240x320 (vs the same loop)", pairs / loop_seconds, pairs / hybrid_seconds))
    accuracy["movo odometry hybrid"] = trajectory_errors(plain, hybrid_poses)

    # -- a network at 96x320 ---------------------------------------------------------------------------
    from movo.lightning.task import VisualOdometryTask

    torch.manual_seed(0)
    net96 = NetworkMethod(VisualOdometryTask(network="gated", input="motion_maps", input_size=(96, 320)))
    reference96 = _tum(root, (96, 320), flow=dis, frames=args.frames)
    plain96 = _tum(root, (96, 320), frames=args.frames)

    def network_one(sample):
        return net96(collate_pairs([sample]))[0].numpy()

    net_loop, net_loop_seconds = per_pair_loop(reference96, network_one)
    net_poses, net_seconds = timed_odometry(plain96, net96, flow=dis)
    rows.append(("checkpoint 96x320", pairs / net_loop_seconds, pairs / net_seconds))
    same = float(np.abs(net_loop - net_poses).max())
    # the ceiling: the network's forward alone (batches of 8 pairs already in memory), fused and not
    batch = collate_pairs([reference96[i] for i in range(8)])
    unfused = NetworkMethod(net96.task, fuse=False)
    forward = {}
    for name, method in (("fused", net96), ("unfused", unfused)):
        method.pose(batch)
        start = time.perf_counter()
        for _ in range(3):
            method.pose(batch)
        forward[name] = 24 / (time.perf_counter() - start)

    # -- accuracy of the subset solve on synthetic pairs -------------------------------------------------
    exact_full, exact_subset = synthetic_accuracy(None)
    dis_full, dis_subset = synthetic_accuracy("dis")

    print(f"load average at end {_load()}\n")
    print("| pipeline | per-pair loop (frames/s) | movo odometry (frames/s) | ratio |")
    print("| --- | --- | --- | --- |")
    for name, before, after in rows:
        print(f"| {name} | {before:.2f} | {after:.2f} | {after / before:.2f}x |")
    print(
        f"| network forward alone, 96x320, batch 8: unfused / fused | | {forward['unfused']:.2f} / "
        f"{forward['fused']:.2f} | {forward['fused'] / forward['unfused']:.2f}x |"
    )
    print(f"\nnetwork poses, loop vs movo odometry: max |difference| {same:.2g}")
    print("\nreal TUM fr1/rpy, SE(3)-aligned (ground truth withheld from the methods):\n")
    print("| method | ATE (m) | RPE_t (m) | RPE_r (deg) |")
    print("| --- | --- | --- | --- |")
    for name, numbers in accuracy.items():
        print(f"| {name} | {numbers['ate']:.4f} | {numbers['rpe_t']:.4f} | {numbers['rpe_r']:.3f} |")
    print("\nsynthetic indoor pairs at 240x320 (32 pairs), mean |error| against the truth:\n")
    print("| flow | full solve t (m) | subset t (m) | full solve r (rad) | subset r (rad) |")
    print("| --- | --- | --- | --- | --- |")
    for name, full, subset in (("exact", exact_full, exact_subset), ("DIS", dis_full, dis_subset)):
        print(f"| {name} | {full['t']:.3g} | {subset['t']:.3g} | {full['r']:.3g} | {subset['r']:.3g} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
