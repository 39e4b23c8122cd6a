"""Speed-up of ``movo prepare --workers N`` over one process, measured side by side in one run.

    python benchmarks/bench_prepare.py --data $MOVO_TEST_DATA [--pairs 24] [--workers 2] [--rounds 3]

Workload: the KITTI 01 excerpt of the test data as a stereo frame folder at full size (1241 x 376), DIS
flow and SGBM stereo depth, what ``movo prepare --dataset folder --depth stereo`` does on real footage;
without ``--data``, synthetic outdoor frames with exact depth (``--size``). Every round fills a fresh
cache with each configuration, in alternating order, so that a change of machine load affects them alike:

- ``1 process``: ``--workers 1``, OpenCV's and torch's own threads (what ``movo prepare`` did before);
- ``1 process, 1 thread``: the same with one OpenCV and one torch thread, i.e. one worker's speed;
- ``N workers``: ``--workers N`` (spawned processes, one thread each), including their start-up;
- ``start-up``: starting those N processes alone (each imports torch and movo and builds the dataset),
  a cost paid once per run, which ``N workers, without start-up`` subtracts: the rate on a long run.

Prints the median wall time per configuration, the ratios to both single-process rows, the CPU time
(this process and its workers) and the cores that it amounts to over the wall time, the load average
(1 min) before and after each round (other users of the machine show up there), and checks that all
configurations wrote the same bytes. The CPU time shows what the wall time cannot on a busy machine:
whether the workers do the same work per pair as one process, so that N free cores give N times the
rate; "cores used" well below the cores asked for means that other processes took them, and the first
line says how many cores busy loops in 1 and N processes get on the machine right then.
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import statistics
import tempfile
import time
from pathlib import Path


def _files(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def _spin(seconds: float) -> float:
    """Busy-loop for ``seconds`` of wall time; the CPU seconds this process got meanwhile."""
    end = time.perf_counter() + seconds
    while time.perf_counter() < end:
        pass
    return time.process_time()


def available_cores(processes: int, seconds: float = 3.0) -> float:
    """The cores that ``processes`` busy processes get together: what the machine's other users leave."""
    import multiprocessing

    with multiprocessing.get_context("spawn").Pool(processes) as pool:
        return sum(pool.map(_spin, [seconds] * processes)) / seconds


def _kitti_folder(data: Path, target: Path) -> Path:
    from movo.data import KittiOdometry

    source = data / "real" / "kitti_odom_01_000000-000050"
    kitti = KittiOdometry(source, "01", camera=0, depth=None)
    target.mkdir(parents=True)
    (target / "left").symlink_to(source / "image_0")
    (target / "right").symlink_to(source / "image_1")
    K = kitti.native_camera_matrix("01")
    numbers = " ".join(repr(float(v)) for v in (K[0, 0], K[1, 1], K[0, 2], K[1, 2]))
    (target / "calib.txt").write_text(f"{numbers}\nbaseline {float(kitti.baseline('01'))!r}\n")
    return target


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, help="the test-data folder (MOVO_TEST_DATA); default synthetic")
    parser.add_argument("--pairs", type=int, default=24)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--size", type=int, nargs=2, default=(192, 640), metavar=("H", "W"), help="synthetic")
    args = parser.parse_args(argv)

    import cv2
    import torch

    from movo.data.prepare import prepare

    work = Path(tempfile.mkdtemp(prefix="bench_prepare_"))
    if args.data is not None:
        folder = _kitti_folder(args.data, work / "drive")
        job = ("folder", {"root": str(folder), "stride": 1, "step": 1}, "stereo")
        workload = f"KITTI 01 excerpt as a stereo frame folder, 1241 x 376, DIS + SGBM, {args.pairs} pairs"
    else:
        options = {"scene": "outdoor", "num_sequences": 1, "sequence_length": args.pairs + 1}
        job = ("synthetic", {**options, "image_size": list(args.size)}, "files")
        workload = f"synthetic outdoor {args.size[0]} x {args.size[1]}, DIS + exact depth, {args.pairs} pairs"
    threads = (cv2.getNumThreads(), torch.get_num_threads())

    def cpu_seconds() -> float:
        own = resource.getrusage(resource.RUSAGE_SELF)
        children = resource.getrusage(resource.RUSAGE_CHILDREN)  # workers, once they have been joined
        return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime

    def run(name: str, out: Path) -> tuple[float, float]:
        workers = args.workers if name == "workers" else 1
        if name == "one thread":
            cv2.setNumThreads(1)
            torch.set_num_threads(1)
        start, cpu = time.perf_counter(), cpu_seconds()
        try:
            prepare(
                job[0],
                job[1],
                out,
                flow="dis",
                depth=job[2],
                limit=args.pairs,
                progress=False,
                workers=workers,
            )
        finally:
            cv2.setNumThreads(threads[0])
            torch.set_num_threads(threads[1])
        return time.perf_counter() - start, cpu_seconds() - cpu

    def start_up(name: str, out: Path) -> tuple[float, float]:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        from movo.data.prepare import _Job, _start_worker

        settings = _Job(job[0], job[1], out, "dis", None, job[2]).settings
        start, cpu = time.perf_counter(), cpu_seconds()
        context = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(
            args.workers, mp_context=context, initializer=_start_worker, initargs=(settings,)
        ) as pool:
            list(pool.map(abs, range(args.workers)))  # leaving the block waits for every worker's start
        return time.perf_counter() - start, cpu_seconds() - cpu

    names = ["default", "one thread", "workers", "start-up"]
    times: dict[str, list[float]] = {name: [] for name in names}
    cpus: dict[str, list[float]] = {name: [] for name in names}
    reference: dict[str, bytes] | None = None
    print(f"workload: {workload}; {os.cpu_count()} cores; OpenCV {threads[0]} / torch {threads[1]} threads")
    free = {k: available_cores(k) for k in (1, args.workers)}
    print(
        f"busy loops: 1 process gets {free[1]:.2f} cores, {args.workers} processes get "
        f"{free[args.workers]:.2f} (load average {os.getloadavg()[0]:.2f})"
    )
    try:
        for r in range(args.rounds):
            order = names if r % 2 == 0 else names[::-1]
            before = os.getloadavg()[0]
            for name in order:
                out = work / f"cache_{r}_{name.replace(' ', '_')}"
                wall, cpu = (start_up if name == "start-up" else run)(name, out)
                times[name].append(wall)
                cpus[name].append(cpu)
                if name == "start-up":
                    continue
                files = _files(out)
                if reference is None:
                    reference = files
                elif files != reference:
                    raise SystemExit(f"round {r}, {name}: the cache differs from the first one")
                shutil.rmtree(out)
            print(f"round {r}: load average {before:.2f} before, {os.getloadavg()[0]:.2f} after")
    finally:
        shutil.rmtree(work, ignore_errors=True)
    median = {name: statistics.median(values) for name, values in times.items()}
    median["steady"] = median["workers"] - median["start-up"]
    cpu = {name: statistics.median(values) for name, values in cpus.items()}
    cpu["steady"] = cpu["workers"] - cpu["start-up"]
    labels = {
        "default": "1 process (own threads)",
        "one thread": "1 process, 1 thread",
        "workers": f"{args.workers} workers",
        "steady": f"{args.workers} workers, without start-up",
    }
    print(
        f"\nstart-up of {args.workers} workers: {median['start-up']:.2f} s wall, {cpu['start-up']:.2f} s CPU "
        "(medians)"
    )
    print(
        f"| configuration | s ({args.rounds} rounds, median) | pairs/s | vs 1 process | vs 1 thread "
        "| CPU s | CPU s per pair | cores used |"
    )
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for name in ["default", "one thread", "workers", "steady"]:
        print(
            f"| {labels[name]} | {median[name]:.2f} | {args.pairs / median[name]:.2f} "
            f"| {median['default'] / median[name]:.2f}x | {median['one thread'] / median[name]:.2f}x "
            f"| {cpu[name]:.2f} | {cpu[name] / args.pairs:.3f} | {cpu[name] / median[name]:.2f} |"
        )
    print("all configurations wrote the same bytes")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
