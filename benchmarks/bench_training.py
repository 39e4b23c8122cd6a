"""Training and inference speed of the paper's network on CPU, and the efficiency of the Lightning pipeline.

Three measurements, side by side in one process, medians over steps and repeats:

1. **Training samples/s** of the gated pose regressor on 7 motion maps at 96x320 and 90x160: bare
   forward + backward + Adam step on pre-made network inputs.
2. **Pipeline efficiency**: full ``Trainer`` steps (DataLoader of pre-rendered synthetic pairs, motion maps
   computed on the fly by the task's representation, network, loss, per-DoF loss logging) against the bare
   steps of (1) on the same batch size, interleaved. ``efficiency = bare step time / Trainer step time``
   (target >= 85 %). The Trainer's step time is the period between successive ``on_train_batch_start``
   hooks, so it includes fetching the next batch. Rendering the synthetic scenes is not included (that is
   ``bench_synthetic.py``'s subject: a training config caches rendered pairs with ``cache_in_memory``).
   A validation epoch with the trajectory metrics is timed against bare inference on the same pairs.
3. **Inference**: relative poses per second at 96x320, batch 1, from flow + depth + K (motion maps
   included) under ``torch.inference_mode`` (target >= 30 pairs/s, real time for KITTI and TUM).

    python benchmarks/bench_training.py            # about 3-5 minutes on 2 cores
    python benchmarks/bench_training.py --quick    # a smoke run

Every figure depends on what else runs on the machine; quote the printed medians with the thread count.
"""

from __future__ import annotations

import argparse
import logging
import statistics
import time
import warnings
from collections.abc import Sequence

import torch

from movo.lightning import SyntheticDataModule, TrajectoryMetrics, VisualOdometryTask
from movo.lightning.datamodule import InMemoryDataset


class _StepTimer:
    """A Lightning callback recording the period between successive training batches."""

    def __init__(self) -> None:
        import lightning.pytorch as pl

        class Timer(pl.Callback):
            def __init__(self) -> None:
                self.starts: list[float] = []

            def on_train_batch_start(self, trainer, pl_module, batch, batch_idx) -> None:
                self.starts.append(time.perf_counter())

            def on_train_end(self, trainer, pl_module) -> None:
                self.starts.append(time.perf_counter())

        self.callback = Timer()

    def periods(self, skip: int) -> list[float]:
        starts = self.callback.starts
        return [b - a for a, b in zip(starts[skip:-1], starts[skip + 1 :], strict=True)]


def _datamodule(size: tuple[int, int], batch_size: int, pairs: int, scene: str) -> SyntheticDataModule:
    length = max(3, pairs + 1)
    dm = SyntheticDataModule(
        scene=scene, image_size=size, train_sequences=1, val_sequences=1, test_sequences=0,
        sequence_length=length, batch_size=batch_size, cache_in_memory=True, drop_last=True,
    )  # fmt: skip
    dm.setup("fit")
    for split in ("train", "val"):  # render every pair now: the benchmark times training, not rendering
        dataset = dm.datasets[split]
        assert isinstance(dataset, InMemoryDataset)
        for i in range(len(dataset)):
            dataset[i]
    return dm


def _bare_steps(task: VisualOdometryTask, x: torch.Tensor, target: torch.Tensor, steps: int) -> list[float]:
    optimizer = torch.optim.Adam(task.network.parameters(), lr=1e-3, amsgrad=True)
    times = []
    for _ in range(steps):
        start = time.perf_counter()
        optimizer.zero_grad(set_to_none=True)
        loss = task.criterion(task.network(x), target)
        loss.backward()
        optimizer.step()
        times.append(time.perf_counter() - start)
    return times


def _trainer_steps(task: VisualOdometryTask, dm: SyntheticDataModule, steps: int, warmup: int) -> list[float]:
    import lightning.pytorch as pl

    timer = _StepTimer()
    trainer = pl.Trainer(
        accelerator="cpu", devices=1, max_steps=steps + warmup, limit_val_batches=0, logger=False,
        enable_checkpointing=False, enable_progress_bar=False, enable_model_summary=False,
        callbacks=[timer.callback], num_sanity_val_steps=0, log_every_n_steps=1, max_epochs=-1,
    )  # fmt: skip
    trainer.fit(task, datamodule=dm)
    return timer.periods(skip=warmup)


def _validation_time(task: VisualOdometryTask, dm: SyntheticDataModule) -> tuple[float, float]:
    """(validation epoch with TrajectoryMetrics, bare inference over the same pairs), seconds."""
    import lightning.pytorch as pl

    trainer = pl.Trainer(
        accelerator="cpu", devices=1, logger=False, enable_checkpointing=False, enable_progress_bar=False,
        enable_model_summary=False, callbacks=[TrajectoryMetrics(save_json=False)],
    )  # fmt: skip
    start = time.perf_counter()
    trainer.validate(task, datamodule=dm, verbose=False)
    full = time.perf_counter() - start
    start = time.perf_counter()
    with torch.inference_mode():
        for batch in dm.val_dataloader():
            task(batch)
    return full, time.perf_counter() - start


def _inference_rate(size: tuple[int, int], repeats: int) -> float:
    height, width = size
    task = VisualOdometryTask(network="gated", input="motion_maps", input_size=size).eval()
    focal = 0.9 * width
    batch = {
        "flow": 2.0 * torch.randn(1, 2, height, width),
        "depth": 1.0 + 9.0 * torch.rand(1, 1, height, width),
        "camera_matrix": torch.tensor(
            [[[focal, 0, (width - 1) / 2], [0, focal, (height - 1) / 2], [0, 0, 1.0]]]
        ),
    }
    times = []
    with torch.inference_mode():
        for _ in range(5):
            task(batch)
        for _ in range(repeats):
            start = time.perf_counter()
            task(batch)
            times.append(time.perf_counter() - start)
    return 1.0 / statistics.median(times)


def main(argv: Sequence[str] | None = None) -> dict[str, float]:
    parser = argparse.ArgumentParser(description="movo training / inference speed on CPU")
    parser.add_argument("--batch-size", type=int, default=16)
    parser.add_argument("--steps", type=int, default=12, help="timed steps per repeat")
    parser.add_argument("--repeats", type=int, default=3, help="interleaved bare / Trainer repeats")
    parser.add_argument(
        "--threads", type=int, default=None, help="torch threads (default: torch's; 1 on a busy machine)"
    )
    parser.add_argument("--quick", action="store_true", help="a smoke run: few steps, one repeat")
    args = parser.parse_args(None if argv is None else list(argv))
    if args.quick:
        args.steps, args.repeats = 3, 1
    if args.threads:
        torch.set_num_threads(args.threads)
    warnings.filterwarnings("ignore")
    for name in ("lightning.pytorch", "lightning.fabric", "movo"):
        logging.getLogger(name).setLevel(logging.ERROR)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, batch {args.batch_size}")
    results: dict[str, float] = {}
    warmup = 2
    for size, scene in (((96, 320), "outdoor"), ((90, 160), "indoor")):
        torch.manual_seed(0)
        dm = _datamodule(size, args.batch_size, pairs=args.batch_size * (args.steps + warmup), scene=scene)
        task = VisualOdometryTask(network="gated", input="motion_maps", input_size=size)
        batch = next(iter(dm.train_dataloader()))
        with torch.no_grad():
            x = task.network_input(batch)  # pre-made motion maps: the bare steps skip the representation
        target = batch["pose"]
        bare, full = [], []
        for _ in range(args.repeats):
            bare += _bare_steps(task, x, target, args.steps + warmup)[warmup:]
            full += _trainer_steps(task, dm, args.steps, warmup)
        bare_step, full_step = statistics.median(bare), statistics.median(full)
        name = f"{size[0]}x{size[1]}"
        results[f"train_samples_per_s_{name}"] = args.batch_size / bare_step
        results[f"trainer_samples_per_s_{name}"] = args.batch_size / full_step
        results[f"efficiency_{name}"] = bare_step / full_step
        validation, inference = _validation_time(task, dm)
        results[f"validation_overhead_{name}"] = validation / inference
        print(
            f"{name}: bare step {1e3 * bare_step:.1f} ms ({args.batch_size / bare_step:.1f} samples/s), "
            f"Trainer step {1e3 * full_step:.1f} ms ({args.batch_size / full_step:.1f} samples/s), "
            f"pipeline efficiency {100 * bare_step / full_step:.1f} % (target >= 85 %); "
            f"validation epoch with trajectory metrics {validation:.2f} s vs bare inference {inference:.2f} s"
        )
    rate = _inference_rate((96, 320), repeats=10 if args.quick else 50)
    results["inference_pairs_per_s_96x320"] = rate
    print(f"inference 96x320, batch 1, motion maps included: {rate:.1f} relative poses/s (target >= 30)")
    return results


if __name__ == "__main__":
    main()
