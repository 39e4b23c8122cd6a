"""Throughput of the motion maps on CPU: a NumPy transcription, movo eager, movo under torch.compile.

Prints megapixels per second for B x 96 x 320 float32 (the paper's KITTI input), each figure the median of
``--repeats`` timed runs after warm-up, and the ratios to the NumPy reference measured in the same run.
With ``--training-step`` (default on) it also times a forward + backward + Adam step of the paper's pose
network (movo.nn.PoseRegressor, 7 input channels) on the same batch, to put the maps' cost in proportion.

    python benchmarks/bench_motion_maps.py [--batch 8] [--repeats 20] [--threads N]
"""

from __future__ import annotations

import argparse
import platform
import statistics
import time
from collections.abc import Callable

import numpy as np
import torch

from movo.geometry import motion_maps, pose_from_vector, rigid_flow


def numpy_motion_maps(flow: np.ndarray, depth: np.ndarray, K: np.ndarray, eps: float = 1e-3) -> np.ndarray:
    """The motion-map table of docs/conventions.md in NumPy, vectorized, with two-atan angle differences."""
    batch, _, height, width = flow.shape
    fx, fy = K[:, 0, 0, None, None], K[:, 1, 1, None, None]
    cx, cy = K[:, 0, 2, None, None], K[:, 1, 2, None, None]
    x = (np.arange(width, dtype=flow.dtype)[None, None, :] - cx) / fx
    y = (np.arange(height, dtype=flow.dtype)[None, :, None] - cy) / fy
    du, dv = flow[:, 0], flow[:, 1]
    flow_ok = np.isfinite(du) & np.isfinite(dv)
    d_ok = np.isfinite(depth[:, 0]) & (depth[:, 0] > 0)
    dx = np.where(flow_ok, du, 0) / fx
    dy = np.where(flow_ok, dv, 0) / fy
    d = np.where(d_ok, depth[:, 0], 0)
    xp, yp = x + dx, y + dy
    ok = flow_ok & d_ok
    out = np.zeros((batch, 7, height, width), dtype=flow.dtype)
    out[:, 0] = np.where(ok, -d * dx, 0)
    out[:, 1] = np.where(ok, -d * dy, 0)
    sx, sy = np.abs(xp) < eps, np.abs(yp) < eps
    out[:, 2] = np.where(ok & ~sx, d * dx / np.where(sx, 1, xp), 0)
    out[:, 3] = np.where(ok & ~sy, d * dy / np.where(sy, 1, yp), 0)
    out[:, 4] = np.where(flow_ok, np.arctan(yp) - np.arctan(y), 0)
    out[:, 5] = np.where(flow_ok, np.arctan(x) - np.arctan(xp), 0)
    singular = (x * x + y * y < eps * eps) | (xp * xp + yp * yp < eps * eps)
    out[:, 6] = np.where(flow_ok & ~singular, -np.arctan2(x * yp - y * xp, x * xp + y * yp), 0)
    return out


def interleaved_medians(
    variants: dict[str, Callable[[], object]], repeats: int, warmup: int = 3
) -> dict[str, float]:
    """Median seconds per variant, timed round-robin so that every variant sees the same machine load."""
    for fn in variants.values():
        for _ in range(warmup):
            fn()
    times: dict[str, list[float]] = {name: [] for name in variants}
    for _ in range(repeats):
        for name, fn in variants.items():
            start = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - start)
    return {name: statistics.median(t) for name, t in times.items()}


def scene(batch: int, height: int, width: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    generator = torch.Generator().manual_seed(0)
    K = torch.tensor([[185.3, 0.0, 156.6], [0.0, 183.5, 47.3], [0.0, 0.0, 1.0]]).expand(batch, 3, 3).clone()
    depth = 2 + 60 * torch.rand(batch, 1, height, width, generator=generator)
    vector = torch.randn(batch, 6, generator=generator) * torch.tensor([0.1, 0.05, 1.0, 0.01, 0.02, 0.01])
    flow, _ = rigid_flow(depth, pose_from_vector(vector), K)
    return flow.contiguous(), depth, K


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--batch", type=int, default=8)
    parser.add_argument("--size", nargs=2, type=int, default=(96, 320), metavar=("H", "W"))
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument(
        "--threads", type=int, default=1, help="torch intra-op threads (default 1, like the NumPy reference)"
    )
    parser.add_argument("--no-compile", action="store_true", help="skip the torch.compile measurement")
    parser.add_argument("--no-training-step", action="store_true", help="skip the training-step estimate")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    height, width = args.size
    flow, depth, K = scene(args.batch, height, width)
    megapixels = args.batch * height * width / 1e6
    print(f"motion maps, B x H x W = {args.batch} x {height} x {width} float32, CPU")
    print(
        f"torch {torch.__version__}, numpy {np.__version__}, {torch.get_num_threads()} threads, "
        f"{platform.processor() or platform.machine()}; medians of {args.repeats} runs"
    )

    flow_np, depth_np, K_np = flow.numpy(), depth.numpy(), K.numpy()
    flow_g, depth_g = flow.clone().requires_grad_(True), depth.clone().requires_grad_(True)
    weights = torch.linspace(-1, 1, 7).view(1, 7, 1, 1)

    def no_grad(fn):
        def run():
            with torch.no_grad():
                fn(flow, depth, K)

        return run

    def forward_backward(fn):
        # Forward + backward of the maps, as inside end-to-end training of a flow / depth network.
        def run():
            flow_g.grad = depth_g.grad = None
            (fn(flow_g, depth_g, K) * weights).sum().backward()

        return run

    variants: dict[str, Callable[[], object]] = {
        "numpy reference": lambda: numpy_motion_maps(flow_np, depth_np, K_np),
        "movo eager": no_grad(motion_maps),
    }
    compile_seconds = None
    if not args.no_compile:
        compiled = torch.compile(motion_maps, dynamic=False)
        start = time.perf_counter()
        with torch.no_grad():
            compiled(flow, depth, K)
        compile_seconds = time.perf_counter() - start
        compiled_train = torch.compile(motion_maps, dynamic=False)
        variants["movo compiled"] = no_grad(compiled)
        # Sanity: the variants agree on the benchmark input.
        reference = torch.from_numpy(numpy_motion_maps(flow_np, depth_np, K_np))
        with torch.no_grad():
            for name, out in (("eager", motion_maps(flow, depth, K)), ("compiled", compiled(flow, depth, K))):
                error = (out - reference).abs().max().item()
                assert error < 1e-2, f"{name} differs from the NumPy reference by {error}"
    variants["movo eager fwd+bwd"] = forward_backward(motion_maps)
    if not args.no_compile:
        variants["movo compiled fwd+bwd"] = forward_backward(compiled_train)
    results = interleaved_medians(variants, args.repeats)

    base = results["numpy reference"]
    print(f"{'variant':<24} {'ms':>9} {'Mpix/s':>9} {'vs numpy':>9}")
    for name, seconds in results.items():
        print(f"{name:<24} {seconds * 1e3:>9.2f} {megapixels / seconds:>9.1f} {base / seconds:>8.2f}x")
    if compile_seconds is not None:
        print(f"(first compiled call, including compilation: {compile_seconds:.1f} s)")

    if not args.no_training_step:
        training_step(flow, depth, K, results, args.repeats)


def training_step(flow, depth, K, results, repeats) -> None:
    from movo.nn import PoseRegressor

    batch, _, height, width = flow.shape
    net = PoseRegressor(7, input_size=(height, width))
    optimizer = torch.optim.Adam(net.parameters(), lr=1e-3, amsgrad=True)
    maps = motion_maps(flow, depth, K)
    target = torch.zeros(batch, 6)

    def step():
        optimizer.zero_grad()
        loss = (net(maps) - target).abs().mean()
        loss.backward()
        optimizer.step()

    seconds = interleaved_medians({"step": step}, max(5, repeats // 4), warmup=2)["step"]
    print()
    print(
        f"training step of movo.nn.PoseRegressor (7 ch, gated, Adam amsgrad), batch {batch}: "
        f"{seconds * 1e3:.1f} ms (median)"
    )
    for name in ("movo eager", "movo compiled"):
        if name in results:
            print(f"  {name} motion maps = {100 * results[name] / seconds:.2f} % of it")


if __name__ == "__main__":
    main()
