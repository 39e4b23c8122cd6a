"""Speed of movo.metrics against evo on KITTI 00 (4541 poses) and a perturbed copy, measured in one run.

    MOVO_TEST_DATA=/path/to/test-data python benchmarks/bench_metrics.py [--repeats 7]

evo is a benchmark-only dependency (``pip install evo``). Each line prints the median wall time of both
sides over the repeats and the ratio evo / movo. Both sides start from in-memory (N, 4, 4) float64 arrays
(evo: a ``PosePath3D`` built once, copied before alignment as ``evo_ape`` does), and both compute the same
statistics; the "(t + r)" lines also compute the rotation errors (movo computes them when first read).
"""

from __future__ import annotations

import argparse
import copy
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from movo.metrics import ate, kitti_errors, kitti_rmse, read_trajectory, rpe
from movo.metrics._se3 import quaternion_to_matrix


def perturbed_copy(gt: np.ndarray, seed: int = 0) -> np.ndarray:
    """Chain the ground truth's relative motions with small rotation and translation noise (drift)."""
    rng = np.random.default_rng(seed)
    relative = np.linalg.inv(gt[:-1]) @ gt[1:]
    noise = np.eye(4)[None].repeat(len(relative), 0)
    noise[:, :3, :3] = quaternion_to_matrix(
        np.c_[rng.normal(0, 2e-4, (len(relative), 3)), np.ones(len(relative))]
    )
    noise[:, :3, 3] = rng.normal(0, 0.01, (len(relative), 3))
    pred = [gt[0]]
    for step in relative @ noise:
        pred.append(pred[-1] @ step)
    return np.stack(pred)


def median_times(functions, repeats: int) -> list[float]:
    """Median wall time of each function; the functions alternate within every repeat, so that a change
    of machine load affects all of them alike."""
    for function in functions:
        function()  # warm-up (imports, caches)
    times: list[list[float]] = [[] for _ in functions]
    for _ in range(repeats):
        for function, bucket in zip(functions, times):
            start = time.perf_counter()
            function()
            bucket.append(time.perf_counter() - start)
    return [statistics.median(bucket) for bucket in times]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--data", type=Path, default=os.environ.get("MOVO_TEST_DATA"), help="shared data root"
    )
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args(argv)
    if args.data is None:
        print("set MOVO_TEST_DATA or pass --data", file=sys.stderr)
        return 2
    try:
        from evo.core import metrics
        from evo.core.trajectory import PosePath3D
    except ImportError:
        print("evo is needed for this benchmark: pip install evo", file=sys.stderr)
        return 2

    gt = read_trajectory(Path(args.data) / "trajectories/kitti-odom-eval/gt_poses/00.txt").poses
    pred = perturbed_copy(gt)
    ref_path = PosePath3D(poses_se3=list(gt))
    est_path = PosePath3D(poses_se3=list(pred))

    def evo_ape(correct_scale: bool, relations=(metrics.PoseRelation.translation_part,)):
        est = copy.deepcopy(est_path)
        est.align(ref_path, correct_scale=correct_scale)
        out = []
        for relation in relations:
            metric = metrics.APE(relation)
            metric.process_data((ref_path, est))
            out.append(metric.get_all_statistics())
        return out

    def evo_rpe(relation, delta=1, unit=metrics.Unit.frames, all_pairs=False):
        metric = metrics.RPE(relation, delta=delta, delta_unit=unit, all_pairs=all_pairs)
        metric.process_data((ref_path, est_path))
        return metric.get_all_statistics()

    trans, angle = metrics.PoseRelation.translation_part, metrics.PoseRelation.rotation_angle_deg
    meters = metrics.Unit.meters
    cases = [
        ("ATE SE(3)", lambda: ate(gt, pred, "se3"), lambda: evo_ape(False)),
        ("ATE Sim(3)", lambda: ate(gt, pred, "sim3"), lambda: evo_ape(True)),
        ("ATE SE(3) (t + r)", lambda: ate(gt, pred, "se3").rotation, lambda: evo_ape(False, (trans, angle))),
        ("RPE 1 frame (t)", lambda: rpe(gt, pred), lambda: evo_rpe(trans)),
        ("RPE 1 frame (t + r)", lambda: rpe(gt, pred).rotation, lambda: (evo_rpe(trans), evo_rpe(angle))),
        (
            "RPE 100 m all pairs (t)",
            lambda: rpe(gt, pred, 100, "m", all_pairs=True),
            lambda: evo_rpe(trans, 100, meters, True),
        ),  # fmt: skip
    ]
    print(f"KITTI 00: {len(gt)} poses, perturbed copy; median of {args.repeats} runs")
    print(f"{'case':<26}{'movo (ms)':>12}{'evo (ms)':>12}{'evo / movo':>12}")
    for name, movo_fn, evo_fn in cases:
        t_movo, t_evo = median_times([movo_fn, evo_fn], args.repeats)
        print(f"{name:<26}{t_movo * 1e3:>12.2f}{t_evo * 1e3:>12.1f}{t_evo / t_movo:>11.1f}x")
    t_kitti, t_rmse = median_times(
        [lambda: kitti_errors(gt, pred), lambda: kitti_rmse(gt, pred)], args.repeats
    )
    segments = kitti_errors(gt, pred).num_segments
    print(f"{'kitti_errors':<26}{t_kitti * 1e3:>12.2f}{'':>24}   ({segments} segments, no evo equivalent)")
    print(f"{'kitti_rmse':<26}{t_rmse * 1e3:>12.2f}{'':>24}   (segments from every frame)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
