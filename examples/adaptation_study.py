"""Adapting a synthetic-only pose network to real footage: the study of docs/adaptation.md.

For one real sequence, the pairs are packed the way ``movo experiment real`` packs them for the table
(:func:`movo.experiments.real.prepare_real`: the table's image size, stride, 8-bit images and flow
estimator), split by frame into adaptation pairs (their ground truth is never read) and held-out test
pairs, and every route starts from the table's checkpoint of seed k:

- ``synthetic``: the checkpoint unchanged;
- ``photometric``: fine-tuned on the adaptation pairs with :class:`movo.nn.PhotometricLoss` (no labels);
- ``synthesized``: fine-tuned on :class:`movo.data.SynthesizedPairs` of the adaptation frames (a motion
  drawn from the table's own training-motion statistics, the second view forward-warped, the table's flow
  estimator on it) with the table's supervised loss;
- ``both``: ``synthesized`` followed by ``photometric``;
- ``least_squares``: the parameter-free solver on the test pairs;
- ``hybrid``: :class:`movo.vo.HybridMethod` on the test pairs: the unchanged checkpoint's pose as the start
  and Gaussian prior of the same solver (all pixels, at the table's image size), the prior calibrated by
  :func:`movo.vo.calibrate_prior` on synthetic validation scenes rendered like the table's (seed 90000,
  the table's size, stride, depth noise and flow estimator), cached as
  ``<out>/hybrid_prior_checkpoint<k>.json``.

The epoch of each fine-tuning route is chosen on the adaptation data itself (the photometric loss of
the adaptation pairs; the supervised loss of a separate draw of synthesized pairs), never on the test
pairs. Each (route, seed) writes ``<out>/<route>_seed<k>.json``; a finished one is skipped.

    python examples/adaptation_study.py --dataset tum --root .../rgbd_dataset_freiburg1_rpy_200frames \
        --table runs/indoor_medium --configuration gated_flow --adapt 0 149 --test 150 199 \
        --out /tmp/adapt_rpy --seeds 0 1 2
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import torch


def _load_table(table: Path) -> dict:
    import yaml

    return yaml.safe_load((table / "table.yaml").read_text())


def _pack(args, benchmark: dict) -> dict:
    from movo.experiments.real import prepare_real

    folder = Path(args.out) / "data"
    prepare_real(args.dataset, args.root, benchmark, folder)
    (file,) = sorted((folder / "test").glob("*.pt"))
    return torch.load(file, weights_only=True)


def _samples(packed: dict, first: int, last: int, labels: bool) -> list[dict]:
    from movo.experiments.data import realistic_valid

    keep = [
        i for i, (f, g) in enumerate(zip(packed["frame"], packed["frame_next"])) if f >= first and g <= last
    ]
    out = []
    for i in keep:
        sample = {
            "image": packed["image"][i].float() / 255,
            "image_next": packed["image_next"][i].float() / 255,
            "depth": packed["depth"][i],
            "depth_next": packed["depth_next"][i],
            "flow": packed["flow"][i],
            "valid": realistic_valid(packed["flow"][i : i + 1], packed["depth"][i : i + 1])[0],
            "camera_matrix": packed["camera_matrix"][i],
            "sequence": "test",
            "frame": int(packed["frame"][i]),
        }
        if labels:
            sample["T_rel"], sample["pose"] = packed["T_rel"][i], packed["pose"][i]
        out.append(sample)
    return out


def _task(
    table: dict, configuration: str, checkpoint: Path | None, loss: str, photometric: dict | None = None
):
    from movo.lightning import VisualOdometryTask

    (c,) = [c for c in table["configurations"] if c["name"] == configuration]
    protocol = table["protocol"]
    kwargs = dict(
        network=c["network"],
        input_size=tuple(table["benchmark"]["image_size"]),
        network_kwargs=dict(c["network_kwargs"]),
        loss=loss,
        rotation_weight=protocol["rotation_weight"],
        translation_weight=protocol["translation_weight"],
        init_checkpoint=None if checkpoint is None else str(checkpoint),
    )
    if loss != "photometric":
        kwargs["huber_delta"] = protocol["huber_delta"]
    else:
        kwargs["photometric_kwargs"] = photometric
    if c["network"] != "least_squares":
        kwargs.update(input=c["input"], input_kwargs=dict(c["input_kwargs"]))
    return VisualOdometryTask(**kwargs)


def _collate(samples: list[dict]) -> dict:
    return torch.utils.data.default_collate(samples)


def _evaluate(task, samples: list[dict]) -> dict:
    from movo.geometry import accumulate_poses, pose_from_vector
    from movo.metrics import sequence_metrics

    task.eval()
    with torch.no_grad():
        pose = torch.cat([task(_collate(samples[i : i + 16])) for i in range(0, len(samples), 16)])
    pred = accumulate_poses(pose_from_vector(pose.double())).numpy()
    gt = accumulate_poses(torch.stack([s["T_rel"] for s in samples]).double()).numpy()
    values = sequence_metrics(gt, pred, rpe_delta=1)
    return {k: values[k] for k in ("ate", "rpe_t", "rpe_r")}


def _photometric_value(task, samples: list[dict]) -> float:
    from movo.geometry import pose_from_vector

    task.eval()
    total, count = 0.0, 0
    with torch.no_grad():
        for i in range(0, len(samples), 16):
            batch = _collate(samples[i : i + 16])
            total += task.photometric(batch, pose_from_vector(task(batch))).item() * len(samples[i : i + 16])
            count += len(samples[i : i + 16])
    return total / count


def _supervised_value(task, samples: list[dict]) -> float:
    task.eval()
    with torch.no_grad():
        batch = _collate(samples)
        return task.criterion(task(batch), batch["pose"]).item()


def _fit(
    task, train: list[dict], select, epochs: int, lr: float, batch_size: int, seed: int, kind: str
) -> dict:
    """A plain loop: Adam(amsgrad); the epoch (0 = the start) with the lowest ``select()`` is kept."""
    from movo.geometry import pose_from_vector

    generator = torch.Generator().manual_seed(seed)
    optimizer = torch.optim.Adam(task.parameters(), lr=lr, amsgrad=True)
    history = [select()]
    best_state, best_epoch = {k: v.clone() for k, v in task.state_dict().items()}, 0
    for epoch in range(1, epochs + 1):
        task.train()
        order = torch.randperm(len(train), generator=generator).tolist()
        for i in range(0, len(order), batch_size):
            batch = _collate([train[j] for j in order[i : i + batch_size]])
            pose = task(batch)
            if kind == "photometric":
                loss = task.photometric(batch, pose_from_vector(pose))
            else:
                loss = task.criterion(pose, batch["pose"].to(pose.dtype))
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
        history.append(select())
        if history[-1] < history[best_epoch]:
            best_epoch, best_state = epoch, {k: v.clone() for k, v in task.state_dict().items()}
    task.load_state_dict(best_state)
    return {"selection_history": history, "epoch": best_epoch}


def _synthesized(adapt_frames: list[dict], prior: dict, flow: dict, seed: int, per_frame: int) -> list[dict]:
    from movo.data import SynthesizedPairs, build_flow_estimator
    from movo.experiments.data import realistic_valid

    estimator = build_flow_estimator(flow["estimator"], **flow["params"])
    pairs = SynthesizedPairs(
        adapt_frames, motion_prior=prior, flow_estimator=estimator, seed=seed, pairs_per_frame=per_frame
    )
    out = []
    for i in range(len(pairs)):
        sample = pairs[i]
        sample["image_next"] = (sample["image_next"] * 255).round() / 255
        # the table's pipeline knows no occlusion mask: the same realistic mask as for its real pairs
        sample["valid"] = realistic_valid(sample["flow"][None], sample["depth"][None])[0]
        out.append(sample)
    return out


class _HybridPoses:
    """The hybrid as a pose "task": ``(batch) -> (B, 6)`` vectors, for :func:`_evaluate`."""

    def __init__(self, hybrid) -> None:
        self.hybrid = hybrid

    def eval(self):
        return self

    def __call__(self, batch: dict) -> torch.Tensor:
        from movo.geometry import pose_to_vector

        return pose_to_vector(self.hybrid(batch)).float()


def _hybrid(table: dict, configuration: str, checkpoint: Path, path: Path, seed: int):
    """The hybrid of a table checkpoint; its prior calibrated on synthetic scenes (cached in ``path``)."""
    from movo.data import SyntheticDataset, build_flow_estimator
    from movo.vo import HybridMethod, LeastSquaresMethod, NetworkMethod, PriorCalibration, calibrate_prior
    from movo.vo.calibrate import VALIDATION_SEED

    network = NetworkMethod(_task(table, configuration, checkpoint, table["protocol"]["loss"]), checkpoint)
    # the least_squares route's solver: all pixels, 20 iterations, Huber 1 px
    solver = LeastSquaresMethod(sample_stride=1)
    if path.is_file():
        calibration = PriorCalibration.load(path)
    else:
        benchmark = table["benchmark"]
        source = {
            "dataset": "movo.data.SyntheticDataset",
            "scene": benchmark["scene"],
            "num_sequences": 4,
            "sequence_length": 17,
            "seed": VALIDATION_SEED,
            "image_size": list(benchmark["image_size"]),
            "stride": benchmark["stride"],
            "depth_noise": benchmark["depth_noise"],
            "depth_holes": benchmark["depth_holes"],
            "flow": benchmark["flow"],
            "checkpoint": str(checkpoint),
        }
        dataset = SyntheticDataset(
            benchmark["scene"],
            num_sequences=4,
            sequence_length=17,
            image_size=tuple(benchmark["image_size"]),
            seed=VALIDATION_SEED,
            stride=benchmark["stride"],
            depth_noise=benchmark["depth_noise"],
            depth_holes=benchmark["depth_holes"],
        )
        estimator = build_flow_estimator(benchmark["flow"]["estimator"], **benchmark["flow"]["params"])
        calibration = calibrate_prior(network, dataset, estimator, solver=solver, source=source)
        calibration.save(path)
    print(f"hybrid {seed}: sigma {[f'{s:.3g}' for s in calibration.sigma]}, weight {calibration.weight:g}")
    return _HybridPoses(HybridMethod(network, calibration.sigma, calibration.weight, solver)), calibration


def _prior(table_dir: Path, out: Path) -> dict:
    """Per-DoF mean / std of the table's synthetic training pairs (the motion its networks learnt)."""
    path = out / "motion_prior.json"
    if path.is_file():
        return json.loads(path.read_text())
    from movo.data.synthesized import motion_statistics
    from movo.experiments.data import PackedDataset

    prior = motion_statistics(PackedDataset(table_dir / "data", "train"))
    path.write_text(json.dumps(prior, indent=2))
    return prior


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dataset", choices=("tum", "kitti"), required=True)
    parser.add_argument("--root", required=True)
    parser.add_argument("--table", required=True, type=Path)
    parser.add_argument("--configuration", default="gated_flow")
    parser.add_argument("--adapt", nargs=2, type=int, default=None, help="first, last frame of adaptation")
    parser.add_argument(
        "--test", nargs=2, type=int, required=True, help="first, last frame of the test pairs"
    )
    parser.add_argument("--out", required=True, type=Path)
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    parser.add_argument(
        "--routes", nargs="+", default=["synthetic", "least_squares", "photometric", "synthesized", "both"]
    )
    parser.add_argument("--epochs", type=int, default=4)
    parser.add_argument("--lr", type=float, default=1e-4)
    parser.add_argument("--batch-size", type=int, default=8)
    parser.add_argument(
        "--checkpoint-seed", type=int, default=None, help="start every seed from this seed's checkpoint"
    )
    parser.add_argument("--scales", type=int, default=1, help="pyramid levels of the photometric loss")
    parser.add_argument(
        "--select-fraction",
        type=float,
        default=0.2,
        help="last part of the adaptation pairs kept for selection",
    )
    parser.add_argument("--pairs-per-frame", type=int, default=1)
    parser.add_argument(
        "--checkpoint-from", type=Path, default=None, help="another study's out folder: adapt its models"
    )
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    args.out.mkdir(parents=True, exist_ok=True)
    table = _load_table(args.table)
    packed = _pack(args, table["benchmark"])
    test = _samples(packed, *args.test, labels=True)
    adapt = _samples(packed, *args.adapt, labels=False) if args.adapt else []
    # the last pairs of the adaptation range choose the epoch; the model is fit on the others
    cut = len(adapt) - max(1, round(args.select_fraction * len(adapt))) if adapt else 0
    fit_pairs, select_pairs = adapt[:cut], adapt[cut:]
    print(
        f"{len(adapt)} adaptation pairs ({len(fit_pairs)} fit, {len(select_pairs)} select), "
        f"{len(test)} test pairs"
    )
    for route in args.routes:
        for seed in [0] if route == "least_squares" else args.seeds:
            target = args.out / f"{route}_seed{seed}.json"
            if target.is_file():
                print(route, seed, "done already")
                continue
            started = time.perf_counter()
            start_seed = seed if args.checkpoint_seed is None else args.checkpoint_seed
            checkpoint = args.table / args.configuration / f"seed{start_seed}" / "checkpoints" / "best.ckpt"
            record: dict = {"route": route, "seed": seed, "checkpoint_seed": start_seed}
            if route == "least_squares":
                task = _task(
                    {
                        **table,
                        "configurations": [
                            {
                                "name": "ls",
                                "network": "least_squares",
                                "network_kwargs": {"sample_stride": 1, "tolerance": 1e-10},
                            }
                        ],
                    },
                    "ls",
                    None,
                    "huber",
                )
            elif not (checkpoint.parents[1] / "done.json").is_file() or not checkpoint.is_file():
                print(route, seed, f"the table's run {checkpoint.parents[1]} is not finished: skipped")
                continue
            elif route == "synthetic":
                task = _task(table, args.configuration, checkpoint, table["protocol"]["loss"])
            elif route == "hybrid":
                prior_path = args.out / f"hybrid_prior_checkpoint{start_seed}.json"
                task, calibration = _hybrid(table, args.configuration, checkpoint, prior_path, start_seed)
                record["prior"] = {"sigma": calibration.sigma, "weight": calibration.weight}
            elif args.checkpoint_from is not None:  # a model adapted by another run of this script
                adapted = args.checkpoint_from / f"{route}_seed{seed}.pt"
                if not adapted.is_file():
                    print(route, seed, f"no adapted model {adapted}: skipped")
                    continue
                task = _task(table, args.configuration, adapted, table["protocol"]["loss"])
            else:
                start = checkpoint
                if route == "both":
                    start = args.out / f"synthesized_seed{seed}.pt"
                    if not start.is_file():
                        print(route, seed, "needs the synthesized route first: skipped")
                        continue
                if route in ("photometric", "both"):
                    task = _task(table, args.configuration, start, "photometric", {"scales": args.scales})
                    select = lambda task=task: _photometric_value(task, select_pairs)  # noqa: E731
                    record["fit"] = _fit(
                        task, fit_pairs, select, args.epochs, args.lr, args.batch_size, seed, "photometric"
                    )
                else:
                    task = _task(table, args.configuration, start, table["protocol"]["loss"])
                    prior = _prior(args.table, args.out)
                    record["motion_prior"] = prior
                    frames = [dict(s) for s in adapt]
                    train = _synthesized(
                        frames, prior, table["benchmark"]["flow"], seed, args.pairs_per_frame
                    )
                    held = _synthesized(frames, prior, table["benchmark"]["flow"], seed + 1000, 1)
                    select = lambda task=task, held=held: _supervised_value(task, held)  # noqa: E731
                    record["fit"] = _fit(
                        task, train, select, args.epochs, args.lr, args.batch_size, seed, "pose"
                    )
            record["test"] = _evaluate(task, test)
            if route not in ("synthetic", "least_squares", "hybrid") and args.checkpoint_from is None:
                torch.save({"state_dict": task.state_dict()}, args.out / f"{route}_seed{seed}.pt")
            from movo.nn import PhotometricLoss

            task.photometric = PhotometricLoss()  # the reported loss: single scale, whatever the fit used
            if adapt:
                record["adapt_photometric_loss"] = _photometric_value(task, select_pairs)
            record["wall_time_s"] = time.perf_counter() - started
            target.write_text(json.dumps(record, indent=2))
            print(route, seed, json.dumps(record["test"]), f"{record['wall_time_s']:.0f} s", flush=True)
    _summary(args.out)


def _summary(out: Path) -> None:
    import numpy as np

    rows: dict[str, list[dict]] = {}
    for path in sorted(out.glob("*_seed*.json")):
        record = json.loads(path.read_text())
        rows.setdefault(record["route"], []).append(record)
    print(
        "| route | seeds | ATE (m) | RPE_t (m) | RPE_r (deg) | photometric loss, selection pairs | wall (s) |"
    )
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for route in ("synthetic", "photometric", "synthesized", "both", "least_squares", "hybrid"):
        if route not in rows:
            continue
        records = rows[route]

        def cell(key, records=records):
            values = np.array([r["test"][key] for r in records])
            return f"{values.mean():.4f} ± {values.std(ddof=1) if len(values) > 1 else 0.0:.4f}"

        photometric = [r.get("adapt_photometric_loss", math.nan) for r in records]
        wall = sum(r["wall_time_s"] for r in records)
        print(
            f"| {route} | {','.join(str(r['seed']) for r in records)} | {cell('ate')} | {cell('rpe_t')} | "
            f"{cell('rpe_r')} | {np.mean(photometric):.4f} | {wall:.0f} |"
        )


if __name__ == "__main__":
    main()
