"""``movo odometry``: visual odometry of every sequence of a dataset, resumable, with metrics where there
is ground truth.

Example::

    movo odometry --dataset tum --root rgbd_dataset_freiburg1_desk --method least_squares \\
        --image-size 240 320 --out runs/desk

Writes, in ``--out``: ``<sequence>.txt`` (KITTI 12 columns from the identity, or TUM with the frames' own
timestamps where the frames have times), ``<sequence>.png`` (top view, with the ground truth when there
is one), ``protocol.json`` (method, sizes, flow and depth sources, checkpoint, and per sequence what the
result depends on in the input: frame count, intrinsics, digests of the calibration, frame names and
times, frames the reader left out; a rerun with another protocol is refused), ``speed.json``, and where
ground truth exists ``ground_truth/<sequence>.txt`` and ``metrics.json`` (the numbers of the ``movo eval``
command it records). A killed run continues where it stopped: finished sequences are skipped and an
unfinished one restarts from its last partial state (``.partial/<sequence>.npy``, saved atomically every
``--save-every`` pairs).

The program is parse (:func:`_parser`) -> build the source and the method (:func:`build`) -> the
relative poses of each sequence (:func:`movo.vo.pipeline.relative_poses`, whose ``on_batch`` saves the
partial state) -> write the trajectory, the figure and the metrics (:func:`_write_sequence`,
:func:`_write_metrics`).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
import time
import warnings
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

import movo.data as data
from movo import __version__
from movo._atomic import atomic_path, write_text_atomic
from movo._digest import sha256_file
from movo._json import json_safe
from movo.vo import outputs
from movo.vo.outputs import OdometryError

__all__ = ["main"]

DATASETS = ("kitti", "tum", "discoman", "folder")
#: ``--depth``: names of :data:`movo.data.DEPTHS` (the dataset's depth files, or SGBM on its stereo pair).
DEPTHS = ("files", "stereo")
#: called with (sequence, poses so far) after each saved partial state.
OnSave = Callable[[str, np.ndarray], None]


class _Names:
    """The names of a constant of another module, imported when argparse first needs them (to check a
    value or to print ``--help``), so that parsing stays light until then."""

    def __init__(self, module: str, name: str) -> None:
        self.module, self.name = module, name

    def _names(self) -> list[str]:
        import importlib

        return list(getattr(importlib.import_module(self.module), self.name))

    def __contains__(self, value: object) -> bool:
        return value in self._names()

    def __iter__(self) -> Iterator[str]:
        return iter(self._names())


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="movo odometry",
        description="Visual odometry of every sequence of a dataset (the ground truth, where there is "
        "one, is only used for metrics.json). See docs/odometry.md.",
    )
    add = parser.add_argument
    add("--dataset", required=True, choices=DATASETS, help="reader of --root")
    add("--root", required=True, type=Path, help="dataset folder")
    add("--sequences", nargs="+", help="sequences to run (default: all)")
    add(
        "--camera",
        help="KITTI camera 0-3 (default 0, left grey); TUM intrinsics freiburg1|freiburg2|freiburg3|ros "
        "(default: from the recording's folder name)",
    )
    add(
        "--intrinsics",
        nargs=4,
        type=float,
        metavar=("FX", "FY", "CX", "CY"),
        help="the camera matrix (pixels, native size): needed for DISCOMAN; for TUM instead of --camera, "
        "for a folder instead of calib.txt's first line",
    )
    add(
        "--method",
        choices=_Names("movo.vo.pipeline", "METHODS"),
        help="direct (default: the flow solve refined by direct RGB-D alignment against keyframes), "
        "the robust solver alone, a trained network, or the network's pose as start "
        "and prior of the solver",
    )
    add("--checkpoint", help="a shipped model's name (movo.models) or a Lightning checkpoint file")
    add("--prior", type=Path, help="hybrid: prior JSON (python -m movo.vo.calibrate; default: calibrated)")
    add("--flow", choices=_Names("movo.data", "FLOW_ESTIMATORS"), default="dis", help="(default dis)")
    add(
        "--depth",
        choices=DEPTHS,
        help="depth: the dataset's depth files or SGBM stereo (default: kitti stereo, tum/discoman "
        "files, a folder its depth/ files, else stereo)",
    )
    add(
        "--image-size",
        nargs=2,
        type=int,
        metavar=("H", "W"),
        help="solver input size (default native); a checkpoint runs at its own input size",
    )
    add("--batch-size", type=int, default=8, help="pairs per method call")
    add(
        "--align",
        choices=("none", "origin", "se3", "sim3"),
        default="se3",
        help="alignment of metrics.json (default se3: the estimate is metric)",
    )
    add("--save-every", type=int, default=64, help="pairs between partial states")
    add("--out", required=True, type=Path, help="output folder")
    add("--no-progress", action="store_true", help="no progress bar")
    add("--rerun", type=Path, metavar="FILE.rrd", help="also record the run for the Rerun viewer")
    add("--rerun-every", type=int, default=1, metavar="N", help="--rerun: images of every N-th pair")
    return parser


# -- build: the source and the method ----------------------------------------------------------------
@dataclass
class Run:
    """What one ``movo odometry`` run works with, built from the parsed options."""

    args: argparse.Namespace
    method: Any
    flow: Any
    dataset: Any
    depth: str | None
    image_size: tuple[int, int] | None
    protocol: dict[str, Any] = field(default_factory=dict)
    recording: Any = None  # a RerunRecording with --rerun


def _check_options(args: argparse.Namespace) -> None:
    for option in ("batch_size", "save_every"):
        if getattr(args, option) < 1:
            raise OdometryError(f"--{option.replace('_', '-')} must be positive, got {getattr(args, option)}")
    if args.image_size is not None and min(args.image_size) < 1:
        raise OdometryError(f"--image-size must be positive, got {args.image_size}")
    if args.intrinsics is not None and not (
        min(args.intrinsics[:2]) > 0 and np.isfinite(args.intrinsics).all()
    ):
        raise OdometryError(
            f"--intrinsics FX FY CX CY: finite numbers, FX and FY positive, got {args.intrinsics}"
        )


def _build_method(args: argparse.Namespace, stereo: bool = False) -> Any:
    from movo.vo.pipeline import build_method  # imports torch: deferred to keep `--help` light

    prior = None if args.prior is None else str(args.prior)
    options = {"stereo": stereo} if args.method == "direct" else {}
    try:
        return build_method(args.method, checkpoint=args.checkpoint, prior=prior, **options)
    except (FileNotFoundError, ValueError) as error:
        raise OdometryError(str(error)) from None


def _image_size(args: argparse.Namespace, method: Any) -> tuple[int, int] | None:
    image_size = None if args.image_size is None else tuple(args.image_size)
    own = method.image_size  # a network runs at its own input size; a solver at any
    if own is None:
        return image_size
    if image_size is not None and image_size != tuple(own):
        raise OdometryError(
            f"--image-size {image_size[0]} {image_size[1]}: a checkpoint runs at its own input size "
            f"{own[0]} {own[1]}; drop --image-size"
        )
    return tuple(own)


def _depth_mode(args: argparse.Namespace, needs_depth: bool) -> str | None:
    """The depth of :data:`movo.data.DEPTHS` to read: ``--depth``, else the dataset's default; ``None``
    for a method that reads no depth."""
    from movo.data.factory import SOURCE_DEPTHS  # torch: see _build_method

    if args.depth is not None and args.depth not in SOURCE_DEPTHS[args.dataset]:
        raise OdometryError(f"--depth {args.depth}: the {args.dataset} dataset has no stereo pair; use files")
    if not needs_depth and args.depth is None:
        return None  # a flow-only network: do not compute depth nobody reads
    return args.depth or {"kitti": "stereo", "folder": "auto"}.get(args.dataset, "files")


def _intrinsics(args: argparse.Namespace) -> list[list[float]] | None:
    if args.intrinsics is None:
        return None
    fx, fy, cx, cy = args.intrinsics
    return [[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]]


def _reader(args: argparse.Namespace, image_size: tuple[int, int] | None, depth: str | None) -> Any:
    """The reader of ``--dataset``, by :func:`movo.data.factory.sequence_source` (its exceptions pass
    through)."""
    from movo.data.factory import sequence_source  # torch: see _build_method

    K = _intrinsics(args)
    options: dict[str, Any] = {"root": args.root, "sequences": args.sequences, "image_size": image_size}
    if args.dataset == "kitti":
        options["camera"] = _kitti_camera(args.camera)
    elif args.dataset == "discoman" and K is None:
        raise OdometryError("--dataset discoman needs --intrinsics FX FY CX CY (not in its files)")
    else:
        options["camera_matrix"] = K
        if args.dataset == "tum":
            options["camera"] = args.camera
    return sequence_source(args.dataset, options, depth=depth)


def _build_dataset(args: argparse.Namespace, image_size: tuple[int, int] | None, depth: str | None) -> Any:
    if not args.root.exists():
        raise OdometryError(f"--root {args.root}: no such folder")
    if args.camera is not None and args.dataset not in ("kitti", "tum"):
        raise OdometryError(f"--camera is for KITTI and TUM; --dataset {args.dataset} has its own camera")
    if args.intrinsics is not None and args.dataset == "kitti":
        raise OdometryError("--intrinsics: KITTI's calib.txt holds the camera matrix; choose --camera 0-3")
    try:
        return _reader(args, image_size, depth)
    except data.UnknownCameraError as error:
        raise OdometryError(
            f"--root {args.root}: {error.folder} does not name its camera (freiburg1|2|3): give --camera "
            "freiburg1|freiburg2|freiburg3|ros, or --intrinsics FX FY CX CY"
        ) from None
    except (FileNotFoundError, ValueError, KeyError) as error:
        raise OdometryError(f"--dataset {args.dataset} --root {args.root}: {error}") from None


def _kitti_camera(camera: str | None) -> int:
    if camera is None:
        return 0
    if camera not in ("0", "1", "2", "3"):
        raise OdometryError(f"--camera {camera}: a KITTI camera is 0, 1 (grey) or 2, 3 (colour)")
    return int(camera)


def _check_sizes(dataset: Any, flow: Any) -> None:
    """Refuse sizes the flow estimator cannot work at, before any pair is computed."""
    smallest = flow.min_size
    for sequence in dataset.sequences:
        height, width = dataset.output_size(sequence)
        if min(height, width) < smallest:
            raise OdometryError(
                f"sequence {sequence}: {height}x{width} pixels is too small for flow {flow.name!r}, which "
                f"needs at least {smallest} pixels on each side; give a larger --image-size"
            )


def _protocol(run: Run) -> dict[str, Any]:
    """What the result depends on: the options, the method's settings and each sequence's inputs."""
    from movo.vo.direct import DirectMethod  # torch: see _build_method
    from movo.vo.methods import LeastSquaresMethod

    args, method, flow = run.args, run.method, run.flow
    protocol = {
        "movo": __version__,
        "dataset": args.dataset,
        "root": str(args.root.resolve()),
        "camera": _kitti_camera(args.camera) if args.dataset == "kitti" else None,
        "intrinsics": args.intrinsics,
        "method": args.method,
        "method_settings": method.config(),
        "checkpoint": None if args.checkpoint is None else str(args.checkpoint.resolve()),
        "checkpoint_sha256": None if args.checkpoint is None else sha256_file(args.checkpoint),
        "prior": None if args.prior is None else str(args.prior.resolve()),
        "prior_sha256": None if args.prior is None else sha256_file(args.prior),
        "flow": flow.config(),
        "depth": run.depth,
        "image_size": None if run.image_size is None else list(run.image_size),
        # a network's float rounding depends on its batch; the solver computes each pair on its own
        "batch_size": None if isinstance(method, LeastSquaresMethod | DirectMethod) else args.batch_size,
        "sequences": {str(s): run.dataset.fingerprint(s) for s in run.dataset.sequences},
        "ground_truth": "withheld from the method; used only for metrics.json",
    }
    return json.loads(json.dumps(json_safe(protocol)))


#: where ``movo odometry`` keeps the prior it calibrates for a hybrid without ``--prior`` (in ``--out``).
CALIBRATED_PRIOR = "prior.json"


def _resolve_model(args: argparse.Namespace) -> None:
    """``--checkpoint NAME|FILE`` of a method with a network -> its file; a shipped model's hybrid without
    ``--prior`` takes the shipped prior (recorded in protocol.json as a ``--prior`` is)."""
    from movo.models import resolve_model

    if args.method not in ("checkpoint", "hybrid") or args.checkpoint is None:
        return  # build_method names what is missing, or a checkpoint a method does not use
    try:
        args.checkpoint, shipped_prior = resolve_model(args.checkpoint)
    except FileNotFoundError as error:
        raise OdometryError(f"--checkpoint: {error}") from None
    if args.method == "hybrid" and args.prior is None:
        args.prior = shipped_prior


def _needs_calibration(args: argparse.Namespace) -> bool:
    """A hybrid with a checkpoint file of the user's and no prior (after :func:`_resolve_model`)."""
    return args.method == "hybrid" and args.prior is None and args.checkpoint is not None


def _calibrated_prior(args: argparse.Namespace, dataset: Any) -> Path:
    """The prior of the hybrid for a user's checkpoint, calibrated on synthetic validation sequences
    (:func:`movo.vo.calibrate.calibrate_checkpoint`) of the footage's kind (stereo depth: outdoor;
    DISCOMAN: indoor; else hand-held) at the solver's size, once: kept in ``--out`` and reused while it
    is the same checkpoint's at the same size."""
    from movo.vo.calibrate import calibrate_checkpoint
    from movo.vo.hybrid import PriorCalibration
    from movo.vo.pipeline import uses_stereo_depth

    sequence = dataset.sequences[0]
    size = [int(s) for s in (args.image_size or dataset.output_size(sequence))]
    path = args.out / CALIBRATED_PRIOR
    if path.is_file():
        kept = PriorCalibration.load(path)
        if (
            kept.source.get("checkpoint_sha256") == sha256_file(args.checkpoint)
            and kept.source.get("image_size") == size
        ):
            return path
    stereo = uses_stereo_depth(dataset, sequence)
    scene = "outdoor" if stereo else "indoor" if args.dataset == "discoman" else "handheld"
    print(
        f"movo odometry: no --prior: calibrating the hybrid's prior for {args.checkpoint} on synthetic "
        f"{scene} sequences at {size[0]}x{size[1]} (python -m movo.vo.calibrate), kept in {path}",
        file=sys.stderr,
    )
    try:
        calibration = calibrate_checkpoint(args.checkpoint, size, scene)
    except (FileNotFoundError, ValueError) as error:
        raise OdometryError(f"--checkpoint: {error}") from None
    args.out.mkdir(parents=True, exist_ok=True)
    calibration.save(path)
    return path


def build(args: argparse.Namespace) -> Run:
    """The method, the flow estimator and the dataset of the options, and the run's protocol."""
    from movo.vo.pipeline import uses_stereo_depth  # torch: see _build_method

    _check_options(args)
    if args.method is None:
        args.method = "direct"  # the recommended method (movo.vo.recommended_method)
    _resolve_model(args)
    dataset = None
    if _needs_calibration(args):  # hybrid, a user's checkpoint, no --prior: calibrate one (cached)
        # the hybrid reads depth and runs at --image-size (native without): the dataset it will read
        dataset = _build_dataset(args, args.image_size and tuple(args.image_size), _depth_mode(args, True))
        args.prior = _calibrated_prior(args, dataset)
    method = _build_method(args)
    image_size = _image_size(args, method)
    depth = _depth_mode(args, method.needs_depth)
    if dataset is None:
        dataset = _build_dataset(args, image_size, depth)
    if args.method == "direct" and all(uses_stereo_depth(dataset, s) for s in dataset.sequences):
        method = _build_method(args, stereo=True)  # driving: the stereo settings (docs/odometry.md)
    flow = data.build_flow_estimator(args.flow)
    _check_sizes(dataset, flow)
    if depth == "auto":
        depth = "auto: " + ", ".join(f"{s} {dataset.depth_mode(s)}" for s in dataset.sequences)
    run = Run(args, method, flow, dataset, depth, image_size)
    run.protocol = _protocol(run)
    return run


# -- the relative poses of a sequence ------------------------------------------------------------------
def _save_partial(out: Path, stem: str, poses: np.ndarray) -> None:
    with atomic_path(outputs.partial_path(out, stem)) as temporary:
        np.save(temporary, poses)


def _estimate(run: Run, sequence: str, stem: str, bar: Any, on_save: OnSave | None) -> Any:
    """The trajectory of a sequence from its relative poses, resumed from its partial state."""
    from movo.vo.pipeline import relative_poses, to_trajectory  # torch: see _build_method

    out, batch = run.args.out, run.args.batch_size
    save_every = -(-run.args.save_every // batch) * batch  # a multiple of the batch size
    done = outputs.load_partial(out, stem)
    bar.update(0 if done is None else len(done))

    def on_batch(poses: np.ndarray) -> None:
        if len(poses) % save_every == 0:
            _save_partial(out, stem, poses)
            if on_save is not None:
                on_save(sequence, poses)

    events = dict(getattr(run.method, "events", {}))
    on_pairs = None if run.recording is None else run.recording.sequence(sequence, run.dataset, done)
    start = time.perf_counter()
    try:
        T_rel = relative_poses(
            run.dataset,
            sequence,
            run.method,
            run.flow,
            done=done,
            batch_size=batch,
            progress=bar,
            on_batch=on_batch,
            on_pairs=on_pairs,
        )
    except (ValueError, OSError) as error:  # a pair that failed, an unreadable frame: a user error
        message = str(error)
        raise OdometryError(message if sequence in message else f"sequence {sequence}: {message}") from None
    seconds = time.perf_counter() - start
    computed = len(T_rel) - (0 if done is None else len(done))
    speed = {
        "pairs": computed,
        "seconds": seconds,
        "pairs_per_second": computed / seconds if seconds > 0 else None,
    }
    if events:  # what a method counted in this sequence (keyframes, fallbacks)
        speed["events"] = {k: v - events[k] for k, v in run.method.events.items()}
    return to_trajectory(T_rel, run.dataset.timestamps(sequence)), speed


# -- writing -----------------------------------------------------------------------------------------
def _write_sequence(run: Run, sequence: str, bar: Any, on_save: OnSave | None) -> tuple[str, Any]:
    """Estimate (or read back) a sequence's trajectory, write it, its speed and its figure; returns its
    file stem and its metrics (a SequenceResult, a note why there are none, or None without ground truth)."""
    from movo.metrics import read_trajectory

    out = run.args.out
    stem = outputs.stem(sequence) or run.args.root.resolve().name
    path = out / f"{stem}.txt"
    if path.is_file():
        estimate = read_trajectory(path)
        bar.update(run.dataset.num_frames(sequence) - 1)
        print(f"  {sequence}: finished already ({path}), skipped")
    else:
        estimate, speed = _estimate(run, sequence, stem, bar, on_save)
        outputs.write(path, estimate)
        outputs.remove_partial(out, stem)
        outputs.update_speed(out, stem, speed)
    if not run.dataset.has_ground_truth(sequence):
        outputs.plot_estimate(out / f"{stem}.png", estimate.positions, f"{sequence} ({run.args.method})")
        return stem, None
    return stem, _evaluate(run, sequence, stem, read_trajectory(path))


def _evaluate(run: Run, sequence: str, stem: str, estimate: Any) -> Any:
    """The metrics of a sequence against its ground truth (written to ground_truth/), or a note why they
    cannot be computed (too few poses with ground truth, a degenerate trajectory)."""
    from movo.metrics import read_trajectory
    from movo.metrics.evaluation import EvaluationSettings, evaluate_sequence
    from movo.metrics.plots import plot_top_view

    out, args = run.args.out, run.args
    gt_path = out / "ground_truth" / f"{stem}.txt"
    outputs.write(gt_path, outputs.ground_truth(run.dataset, sequence, estimate))
    try:
        result = evaluate_sequence(
            stem, read_trajectory(gt_path), estimate, EvaluationSettings(align=args.align)
        )
    except ValueError as error:
        note = f"no metrics: {error}"
        print(f"  {sequence}: {note}", file=sys.stderr)
        outputs.plot_estimate(out / f"{stem}.png", estimate.positions, f"{sequence} ({args.method})")
        return note
    plot_top_view(
        out / f"{stem}.png",
        result.gt_positions,
        result.aligned_positions,
        plane="xz" if estimate.frames is not None else "xy",
        title=f"{sequence} ({args.method}, alignment {args.align})",
    )
    return result


def _write_metrics(run: Run, results: dict[str, Any]) -> None:
    """metrics.json: the numbers of the recorded ``movo eval`` command, a note for each sequence without
    them, and the frames each sequence left out."""
    from movo.metrics.evaluation import EvaluationSettings, pool_results

    out, align = run.args.out, run.args.align
    evaluated = {name: r for name, r in results.items() if r is not None and not isinstance(r, str)}
    if not any(r is not None for r in results.values()):
        return
    command = f"movo eval --gt {out / 'ground_truth'} --pred {out} --align {align}"
    if len(evaluated) < len(results):  # the others have no ground truth file: name those that have one
        command += " --sequences " + " ".join(evaluated)
    document: dict[str, Any] = {
        "protocol": EvaluationSettings(align=align).describe(),
        "command": command if evaluated else None,
        "sequences": {name: r.as_dict() for name, r in evaluated.items()},
        "skipped": {name: r for name, r in results.items() if isinstance(r, str)},
        "frames": outputs.frame_notes(run.dataset, run.protocol["sequences"]),
    }
    if len(evaluated) > 1:
        pooled = pool_results(list(evaluated.values()))
        document["pooled"] = {k: v for k, v in pooled.items() if k != "kitti"}
    write_text_atomic(out / "metrics.json", json.dumps(json_safe(document), indent=2) + "\n")
    if evaluated:
        print(f"\n  metrics ({align} alignment): the numbers of {command}")
    for name, r in evaluated.items():
        numbers = r.headline()
        print(
            f"  {name}: ATE {numbers['ate']:.4g} m, RPE_t {numbers['rpe_t']:.4g} m, "
            f"RPE_r {numbers['rpe_r']:.4g} deg"
        )


def _run(args: argparse.Namespace, on_save: OnSave | None) -> int:
    from tqdm import tqdm

    run = build(args)
    if args.rerun is not None:  # imports rerun: only when asked for
        from movo.vo.rerun_log import RerunRecording

        try:
            run.recording = RerunRecording(args.rerun, every=args.rerun_every)
        except (ImportError, ValueError) as error:
            raise OdometryError(f"--rerun: {error}") from None
    outputs.prepare_out(args.out, run.protocol)
    print("movo odometry")
    for key, value in run.protocol.items():
        print(f"  {key}: {value}")
    sequences = list(run.dataset.sequences)
    total = sum(run.dataset.num_frames(s) - 1 for s in sequences)
    results: dict[str, Any] = {}
    with tqdm(
        total=total, desc="movo odometry", unit="pair", file=sys.stderr, disable=args.no_progress
    ) as bar:
        try:
            for sequence in sequences:
                bar.set_postfix_str(sequence)
                stem, results[stem] = _write_sequence(run, sequence, bar, on_save)
        finally:
            if run.recording is not None:
                run.recording.close()
    _write_metrics(run, results)
    outputs.print_speed(args.out)
    print(f"wrote {args.out}")
    return 0


@contextlib.contextmanager
def _warnings_as_messages() -> Iterator[None]:
    """Warnings (a reader leaving frames out, a prior for another size) printed as the program's own
    messages, without Python's file and line."""

    def show(message, category, filename, lineno, file=None, line=None) -> None:
        print(f"movo odometry: warning: {message}", file=sys.stderr)

    with warnings.catch_warnings():
        warnings.simplefilter("default")
        warnings.showwarning = show
        yield


def main(argv: Sequence[str] | None = None, *, on_save: OnSave | None = None) -> int:
    """Run ``movo odometry``.

    Args:
        argv: the arguments after ``odometry`` (``None``: argparse's default, ``sys.argv[1:]``).
        on_save: called with (sequence, poses so far) after each saved partial state (e.g. to watch, or
            to stop, a run).

    Returns:
        0 on success, 2 on a user error or a file that cannot be read or written (message on stderr).
    """
    args = _parser().parse_args(argv)
    try:
        with _warnings_as_messages():
            return _run(args, on_save)
    except OdometryError as error:
        print(f"movo odometry: error: {error}", file=sys.stderr)
    except OSError as error:  # --out unwritable, a full disk, ...: the path and the reason
        where = error.filename if error.filename is not None else args.out
        print(f"movo odometry: error: {where}: {error.strerror or error}", file=sys.stderr)
    return 2
