"""Speed of the synthetic generator against a training step of the paper's network, on one CPU core.

    python benchmarks/bench_synthetic.py [--size 96 320] [--rounds 7] [--pairs 40] [--batch 16]

Everything runs with ``torch.set_num_threads(1)`` in one process. Rounds alternate between the measured
workloads, so a change of machine load affects all of them alike; each line prints the median over the
rounds of the wall time per item and, in brackets, of the process CPU time per item (close to the wall
time on an idle core; much smaller when other processes share the core).

- ``random``: pairs drawn uniformly from 8 sequences of 200 frames, what a shuffling DataLoader worker
  does (both frames rendered for every pair);
- ``sequential``: consecutive pairs of one sequence, what evaluation or ``write_kitti`` does (the frame
  cache renders each frame once);
- ``train step``: forward, backward and Adam (amsgrad) step of ``movo.nn.PoseRegressor`` on 7-channel
  motion-map-shaped input of the same size (the paper's network and input), per sample of a batch.

- ``random, eager``: the same with the fused kernels run eagerly (``MOVO_COMPILE=0``, what a machine
  without a C++ compiler gets), switched per round in the same process.

The renderer's elementwise kernels run through ``torch.compile`` by default (``movo._compile``); the first
sample of a process compiles them (or loads them from torch's disk cache), which the benchmark times
apart. The last lines print the generator's pairs/s and its ratio to the network's samples/s: a ratio
above 1 means one generator core keeps one training core busy.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import statistics
import time

import numpy as np
import torch


def timed(function, count: int) -> tuple[float, float]:
    """Wall and CPU seconds per item of ``function()``, which processes ``count`` items."""
    wall, cpu = time.perf_counter(), time.process_time()
    function()
    return (time.perf_counter() - wall) / count, (time.process_time() - cpu) / count


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", type=int, nargs=2, default=(96, 320), metavar=("H", "W"))
    parser.add_argument("--rounds", type=int, default=7)
    parser.add_argument("--pairs", type=int, default=40, help="pairs per round and workload")
    parser.add_argument("--batch", type=int, default=16, help="batch size of the training step")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    size = tuple(args.size)

    from movo._compile import compile_enabled
    from movo.data import SyntheticDataset

    @contextlib.contextmanager
    def eager():
        previous = os.environ.get("MOVO_COMPILE")
        os.environ["MOVO_COMPILE"] = "0"
        try:
            yield
        finally:
            if previous is None:
                del os.environ["MOVO_COMPILE"]
            else:
                os.environ["MOVO_COMPILE"] = previous

    rng = np.random.default_rng(args.seed)
    workloads = {}
    first_sample = {}
    for scene in ("indoor", "outdoor"):
        ds = SyntheticDataset(scene, num_sequences=8, sequence_length=200, image_size=size, seed=args.seed)
        for sequence in ds.sequences:
            ds.trajectory(sequence)  # layouts and trajectories are built once per sequence and worker
        start = time.perf_counter()
        ds[0]  # compiles the kernels (or loads them from the disk cache) at the first scene
        first_sample[scene] = time.perf_counter() - start
        with eager():
            ds[1]

        def random_access(ds=ds):
            for index in rng.integers(len(ds), size=args.pairs):
                ds[int(index)]

        def random_eager(ds=ds):
            with eager():
                random_access(ds)

        start = {"next": 0}

        def sequential(ds=ds, start=start):
            first = start["next"] % (ds.sequence_length - args.pairs - 1)
            for frame in range(first, first + args.pairs):
                ds.make_sample("03", frame, frame + 1)
            start["next"] += args.pairs

        workloads[f"{scene} random"] = (random_access, args.pairs)
        workloads[f"{scene} random, eager"] = (random_eager, args.pairs)
        workloads[f"{scene} sequential"] = (sequential, args.pairs)

    try:
        from movo.nn import PoseRegressor

        network = PoseRegressor(7, input_size=size)
        network_name = "movo.nn.PoseRegressor(7, gated=True)"
    except ImportError:  # the stand-in: the paper's conv stack and heads
        from torch import nn

        layers, channels = [], 7
        for kernel, stride in zip([7, 5, 3, 3, 3, 3], [2, 1, 4, 1, 2, 1]):
            layers += [nn.Conv2d(channels, 64, kernel, stride, padding=kernel // 2), nn.ReLU()]
            channels = 64
        network = nn.Sequential(*layers, nn.Flatten(), nn.LazyLinear(500), nn.ReLU(), nn.Linear(500, 6))
        network_name = "stand-in conv stack of the paper's shape"
    optimizer = torch.optim.Adam(network.parameters(), lr=1e-3, amsgrad=True)
    inputs = torch.randn(args.batch, 7, *size)
    targets = torch.randn(args.batch, 6)

    def train_step():
        optimizer.zero_grad()
        loss = (network(inputs) - targets).abs().mean()
        loss.backward()
        optimizer.step()

    train_step()
    workloads["train step"] = (train_step, args.batch)

    results: dict[str, list[tuple[float, float]]] = {name: [] for name in workloads}
    for _ in range(args.rounds):
        for name, (function, count) in workloads.items():
            results[name].append(timed(function, count))
    height, width = size
    print(f"synthetic generator vs {network_name}, {height}x{width}, 1 thread, {args.rounds} rounds, medians")
    state = "compiled" if compile_enabled() else "eager (compilation off or unavailable)"
    print(
        f"  kernels {state}; first sample of the process {first_sample['indoor']:.1f} s (indoor, "
        f"compiles or loads the kernels), {first_sample['outdoor']:.2f} s (outdoor)"
    )
    medians = {}
    for name, values in results.items():
        wall = statistics.median(v[0] for v in values)
        cpu = statistics.median(v[1] for v in values)
        medians[name] = wall
        unit = "sample" if name == "train step" else "pair"
        print(
            f"  {name:20s} {wall * 1e3:8.2f} ms/{unit}  (cpu {cpu * 1e3:7.2f} ms)  {1 / wall:8.1f} {unit}s/s"
        )
    network_rate = 1 / medians["train step"]
    for name in workloads:
        if name != "train step":
            rate = 1 / medians[name]
            print(f"  {name:20s} generator / training = {rate / network_rate:6.2f}")
    for scene in ("indoor", "outdoor"):
        speedup = medians[f"{scene} random, eager"] / medians[f"{scene} random"]
        print(f"  {scene + ' random':20s} compiled / eager = {speedup:6.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
