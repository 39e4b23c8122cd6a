"""``movo odometry``: visual odometry of every sequence of a dataset, resumable, with metrics where there
is ground truth.

Example::

    movo odometry --dataset tum --root rgbd_dataset_freiburg1_desk --method least_squares \\
        --image-size 240 320 --out runs/desk

Writes, in ``--out``: ``<sequence>.txt`` (KITTI 12 columns from the identity, or TUM with the frames' own
timestamps where the frames have times), ``<sequence>.png`` (top view, with the ground truth when there
is one), ``protocol.json`` (method, sizes, flow and depth sources, checkpoint; a rerun with another
protocol is refused), ``speed.json``, and where ground truth exists ``ground_truth/<sequence>.txt`` and
``metrics.json`` (the numbers ``movo eval --gt OUT/ground_truth --pred OUT`` prints). A killed run
continues where it stopped: finished sequences are skipped and an unfinished one restarts from its last
partial state (``.partial/<sequence>.npy``, saved atomically every ``--save-every`` pairs).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

import movo.data as data
from movo import __version__
from movo._atomic import atomic_path, write_text_atomic
from movo._json import json_safe
from movo.metrics import read_trajectory
from movo.metrics.evaluation import EvaluationSettings, evaluate_sequence, pool_results
from movo.metrics.plots import plot_top_view
from movo.vo import outputs
from movo.vo.outputs import OdometryError

__all__ = ["main"]

DATASETS = ("kitti", "tum", "discoman", "folder")
FLOWS = ("dis", "tvl1", "ilk", "farneback")
DEPTHS = ("sensor", "stereo", "files")
#: called with (sequence, poses so far) after every saved partial state; tests use it to interrupt a run.
after_save: Callable[[str, Any], None] | None = None


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="movo odometry",
        description="Visual odometry of every sequence of a dataset (the ground truth, where there is "
        "one, is only used for metrics.json). See docs/odometry.md.",
    )
    parser.add_argument("--dataset", required=True, choices=DATASETS, help="reader of --root")
    parser.add_argument("--root", required=True, type=Path, help="dataset folder")
    parser.add_argument("--sequences", nargs="+", help="sequences to run (default: all)")
    parser.add_argument(
        "--camera",
        help="KITTI camera 0-3 (default 0, left grey); TUM intrinsics freiburg1|freiburg2|freiburg3|ros "
        "(default: from the recording's folder name)",
    )
    parser.add_argument(
        "--intrinsics", nargs=4, type=float, metavar=("FX", "FY", "CX", "CY"), help="DISCOMAN's K (pixels)"
    )
    parser.add_argument(
        "--method",
        required=True,
        choices=("least_squares", "checkpoint", "hybrid"),
        help="robust solver, trained network, or the network's pose as start and prior of the solver",
    )
    parser.add_argument("--checkpoint", type=Path, help="Lightning checkpoint of a VisualOdometryTask")
    parser.add_argument(
        "--prior", type=Path, help="hybrid: prior calibration JSON (python -m movo.vo.calibrate)"
    )
    parser.add_argument("--flow", choices=FLOWS, default="dis", help="flow estimator (default dis)")
    parser.add_argument(
        "--depth",
        choices=DEPTHS,
        help="depth source (default: kitti stereo, tum/discoman sensor, folder files)",
    )
    parser.add_argument(
        "--image-size",
        nargs=2,
        type=int,
        metavar=("H", "W"),
        help="solver input size (default native); a checkpoint runs at its own input size",
    )
    parser.add_argument("--batch-size", type=int, default=8, help="pairs per method call")
    parser.add_argument(
        "--align",
        choices=("none", "origin", "se3", "sim3"),
        default="se3",
        help="alignment of metrics.json (default se3: the estimate is metric)",
    )
    parser.add_argument("--save-every", type=int, default=64, help="pairs between partial states")
    parser.add_argument("--out", required=True, type=Path, help="output folder")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument(
        "--rerun", type=Path, metavar="FILE.rrd", help="also record the run for the Rerun viewer"
    )
    parser.add_argument(
        "--rerun-every", type=int, default=1, metavar="N", help="--rerun: images of every N-th pair"
    )
    return parser


# -- the dataset --------------------------------------------------------------------------------------
def _depth_mode(args: argparse.Namespace, needs_depth: bool) -> str | None:
    default = {"kitti": "stereo", "tum": "sensor", "discoman": "sensor", "folder": None}[args.dataset]
    depth = args.depth or default
    allowed = {
        "kitti": ("stereo", "files"),
        "tum": ("sensor",),
        "discoman": ("sensor",),
        "folder": ("files", "stereo", None),
    }[args.dataset]
    if depth not in allowed:
        raise OdometryError(
            f"--depth {depth}: the {args.dataset} reader has no such depth source; choose "
            + " or ".join(str(a) for a in allowed if a)
        )
    if not needs_depth and args.depth is None:
        return None  # a flow-only network: do not compute depth nobody reads
    return depth


def _build_dataset(args: argparse.Namespace, image_size: tuple[int, int] | None, depth: str | None) -> Any:
    root = args.root
    if not root.exists():
        raise OdometryError(f"--root {root}: no such folder")
    if args.camera is not None and args.dataset not in ("kitti", "tum"):
        raise OdometryError(f"--camera is for KITTI and TUM; --dataset {args.dataset} has its own camera")
    try:
        if args.dataset == "kitti":
            return data.KittiOdometry(
                root,
                sequences=args.sequences,
                camera=_kitti_camera(args.camera),
                depth=depth,
                image_size=image_size,
            )
        if args.dataset == "tum":
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)  # frames listed without files
                return data.TumRgbd(
                    root,
                    sequences=args.sequences,
                    camera=args.camera,
                    depth="sensor" if depth else None,
                    image_size=image_size,
                )
        if args.dataset == "discoman":
            if args.intrinsics is None:
                raise OdometryError("--dataset discoman needs --intrinsics FX FY CX CY (not in its files)")
            fx, fy, cx, cy = args.intrinsics
            K = [[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]]
            return data.Discoman(
                root,
                camera_matrix=K,
                sequences=args.sequences,
                depth="sensor" if depth else None,
                image_size=image_size,
            )
        kwargs: dict[str, Any] = {"image_size": image_size}
        if args.sequences:
            kwargs["sequences"] = args.sequences
        if depth is not None:
            kwargs["depth"] = depth
        return data.FrameFolder(root, **kwargs)
    except (FileNotFoundError, ValueError, KeyError) as error:
        raise OdometryError(f"--dataset {args.dataset} --root {root}: {error}") from None


def _kitti_camera(camera: str | None) -> int:
    if camera is None:
        return 0
    if camera not in ("0", "1", "2", "3"):
        raise OdometryError(f"--camera {camera}: a KITTI camera is 0, 1 (grey) or 2, 3 (colour)")
    return int(camera)


def _has_ground_truth(dataset: Any, sequence: str) -> bool:
    has = getattr(dataset, "has_ground_truth", None)
    return bool(has(sequence)) if callable(has) else True


# -- protocol and partial state -----------------------------------------------------------------------
def _protocol(args, method, flow, depth, image_size) -> dict[str, Any]:
    protocol = {
        "movo": __version__,
        "dataset": args.dataset,
        "root": str(args.root.resolve()),
        "camera": _kitti_camera(args.camera) if args.dataset == "kitti" else args.camera,
        "intrinsics": args.intrinsics,
        "method": args.method,
        "method_settings": method.config(),
        "checkpoint": None if args.checkpoint is None else str(args.checkpoint.resolve()),
        "checkpoint_sha256": None if args.checkpoint is None else outputs.sha256(args.checkpoint),
        "prior": None if args.prior is None else str(args.prior.resolve()),
        "flow": flow.config() if hasattr(flow, "config") else str(flow),
        "depth": depth,
        "image_size": None if image_size is None else list(image_size),
        "ground_truth": "withheld from the method; used only for metrics.json",
    }
    return json.loads(json.dumps(protocol))


def _save_partial(out: Path, stem: str, sequence: str, poses: Any) -> None:
    with atomic_path(outputs.partial_path(out, stem)) as temporary:
        np.save(temporary, poses)
    if after_save is not None:
        after_save(sequence, poses)


# -- the run -----------------------------------------------------------------------------------------
def _method(args: argparse.Namespace) -> Any:
    from movo.vo.pipeline import build_method  # imports torch: deferred to keep `--help` light

    if args.method == "least_squares" and args.checkpoint is not None:
        raise OdometryError("--checkpoint: method least_squares uses no network (did you mean hybrid?)")
    if args.method != "least_squares" and args.checkpoint is None:
        raise OdometryError(f"--method {args.method} needs --checkpoint CKPT (a trained VisualOdometryTask)")
    if args.method == "hybrid" and args.prior is None:
        raise OdometryError(
            "--method hybrid needs --prior FILE: the prior calibrated on synthetic validation data by "
            "'python -m movo.vo.calibrate --checkpoint CKPT --out FILE' (see docs/odometry.md)"
        )
    if args.method != "hybrid" and args.prior is not None:
        raise OdometryError("--prior is for --method hybrid only")
    try:
        return build_method(args.method, checkpoint=args.checkpoint, prior=args.prior)
    except (FileNotFoundError, ValueError) as error:
        raise OdometryError(str(error)) from None


def _relative_poses(sequence: str, function: Callable[..., Any], *args: Any, **kwargs: Any) -> Any:
    """``function(*args, **kwargs)`` with data errors (a missing depth source, an unreadable frame) turned
    into user errors naming the sequence."""
    try:
        return function(*args, **kwargs)
    except (ValueError, OSError) as error:
        message = str(error)
        raise OdometryError(message if sequence in message else f"sequence {sequence}: {message}") from None


def _run(args: argparse.Namespace) -> int:
    if args.batch_size < 1:
        raise OdometryError(f"--batch-size must be positive, got {args.batch_size}")
    if args.save_every < 1:
        raise OdometryError(f"--save-every must be positive, got {args.save_every}")
    if args.image_size is not None and min(args.image_size) < 1:
        raise OdometryError(f"--image-size must be positive, got {args.image_size}")
    method = _method(args)
    image_size = None if args.image_size is None else tuple(args.image_size)
    if args.method == "checkpoint":
        if image_size is not None and image_size != method.image_size:
            raise OdometryError(
                f"--image-size {image_size[0]} {image_size[1]}: a checkpoint runs at its own input size "
                f"{method.image_size[0]} {method.image_size[1]}; drop --image-size"
            )
        image_size = method.image_size
    depth = _depth_mode(args, method.needs_depth)
    dataset = _build_dataset(args, image_size, depth)

    flow = data.build_flow_estimator(args.flow)
    if depth is None and args.dataset == "folder" and method.needs_depth:
        modes = {str(s): dataset.depth_mode(s) for s in dataset.sequences if hasattr(dataset, "depth_mode")}
        depth = f"auto: {modes}" if modes else "auto"
    protocol = _protocol(args, method, flow, depth, image_size)
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    outputs.check_protocol(out, protocol)
    print("movo odometry")
    for key, value in protocol.items():
        print(f"  {key}: {value}")

    from movo.vo.pipeline import _timestamps, relative_poses, to_trajectory  # torch: see _method

    save_every = -(-args.save_every // args.batch_size) * args.batch_size  # a multiple of the batch size
    sequences = list(dataset.sequences)
    total = sum(dataset.num_frames(s) - 1 for s in sequences)
    bar = tqdm(total=total, desc="movo odometry", unit="pair", file=sys.stderr, disable=args.no_progress)
    speed_path = out / "speed.json"
    speed = json.loads(speed_path.read_text()) if speed_path.is_file() else {}
    settings = EvaluationSettings(align=args.align)
    results = []
    recording = None
    if args.rerun is not None:  # imports rerun: only when asked for
        from movo.vo.rerun_log import RerunRecording

        try:
            recording = RerunRecording(args.rerun, every=args.rerun_every)
        except (ImportError, ValueError) as error:
            raise OdometryError(f"--rerun: {error}") from None
    try:
        for sequence in sequences:
            bar.set_postfix_str(sequence)
            stem = outputs.stem(sequence) or args.root.resolve().name
            path = out / f"{stem}.txt"
            if path.is_file():
                estimate = read_trajectory(path)
                bar.update(dataset.num_frames(sequence) - 1)
                print(f"  {sequence}: finished already ({path}), skipped")
            else:
                done = outputs.load_partial(out, stem)
                bar.update(0 if done is None else len(done))
                start = time.perf_counter()
                T_rel = _relative_poses(
                    sequence,
                    relative_poses,
                    dataset,
                    sequence,
                    method,
                    flow,
                    done=done,
                    batch_size=args.batch_size,
                    progress=bar,
                    on_batch=lambda poses, s=sequence, f=stem: (
                        _save_partial(out, f, s, poses) if len(poses) % save_every == 0 else None
                    ),
                    on_pairs=None if recording is None else recording.sequence(sequence, dataset, done),
                )
                seconds = time.perf_counter() - start
                computed = len(T_rel) - (0 if done is None else len(done))
                estimate = to_trajectory(T_rel, _timestamps(dataset, sequence))
                outputs.write(path, estimate)
                outputs.partial_path(out, stem).unlink(missing_ok=True)
                speed[stem] = {
                    "pairs": computed,
                    "seconds": seconds,
                    "pairs_per_second": computed / seconds if seconds > 0 else None,
                }
                write_text_atomic(speed_path, json.dumps(speed, indent=2) + "\n")
            if _has_ground_truth(dataset, sequence):
                gt = outputs.ground_truth(dataset, sequence, estimate)
                gt_path = out / "ground_truth" / f"{stem}.txt"
                outputs.write(gt_path, gt)
                gt, estimate = read_trajectory(gt_path), read_trajectory(path)
                result = evaluate_sequence(stem, gt, estimate, settings)
                results.append(result)
                plane = "xz" if gt.frames is not None else "xy"
                plot_top_view(
                    out / f"{stem}.png",
                    result.gt_positions,
                    result.aligned_positions,
                    plane=plane,
                    title=f"{sequence} ({args.method}, alignment {args.align})",
                )
            else:
                outputs.plot_estimate(out / f"{stem}.png", estimate.positions, f"{sequence} ({args.method})")
    finally:
        bar.close()
        if recording is not None:
            recording.close()
    if results:
        document: dict[str, Any] = {
            "protocol": settings.describe(),
            "command": f"movo eval --gt {out / 'ground_truth'} --pred {out} --align {args.align}",
            "sequences": {r.name: r.as_dict() for r in results},
        }
        if len(results) > 1:
            pooled = pool_results(results)
            document["pooled"] = {k: v for k, v in pooled.items() if k != "kitti"}
        write_text_atomic(out / "metrics.json", json.dumps(json_safe(document), indent=2) + "\n")
        print()
        print(f"  metrics ({settings.align} alignment): the numbers of {document['command']}")
        for r in results:
            numbers = r.headline()
            print(
                f"  {r.name}: ATE {numbers['ate']:.4g} m, RPE_t {numbers['rpe_t']:.4g} m, "
                f"RPE_r {numbers['rpe_r']:.4g} deg"
            )
    for sequence, entry in speed.items():
        if entry.get("pairs_per_second"):
            print(f"  {sequence}: {entry['pairs']} pairs at {entry['pairs_per_second']:.3g} pairs/s")
    print(f"wrote {out}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``movo odometry``.

    Args:
        argv: the arguments after ``odometry``; ``None`` reads ``sys.argv[2:]``.

    Returns:
        0 on success, 2 on a user error (message on stderr).
    """
    args = _parser().parse_args(list(sys.argv[2:] if argv is None else argv))
    try:
        return _run(args)
    except OdometryError as error:
        print(f"movo odometry: error: {error}", file=sys.stderr)
        return 2
