"""``movo eval``: KITTI t_rel / r_rel, the RMSE variant, ATE and RPE of trajectory files, with the protocol.

Examples::

    movo eval --gt dataset/poses --pred results/ --align sim3 --plot figures/ --json metrics.json
    movo eval --gt gt_poses --pred result/example_0 --protocol kitti-odom-eval --align sim3
    movo eval --gt groundtruth.txt --pred estimate.txt --format tum --align se3 --delta 1 --delta-unit m
    movo eval --gt groundtruth.txt --pred estimate.txt --delta 1 --delta-unit s   # TUM's drift, m/s, deg/s
    movo eval --gt groundtruth.txt --pred estimate.txt --align se3 --association evo   # as evo_ape -a
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from tqdm import tqdm

from movo._atomic import write_text_atomic
from movo._json import json_safe
from movo.metrics.association import ASSOCIATIONS
from movo.metrics.evaluation import (
    PROTOCOLS,
    EvaluationSettings,
    SequenceResult,
    evaluate_sequence,
    pool_results,
)
from movo.metrics.kitti import KITTI_LENGTHS
from movo.metrics.plots import plot_errors_by_length, plot_top_view
from movo.metrics.trajectory import (
    TrajectoryFileError,
    TrajectoryFileWarning,
    read_trajectory,
)

__all__ = ["main"]

_SUFFIXES = (".txt", ".tum")
_COLUMNS = (
    ("t_rel", "t_rel(%)"),
    ("r_rel", "r_rel(deg/100m)"),
    ("rmse_t", "RMSE_t(%)"),
    ("rmse_r", "RMSE_r(deg/100m)"),
    ("ate", "ATE(m)"),
    ("rpe_t", "RPE_t(m)"),
    ("rpe_r", "RPE_r(deg)"),
)


class EvalError(Exception):
    """A user error: printed as ``movo eval: error: ...`` with exit status 2."""


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="movo eval",
        description="Evaluate estimated trajectories against ground truth: KITTI devkit t_rel / r_rel, the "
        "RMSE variant, ATE and RPE, with the protocol printed above the results.",
    )
    parser.add_argument(
        "--gt", required=True, type=Path, help="ground-truth file, or folder of per-sequence files"
    )
    parser.add_argument(
        "--pred", required=True, type=Path, help="estimated file, or folder of per-sequence files"
    )
    parser.add_argument("--format", choices=("auto", "kitti", "tum"), default="auto", help="file format")
    parser.add_argument(
        "--align",
        choices=("none", "origin", "se3", "sim3", "scale", "scale_lsq"),
        default="none",
        help="alignment of the estimate (scale = Umeyama scale only; scale_lsq = kitti-odom-eval's "
        "least-squares scale, with --protocol kitti-odom-eval only)",
    )
    parser.add_argument(
        "--protocol",
        choices=PROTOCOLS,
        default="movo",
        help="movo: devkit t_rel/r_rel + evo ATE/RPE; kitti-odom-eval: that tool's whole eval_odom.py",
    )
    parser.add_argument(
        "--sequences", nargs="+", help="evaluate only these sequences (file names without suffix)"
    )
    parser.add_argument(
        "--lengths", nargs="+", type=float, default=list(KITTI_LENGTHS), help="segment lengths (m)"
    )
    parser.add_argument("--step", type=int, default=10, help="frames between KITTI segment starts")
    parser.add_argument("--delta", type=float, default=1, help="RPE pair distance")
    parser.add_argument(
        "--delta-unit",
        choices=("frames", "m", "s"),
        default="frames",
        help="unit of --delta; s (TUM files): TUM evaluate_rpe.py's pairs --delta seconds apart, from every "
        "pose (with --delta 1 the RPE is in m/s and deg/s)",
    )
    parser.add_argument("--all-pairs", action="store_true", help="RPE over every start frame")
    parser.add_argument(
        "--association",
        choices=ASSOCIATIONS,
        default="unique",
        help="TUM timestamp association: unique = TUM associate.py (closest pairs first, each pose once, "
        "|dt| < 0.02 s); evo = evo's associate_trajectories (nearest stamp for each pose of the shorter "
        "trajectory, |dt| <= 0.01 s, poses of the longer may repeat)",
    )
    parser.add_argument(
        "--max-difference",
        type=float,
        default=None,
        help="TUM timestamp association tolerance (s); default 0.02 (unique) or 0.01 (evo)",
    )
    parser.add_argument(
        "--orthonormalize",
        action="store_true",
        help="replace every rotation read by its nearest rotation matrix (the reference tools use the "
        "printed matrices: leave this off to reproduce their numbers)",
    )
    parser.add_argument(
        "--per-length", action="store_true", help="also print t_rel / r_rel for each segment length"
    )
    parser.add_argument("--plot", type=Path, metavar="DIR", help="write PNG figures to DIR")
    parser.add_argument("--json", type=Path, metavar="FILE", help="write all numbers to FILE")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    return parser


def _sequence_files(path: Path, option: str) -> dict[str, Path]:
    if path.is_file():
        return {path.stem: path}
    if not path.is_dir():
        raise EvalError(f"{option}: no such file or folder: {path}")
    folder = path
    files = sorted(
        p for p in folder.iterdir() if p.is_file() and p.suffix in _SUFFIXES and not p.name.startswith(".")
    )
    if not files and (path / "poses").is_dir():  # the KITTI odometry layout: <root>/poses/NN.txt
        folder = path / "poses"
        files = sorted(p for p in folder.iterdir() if p.is_file() and p.suffix in _SUFFIXES)
    if not files:
        raise EvalError(f"{option}: no trajectory files ({', '.join(_SUFFIXES)}) in {path}")
    return {p.stem: p for p in files}


def _pairs(
    gt: Path, pred: Path, sequences: list[str] | None
) -> tuple[list[tuple[str, Path, Path]], list[str]]:
    gt_files = _sequence_files(gt, "--gt")
    pred_files = _sequence_files(pred, "--pred")
    if gt.is_file() and pred.is_file():
        return [(pred.stem, gt, pred)], []
    if gt.is_file():
        if len(pred_files) != 1:
            raise EvalError(
                f"--gt is one file ({gt}) but --pred has {len(pred_files)} sequences: give a folder"
            )
        name, path = next(iter(pred_files.items()))
        return [(name, gt, path)], []
    if sequences:
        unknown = [s for s in sequences if s not in pred_files]
        if unknown:
            raise EvalError(f"--sequences: no estimate for {', '.join(unknown)} in {pred}")
        pred_files = {s: pred_files[s] for s in sequences}
    missing = [name for name in pred_files if name not in gt_files]
    if missing:
        raise EvalError(
            f"no ground truth for sequence(s) {', '.join(missing)}: expected "
            + ", ".join(str(gt / f"{name}{pred_files[name].suffix}") for name in missing)
        )
    unevaluated = [name for name in gt_files if name not in pred_files]
    return [(name, gt_files[name], path) for name, path in pred_files.items()], unevaluated


def _number(value: float) -> str:
    return "n/a" if value is None or (isinstance(value, float) and math.isnan(value)) else f"{value:.10g}"


def _table(results: list[SequenceResult], pooled: dict[str, Any] | None) -> list[str]:
    header = ["seq", "matched", "segments", *[title for _, title in _COLUMNS], "scale"]
    rows = []
    for r in results:
        numbers = r.headline()
        rows.append(
            [r.name, str(r.matching.num_matched), str(r.kitti.num_segments if r.kitti else 0)]
            + [_number(numbers[key]) for key, _ in _COLUMNS]
            + [_number(r.scale)]
        )
    if pooled is not None:
        rows.append(
            ["pooled", str(pooled["poses_matched"]), str(pooled["num_segments"])]
            + [_number(pooled["headline"][key]) for key, _ in _COLUMNS]
            + [""]
        )
    widths = [max(len(row[i]) for row in [header, *rows]) for i in range(len(header))]
    return ["  ".join(cell.rjust(width) for cell, width in zip(row, widths)) for row in [header, *rows]]


def _per_length_table(results: list[SequenceResult], pooled: dict[str, Any] | None) -> list[str]:
    """t_rel (%) / r_rel (deg/100 m) per segment length, one row per sequence."""
    named = [(r.name, r.kitti) for r in results if r.kitti is not None]
    if pooled is not None and pooled["kitti"] is not None:
        named.append(("pooled", pooled["kitti"]))
    if not named:
        return ["per-length errors: no KITTI segments"]
    lengths = named[0][1].lengths
    header = ["seq", *[f"{length:g}m t/r" for length in lengths]]
    rows = []
    for name, errors in named:
        per_length = errors.per_length()
        cells = [name]
        for length in lengths:
            t, r, _ = per_length.get(float(length), (float("nan"), float("nan"), 0))
            cells.append(f"{_number(t)}/{_number(r)}")
        rows.append(cells)
    widths = [max(len(row[i]) for row in [header, *rows]) for i in range(len(header))]
    return ["  ".join(cell.rjust(width) for cell, width in zip(row, widths)) for row in [header, *rows]]


def _run(args: argparse.Namespace) -> int:
    try:
        settings = EvaluationSettings(
            protocol=args.protocol,
            align=args.align,
            lengths=tuple(args.lengths),
            step=args.step,
            delta=args.delta,
            delta_unit=args.delta_unit,
            all_pairs=args.all_pairs,
            max_difference=args.max_difference,
            association=args.association,
        )
    except ValueError as error:
        raise EvalError(str(error)) from None
    pairs, unevaluated = _pairs(args.gt, args.pred, args.sequences)
    results: list[SequenceResult] = []
    notes: list[str] = []
    file_warnings: list[str] = []
    progress = tqdm(pairs, desc="movo eval", unit="seq", file=sys.stderr, leave=False,
                    disable=args.no_progress or len(pairs) < 2)  # fmt: skip
    for name, gt_path, pred_path in progress:
        progress.set_postfix_str(name)
        try:
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always", TrajectoryFileWarning)
                gt = read_trajectory(gt_path, args.format, orthonormalize=args.orthonormalize)
                pred = read_trajectory(pred_path, args.format, orthonormalize=args.orthonormalize)
            for warning in caught:
                if issubclass(warning.category, TrajectoryFileWarning):
                    print(f"movo eval: warning: {warning.message}", file=sys.stderr)
                    file_warnings.append(str(warning.message))
                else:
                    warnings.warn_explicit(
                        warning.message, warning.category, warning.filename, warning.lineno
                    )
            result = evaluate_sequence(name, gt, pred, settings)
        except (TrajectoryFileError, ValueError) as error:
            message = str(error)
            raise EvalError(
                message if message.startswith("sequence") else f"sequence {name}: {message}"
            ) from None
        results.append(result)
        notes.append(f"{name}: {result.matching.report()}")
    pooled = pool_results(results) if len(results) > 1 else None

    print("movo eval")
    print(f"  ground truth: {args.gt}")
    print(f"  estimate:     {args.pred}")
    for line in settings.describe():
        print(f"  {line}")
    if unevaluated:
        print(f"  ground truth without estimate (not evaluated): {', '.join(unevaluated)}")
    for note in notes:
        print(f"  {note}")
    print()
    for line in _table(results, pooled):
        print(line)
    if args.per_length:
        print()
        for line in _per_length_table(results, pooled):
            print(line)

    if args.json is not None:
        document = {
            "protocol": settings.describe(),
            "settings": {
                "protocol": settings.protocol,
                "align": settings.align,
                "lengths_m": list(settings.lengths),
                "step_frames": settings.step,
                "rpe_delta": settings.delta,
                "rpe_delta_unit": settings.delta_unit,
                "rpe_all_pairs": settings.all_pairs,
                "max_difference_s": settings.max_difference,
                "association": settings.association,
                "format": args.format,
                "orthonormalize": args.orthonormalize,
            },
            "ground_truth": str(args.gt),
            "estimate": str(args.pred),
            "sequences": {r.name: r.as_dict() for r in results},
            "file_warnings": file_warnings,
        }
        if pooled is not None:
            document["pooled"] = {k: v for k, v in pooled.items() if k != "kitti"}
        write_text_atomic(args.json, json.dumps(json_safe(document), indent=2) + "\n")
        print(f"\nwrote {args.json}")
    if args.plot is not None:
        written = []
        for r in results:
            plane = "xz" if r.kitti is not None else "xy"
            title = f"{r.name} (alignment: {settings.align})"
            path = args.plot / f"trajectory_{r.name}.png"
            written.append(plot_top_view(path, r.gt_positions, r.aligned_positions, plane=plane, title=title))
            if r.kitti is not None and r.kitti.num_segments:
                written.append(
                    plot_errors_by_length(args.plot / f"errors_{r.name}.png", r.kitti, title=r.name)
                )
        if pooled is not None and pooled["kitti"] is not None and pooled["kitti"].num_segments:
            written.append(
                plot_errors_by_length(args.plot / "errors_pooled.png", pooled["kitti"], title="pooled")
            )
        print(f"wrote {len(written)} figures to {args.plot}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``movo eval``.

    Args:
        argv: the arguments after ``eval``; ``None`` reads ``sys.argv[2:]``.

    Returns:
        0 on success, 2 on a user error (message on stderr). ``--help`` and bad options exit through
        ``SystemExit`` as argparse does.
    """
    args = _parser().parse_args(list(sys.argv[2:] if argv is None else argv))
    try:
        return _run(args)
    except EvalError as error:
        print(f"movo eval: error: {error}", file=sys.stderr)
        return 2
