"""``movo prepare``: precompute flow (and depth) of a dataset's frame pairs into a cache folder.

Example::

    movo prepare --dataset kitti --root /data/kitti --out cache/kitti_dis --flow dis \\
        --depth stereo --image-size 96 320 --sequences 00 01 02 08 --workers 8

Progress bar, resumable (pairs whose files exist are skipped; files are written atomically, so an
existing file is complete, and the temporary files of a killed run are removed), a ``metadata.json``
recording the dataset, its options, the estimator and depth source with their parameters, and an error
when an existing cache was made with other settings. Read the cache back with
:func:`movo.data.cache.open_cache`.

Scaling: ``--workers N`` computes pairs in N processes (each with one OpenCV and one torch thread);
``--shard K/N`` makes this run fill only its part of the cache, so that N machines or the N jobs of a job
array fill one cache folder together, each file written by exactly one of them; ``--merge`` then checks
that the cache is complete. Every file's bytes depend only on the pair it belongs to, so a cache is the
same whatever the workers and shards.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from tqdm import tqdm

__all__ = ["DATASETS", "main", "merge", "parse_shard", "prepare"]

#: the names of movo.data.factory.DATASETS and of movo.data.flow_estimators.FLOW_ESTIMATORS, for
#: ``--help`` (those modules import torch and OpenCV).
DATASETS = ("kitti", "tum", "discoman", "folder", "synthetic")
FLOW_NAMES = ("dis", "farneback", "ilk", "tvl1")
_DEPTH_CHOICES = ("stereo", "files", "none")  # movo.data.factory.DEPTHS, "none" for None


def _cache_files(
    pairs: Sequence[tuple[str, int, int]], with_flow: bool, with_depth: bool
) -> list[tuple[bool, tuple[int, ...]]]:
    """For each pair: whether it owns a flow file, and the frames whose depth file it owns.

    A pair owns its flow; the depth of a frame belongs to the first pair (in dataset order) that contains
    it. Every file of the cache thus has one owner, and ``--shard`` gives each run the pairs that own its
    files, so that no two runs write the same file.
    """
    seen: set[tuple[str, int]] = set()
    owned = []
    for sequence, frame, frame_next in pairs:
        frames: list[int] = []
        if with_depth:
            for f in (frame, frame_next):
                if (sequence, f) not in seen:
                    seen.add((sequence, f))
                    frames.append(f)
        owned.append((with_flow, tuple(frames)))
    return owned


def parse_shard(text: str) -> tuple[int, int]:
    """``"K/N"`` -> ``(K, N)``, the K-th of N parts (1 <= K <= N).

    Example:
        >>> parse_shard("2/8")
        (2, 8)
    """
    parts = text.split("/")
    if len(parts) != 2 or not all(p.strip().isdigit() for p in parts):
        raise ValueError(f"--shard expects K/N with whole numbers (e.g. 1/4), got {text!r}")
    k, n = int(parts[0]), int(parts[1])
    if not 1 <= k <= n:
        raise ValueError(f"--shard {text}: K must be between 1 and N")
    return k, n


class _Job:
    """What a process needs to compute pairs: the dataset, estimator and cache, built from plain
    settings so that worker processes build their own."""

    def __init__(self, dataset_name, options, out, flow, flow_params, depth) -> None:
        self.settings = (dataset_name, options, str(out), flow, dict(flow_params or {}), depth)
        from movo.data.cache import CacheLayout
        from movo.data.factory import sequence_source
        from movo.data.flow_estimators import build_flow_estimator

        self.estimator = None if flow is None else build_flow_estimator(flow, **(flow_params or {}))
        self.dataset = sequence_source(dataset_name, options, depth=depth)
        if getattr(self.dataset, "cache_frames", 0):
            # The synthetic renderer renders the frames a pair lacks as one batch, and a frame's last bits
            # depend on that batch (1 ulp of depth): with a cache of frames, a pair's files would depend on
            # which pairs this process computed before. Without one, every process renders pair i alike.
            self.dataset.cache_frames = 0
        self.layout = CacheLayout(out)
        self.depth = depth

    def todo(self, index: int, owns_flow: bool, frames: tuple[int, ...]) -> tuple[bool, tuple[int, ...]]:
        """The files of a pair that are not in the cache yet: (flow?, depth frames)."""
        sequence, frame, frame_next = self.dataset.pairs[index]
        flow = owns_flow and not self.layout.flow(sequence, frame, frame_next).is_file()
        return flow, tuple(f for f in frames if not self.layout.depth(sequence, f).is_file())

    def compute(self, index: int, flow: bool, frames: tuple[int, ...]) -> None:
        """Compute the sample of a pair and write its missing files."""
        sequence, frame, frame_next = self.dataset.pairs[index]
        sample = self.dataset[index]
        if frames:
            if "depth" not in sample:
                raise ValueError(
                    f"--depth {self.depth}: the dataset gave no depth for ({sequence!r}, {frame})"
                )
            for f in frames:
                self.layout.write_depth(sequence, f, sample["depth" if f == frame else "depth_next"])
        if flow:
            self.layout.write_flow(
                sequence, frame, frame_next, self.estimator(sample["image"], sample["image_next"])
            )


_WORKER_JOB: _Job | None = None


def _start_worker(settings: tuple) -> None:
    """Initializer of a worker process: one thread for OpenCV and torch (the processes are the
    parallelism; more threads per process would only compete for the same cores), then its own job."""
    global _WORKER_JOB
    import torch

    torch.set_num_threads(1)
    try:
        import cv2
    except ImportError:  # the skimage estimators need no OpenCV
        pass
    else:
        cv2.setNumThreads(1)
    _WORKER_JOB = _Job(*settings)


def _work(items: list[tuple[int, bool, tuple[int, ...]]]) -> int:
    assert _WORKER_JOB is not None
    for item in items:
        _WORKER_JOB.compute(*item)
    return len(items)


def prepare(
    dataset_name: str,
    options: dict[str, Any],
    out: str | Path,
    flow: str | None = "dis",
    flow_params: dict[str, Any] | None = None,
    depth: str | None = None,
    limit: int | None = None,
    progress: bool = True,
    workers: int = 1,
    shard: tuple[int, int] = (1, 1),
) -> dict[str, Any]:
    """Fill a cache folder; the function behind ``movo prepare`` (see the module docstring).

    Args:
        dataset_name: a name of :data:`movo.data.factory.DATASETS`.
        options: the dataset's keyword arguments (JSON-able; recorded in ``metadata.json``).
        out: the cache folder.
        flow: a flow estimator's name, or ``None`` for no flow.
        flow_params: the estimator's keyword arguments.
        depth: ``"stereo"``, ``"files"`` or ``None`` (:data:`movo.data.factory.DEPTHS`).
        limit: only the first ``limit`` pairs.
        progress: show a progress bar.
        workers: processes computing pairs (1: this process, with OpenCV's and torch's own threads).
        shard: ``(K, N)``: fill only the files of the K-th of N parts (pairs K, K + N, K + 2N, ... and
            the depth of the frames they contain first); ``(1, 1)`` fills everything.

    Returns:
        ``{"pairs": n, "computed": k, "skipped": n - k, "shard": "K/N"}``, ``n`` the pairs of this shard.

    Raises:
        ValueError: an existing ``metadata.json`` records other settings (the message lists them), or bad
            ``workers`` / ``shard``.
    """
    # Imported here, not at the top, so that ``movo prepare --help`` answers without importing torch.
    from movo.data.cache import CACHE_FORMAT
    from movo.data.io import read_json, write_json

    if flow is None and depth is None:
        raise ValueError("nothing to prepare: give --flow and/or --depth")
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"--workers must be a positive whole number, got {workers!r}")
    k, n = shard
    if not 1 <= k <= n:
        raise ValueError(f"--shard {k}/{n}: K must be between 1 and N")
    job = _Job(dataset_name, options, out, flow, flow_params, depth)
    dataset, estimator, layout = job.dataset, job.estimator, job.layout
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
    pairs = list(dataset.pairs)
    if limit is not None:
        pairs = pairs[:limit]
    owned = _cache_files(pairs, estimator is not None, depth is not None)
    mine = [i for i in range(len(pairs)) if i % n == k - 1]
    # Another shard may be writing into the same folder right now: remove only this shard's leftovers.
    targets = None
    if n > 1:
        targets = set()
        for i in mine:
            sequence, frame, frame_next = pairs[i]
            if owned[i][0]:
                targets.add(layout.flow(sequence, frame, frame_next))
            targets.update(layout.depth(sequence, f) for f in owned[i][1])
    removed = layout.remove_temporary_files(targets)
    if removed:
        print(
            f"movo prepare: removed {len(removed)} unfinished temporary file(s) of an interrupted run "
            f"from {layout.root}",
            file=sys.stderr,
        )
    if not layout.metadata.is_file():
        write_json(layout.metadata, settings)
    todo = []
    for i in mine:
        flow_todo, frames_todo = job.todo(i, *owned[i])
        if flow_todo or frames_todo:
            todo.append((i, flow_todo, frames_todo))
    skipped = len(mine) - len(todo)
    bar = tqdm(total=len(mine), initial=skipped, desc="movo prepare", unit="pair", disable=not progress)
    try:
        if workers == 1 or len(todo) <= 1:
            for item in todo:
                job.compute(*item)
                bar.update()
        else:
            import multiprocessing
            from concurrent.futures import ProcessPoolExecutor, as_completed

            # Small chunks: pairs differ in cost (stereo), and each finished chunk moves the progress bar.
            size = max(1, min(16, len(todo) // (8 * workers)))
            chunks = [todo[i : i + size] for i in range(0, len(todo), size)]
            # spawn, not fork: a forked copy of a process whose torch/OpenMP threads are running can hang.
            # An executor, not multiprocessing.Pool: a worker that dies (or whose start fails) ends the run
            # with an error instead of being replaced forever.
            context = multiprocessing.get_context("spawn")
            with ProcessPoolExecutor(
                min(workers, len(chunks)),
                mp_context=context,
                initializer=_start_worker,
                initargs=(job.settings,),
            ) as pool:
                futures = [pool.submit(_work, chunk) for chunk in chunks]
                try:
                    for future in as_completed(futures):
                        bar.update(future.result())
                except BaseException:
                    for future in futures:
                        future.cancel()
                    raise
    finally:
        bar.close()
    return {"pairs": len(mine), "computed": len(todo), "skipped": skipped, "shard": f"{k}/{n}"}


def merge(out: str | Path, root: str | Path | None = None) -> dict[str, Any]:
    """Check that a cache filled by ``--shard`` runs (or any runs) is complete: ``movo prepare --merge``.

    The shards write into one folder (on a shared file system), or their folders are copied into one
    (their files are disjoint and their ``metadata.json`` the same) before this. Removes the temporary
    files of interrupted runs: call it when no run is writing into the folder.

    Args:
        out: the cache folder.
        root: the dataset folder when it moved since the cache was made (default: the recorded one).

    Returns:
        ``{"pairs": n, "flow_files": f, "depth_files": d}``, the pairs and the files checked.

    Raises:
        ValueError: files are missing (the message counts them and names the first few) or the folder
            has no ``metadata.json``.
    """
    from movo.data.cache import CacheLayout
    from movo.data.factory import sequence_source
    from movo.data.io import read_json

    layout = CacheLayout(out)
    if not layout.metadata.is_file():
        raise ValueError(f"{layout.root}: no metadata.json, not a movo prepare cache")
    metadata = read_json(layout.metadata)
    options = dict(metadata["dataset_options"])
    if root is not None:
        options["root"] = str(Path(root).expanduser().resolve())
    dataset = sequence_source(metadata["dataset"], options, depth=None)  # only its pairs are needed
    pairs = list(dataset.pairs)
    owned = _cache_files(pairs, metadata.get("flow") is not None, metadata.get("depth") is not None)
    expected = []
    for (sequence, frame, frame_next), (owns_flow, frames) in zip(pairs, owned, strict=True):
        if owns_flow:
            expected.append(layout.flow(sequence, frame, frame_next))
        expected += [layout.depth(sequence, f) for f in frames]
    missing = [path for path in expected if not path.is_file()]
    removed = layout.remove_temporary_files()
    if removed:
        print(f"movo prepare: removed {len(removed)} unfinished temporary file(s)", file=sys.stderr)
    if missing:
        shown = ", ".join(str(p.relative_to(layout.root)) for p in missing[:5])
        raise ValueError(
            f"{layout.root} is incomplete: {len(missing)} of {len(expected)} files missing ({shown}"
            f"{', ...' if len(missing) > 5 else ''}); run the movo prepare commands again (they resume)"
        )
    flows = sum(owns for owns, _ in owned)
    return {"pairs": len(pairs), "flow_files": flows, "depth_files": len(expected) - flows}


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
    parser.add_argument("--dataset", choices=DATASETS, help="reader of --root (folder: frame folders)")
    parser.add_argument("--root", help="dataset folder (not for synthetic)")
    parser.add_argument("--out", required=True, help="cache folder")
    parser.add_argument(
        "--workers", type=int, default=1, help="processes computing pairs (default 1); same cache for any N"
    )
    parser.add_argument(
        "--shard",
        metavar="K/N",
        help="fill only the K-th of N disjoint parts of the cache (N machines or array jobs, K = 1..N)",
    )
    parser.add_argument(
        "--merge",
        action="store_true",
        help="check that the cache in --out is complete (after all shards ran); needs only --out "
        "(and --root if the dataset moved)",
    )
    parser.add_argument("--flow", default="dis", choices=[*FLOW_NAMES, "none"], help="flow estimator")
    parser.add_argument(
        "--flow-param", action="append", default=[], metavar="KEY=VALUE", help="estimator parameter (repeat)"
    )
    parser.add_argument(
        "--depth",
        choices=_DEPTH_CHOICES,
        help="depth to cache: stereo (SGBM of KITTI or a left/right frame folder), files (the dataset's "
        "depth files / exact synthetic), none; default stereo for kitti, none otherwise",
    )
    parser.add_argument("--image-size", type=int, nargs=2, metavar=("H", "W"))
    parser.add_argument("--stride", type=int, default=1)
    parser.add_argument("--step", type=int, default=1)
    parser.add_argument("--sequences", nargs="+", help="sequence names (kitti: or 'train' / 'val')")
    parser.add_argument("--camera", help="kitti: 0-3 (default 2); tum: freiburg1|freiburg2|freiburg3|ros")
    parser.add_argument("--camera-matrix", type=float, nargs=9, help="discoman: K, 9 numbers row-major")
    parser.add_argument("--frame-step", type=int, help="discoman: JSON entries per image (default 5)")
    parser.add_argument("--undistort", action="store_true", help="tum: undistort the colour images")
    parser.add_argument(
        "--scene", choices=("indoor", "handheld", "outdoor"), help="synthetic scene (default outdoor)"
    )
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


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    """Entry point of ``movo prepare`` (routed by :mod:`movo.cli`)."""
    parser = _parser()
    args = parser.parse_args(list(sys.argv[1:] if argv is None else argv))
    if args.merge:
        given = [f"--{k}" for k in ("dataset", "shard") if getattr(args, k) is not None]
        if given:
            parser.error(f"--merge reads the settings from the cache's metadata.json; drop {' '.join(given)}")
        try:
            result = merge(args.out, root=args.root)
        except (ValueError, OSError) as error:
            print(f"movo prepare --merge: error: {error}", file=sys.stderr)
            raise SystemExit(1) from error
        print(
            f"movo prepare --merge: {args.out} is complete: {result['pairs']} pairs, "
            f"{result['flow_files']} flow and {result['depth_files']} depth files"
        )
        return result
    if args.dataset is None:
        parser.error("--dataset is required (except with --merge)")
    if args.workers < 1:
        parser.error(f"--workers must be at least 1, got {args.workers}")
    try:
        shard = (1, 1) if args.shard is None else parse_shard(args.shard)
    except ValueError as error:
        parser.error(str(error))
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
            workers=args.workers,
            shard=shard,
        )
    except (ValueError, OSError, ImportError, TypeError) as error:  # OSError: unreadable or bad files
        print(f"movo prepare: error: {error}", file=sys.stderr)
        raise SystemExit(2) from error
    part = "" if shard == (1, 1) else f" (shard {result['shard']})"
    print(
        f"movo prepare{part}: {result['pairs']} pairs, {result['computed']} computed, "
        f"{result['skipped']} already in {args.out}"
    )
    return result
