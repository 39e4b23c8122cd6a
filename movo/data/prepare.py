"""``movo prepare``: precompute flow (and depth) of a dataset's frame pairs into a cache folder.

Example::

    movo prepare --dataset kitti --root /data/kitti --out cache/kitti_dis --flow dis \\
        --depth stereo --image-size 96 320 --sequences 00 01 02 08

Progress bar, resumable (pairs whose files exist are skipped; files are written atomically, so an
existing file is complete, and the temporary files of a killed run are removed), a ``metadata.json``
recording the dataset, its options, the estimator and depth source with their parameters, and an error
when an existing cache was made with other settings. Read the cache back with
:func:`movo.data.cache.open_cache`.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from tqdm import tqdm

__all__ = ["DATASETS", "main", "prepare"]

#: the names of movo.data.factory.DATASETS and of movo.data.flow_estimators.FLOW_ESTIMATORS, for
#: ``--help`` (those modules import torch and OpenCV).
DATASETS = ("kitti", "tum", "discoman", "folder", "synthetic")
FLOW_NAMES = ("dis", "farneback", "ilk", "tvl1")
_DEPTH_CHOICES = ("stereo", "files", "none")  # movo.data.factory.DEPTHS, "none" for None


def prepare(
    dataset_name: str,
    options: dict[str, Any],
    out: str | Path,
    flow: str | None = "dis",
    flow_params: dict[str, Any] | None = None,
    depth: str | None = None,
    limit: int | None = None,
    progress: bool = True,
) -> dict[str, int]:
    """Fill a cache folder; the function behind ``movo prepare`` (see the module docstring).

    Returns:
        ``{"pairs": n, "computed": k, "skipped": n - k}``.

    Raises:
        ValueError: an existing ``metadata.json`` records other settings (the message lists them).
    """
    # Imported here, not at the top, so that ``movo prepare --help`` answers without importing torch.
    from movo.data.cache import CACHE_FORMAT, CacheLayout
    from movo.data.factory import sequence_source
    from movo.data.flow_estimators import build_flow_estimator
    from movo.data.io import read_json, write_json

    if flow is None and depth is None:
        raise ValueError("nothing to prepare: give --flow and/or --depth")
    estimator = None if flow is None else build_flow_estimator(flow, **(flow_params or {}))
    dataset = sequence_source(dataset_name, options, depth=depth)
    layout = CacheLayout(out)
    removed = layout.remove_temporary_files()
    if removed:
        print(
            f"movo prepare: removed {len(removed)} unfinished temporary file(s) of an interrupted run "
            f"from {layout.root}",
            file=sys.stderr,
        )
    depth_config: dict[str, Any] | None = None
    if depth is not None:
        depth_config = {"source": depth}
        if depth == "stereo":
            size = dataset.output_size(dataset.sequences[0])
            depth_config.update(dataset.stereo_matcher(size).config())
    settings = {
        "format": CACHE_FORMAT,
        "dataset": dataset_name,
        "dataset_options": options,
        "flow": None if estimator is None else estimator.config(),
        "depth": depth_config,
    }
    settings = json.loads(json.dumps(settings))  # tuples -> lists, as they read back
    if layout.metadata.is_file():
        existing = read_json(layout.metadata)
        if existing != settings:
            keys = sorted(k for k in set(existing) | set(settings) if existing.get(k) != settings.get(k))
            details = "; ".join(
                f"{k}: cache has {existing.get(k)!r}, asked {settings.get(k)!r}" for k in keys
            )
            raise ValueError(
                f"{layout.root} holds a cache made with other settings ({details}). "
                "Use another --out folder, or delete that one."
            )
    else:
        write_json(layout.metadata, settings)
    pairs = list(enumerate(dataset.pairs))
    if limit is not None:
        pairs = pairs[:limit]
    computed = 0
    for index, (sequence, frame, frame_next) in tqdm(
        pairs, desc="movo prepare", unit="pair", disable=not progress
    ):
        todo_flow = estimator is not None and not layout.flow(sequence, frame, frame_next).is_file()
        todo_depth = depth is not None and not (
            layout.depth(sequence, frame).is_file() and layout.depth(sequence, frame_next).is_file()
        )
        if not (todo_flow or todo_depth):
            continue
        sample = dataset[index]
        if todo_depth:
            if "depth" not in sample:
                raise ValueError(f"--depth {depth}: the dataset gave no depth for ({sequence!r}, {frame})")
            for key, f in (("depth", frame), ("depth_next", frame_next)):
                if not layout.depth(sequence, f).is_file():
                    layout.write_depth(sequence, f, sample[key])
        if todo_flow:
            layout.write_flow(sequence, frame, frame_next, estimator(sample["image"], sample["image_next"]))
        computed += 1
    return {"pairs": len(pairs), "computed": computed, "skipped": len(pairs) - computed}


def _parse_value(text: str) -> Any:
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="movo prepare",
        description="Precompute flow and depth of a dataset's frame pairs into a cache folder "
        "(resumable; read back with movo.data.cache.open_cache).",
    )
    parser.add_argument("--dataset", required=True, choices=DATASETS)
    parser.add_argument("--root", help="dataset folder (not for synthetic)")
    parser.add_argument("--out", required=True, help="cache folder")
    parser.add_argument("--flow", default="dis", choices=[*FLOW_NAMES, "none"], help="flow estimator")
    parser.add_argument(
        "--flow-param", action="append", default=[], metavar="KEY=VALUE", help="estimator parameter (repeat)"
    )
    parser.add_argument(
        "--depth",
        choices=_DEPTH_CHOICES,
        help="depth to cache: stereo (SGBM of KITTI or a stereo folder), files (the dataset's depth files / "
        "exact synthetic), none; default stereo for kitti, none otherwise",
    )
    parser.add_argument("--image-size", type=int, nargs=2, metavar=("H", "W"))
    parser.add_argument("--stride", type=int, default=1)
    parser.add_argument("--step", type=int, default=1)
    parser.add_argument("--sequences", nargs="+", help="sequence names (kitti: or 'train' / 'val')")
    parser.add_argument("--camera", help="kitti: 0-3 (default 2); tum: freiburg1|freiburg2|freiburg3|ros")
    parser.add_argument("--camera-matrix", type=float, nargs=9, help="discoman: K, 9 numbers row-major")
    parser.add_argument("--frame-step", type=int, help="discoman: JSON entries per image (default 5)")
    parser.add_argument("--undistort", action="store_true", help="tum: undistort the colour images")
    parser.add_argument("--scene", choices=("indoor", "outdoor"), help="synthetic scene (default outdoor)")
    parser.add_argument("--num-sequences", type=int, help="synthetic")
    parser.add_argument("--sequence-length", type=int, help="synthetic")
    parser.add_argument("--seed", type=int, help="synthetic")
    parser.add_argument("--limit", type=int, help="process only the first N pairs")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    return parser


def _options(args: argparse.Namespace, parser: argparse.ArgumentParser) -> dict[str, Any]:
    options: dict[str, Any] = {"stride": args.stride, "step": args.step}
    if args.image_size is not None:
        options["image_size"] = list(args.image_size)
    if args.dataset != "synthetic":
        if not args.root:
            parser.error(f"--root is required for --dataset {args.dataset}")
        root = Path(args.root).expanduser()
        if not root.is_dir():
            parser.error(f"--root {args.root!r} is not a folder")
        options["root"] = str(root.resolve())
    if args.sequences is not None:
        one_split = (
            args.dataset == "kitti" and len(args.sequences) == 1 and args.sequences[0] in ("train", "val")
        )
        options["sequences"] = args.sequences[0] if one_split else list(args.sequences)
    if args.dataset == "kitti":
        if args.camera is not None:
            if args.camera not in ("0", "1", "2", "3"):
                parser.error(f"--camera for kitti must be 0, 1, 2 or 3, got {args.camera!r}")
            options["camera"] = int(args.camera)
    elif args.dataset == "tum":
        if args.camera is not None:
            options["camera"] = args.camera
        if args.undistort:
            options["undistort"] = True
    elif args.dataset == "discoman":
        if args.camera_matrix is None:
            parser.error("--camera-matrix (9 numbers) is required for discoman: the files have no intrinsics")
        values = args.camera_matrix
        options["camera_matrix"] = [values[0:3], values[3:6], values[6:9]]
        if args.frame_step is not None:
            options["frame_step"] = args.frame_step
    elif args.dataset == "synthetic":
        for key in ("scene", "num_sequences", "sequence_length", "seed"):
            if getattr(args, key) is not None:
                options[key] = getattr(args, key)
    return options


def main(argv: Sequence[str] | None = None) -> dict[str, int]:
    """Entry point of ``movo prepare`` (routed by :mod:`movo.cli`)."""
    parser = _parser()
    args = parser.parse_args(list(sys.argv[1:] if argv is None else argv))
    options = _options(args, parser)
    depth = args.depth or ("stereo" if args.dataset == "kitti" else "none")
    flow_params = {}
    for item in args.flow_param:
        if "=" not in item:
            parser.error(f"--flow-param expects KEY=VALUE, got {item!r}")
        key, value = item.split("=", 1)
        flow_params[key] = _parse_value(value)
    try:
        result = prepare(
            args.dataset,
            options,
            args.out,
            flow=None if args.flow == "none" else args.flow,
            flow_params=flow_params,
            depth=None if depth == "none" else depth,
            limit=args.limit,
            progress=not args.quiet,
        )
    except (ValueError, OSError, ImportError, TypeError) as error:  # OSError: unreadable or bad files
        print(f"movo prepare: error: {error}", file=sys.stderr)
        raise SystemExit(2) from error
    print(
        f"movo prepare: {result['pairs']} pairs, {result['computed']} computed, "
        f"{result['skipped']} already in {args.out}"
    )
    return result
