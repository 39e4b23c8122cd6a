"""The trained runs of a table evaluated on real frames: KITTI odometry and TUM RGB-D excerpts.

``movo experiment real TABLE --dataset kitti --root PATH`` takes every finished run of a table, loads its
checkpoint (the one its test numbers came from) and runs it, unchanged, on real frame pairs prepared the
way the table prepares its synthetic ones:

- the reader's frames at their native size (KITTI: :class:`movo.data.KittiOdometry`, left grey camera,
  depth from StereoSGBM on the native stereo pair; TUM: :class:`movo.data.TumRgbd`, Kinect depth),
- resized to the table's ``image_size`` (:func:`movo.sample.resize_image`, nearest-neighbour depth,
  :func:`movo.geometry.resize_camera_matrix`), grey images repeated to three channels and every image
  rounded to 8 bits as the synthetic renders are,
- the table's flow estimator run on the resized images, and the validity mask a real pipeline knows
  (:func:`movo.experiments.data.realistic_valid`), with the table's ``stride`` and ``step``.

The packed pairs go to ``<out>/real_<dataset>/data/test/<sequence>.pt`` (the layout of
:mod:`movo.experiments.data`, so :class:`~movo.experiments.data.PackedDataset` reads them), each run's
numbers to ``<run>/real_<dataset>/metrics.json`` with its trajectories beside them, and the table over
runs to ``<out>/real_<dataset>/table.md``. A run evaluated already (same checkpoint, same data) is skipped.

**Caveats** (they go with every number): the networks never saw real images (synthetic-to-real gap), the
real intrinsics differ from the synthetic ones where the reader's camera does (TUM: fx / W = 0.81 against
the indoor scenes' 0.55), and the excerpts are short (KITTI 01 frames 0-50: 50 pairs over 52 m, shorter
than KITTI's shortest 100 m segment, so t_rel / r_rel are undefined there and the table shows RPE instead;
TUM fr1/desk: 9 frames, i.e. 4 pairs (t, t+2)).
"""

from __future__ import annotations

import json
import math
import os
import time
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from movo._atomic import atomic_path, write_text_atomic
from movo._json import json_safe
from movo.data import KittiOdometry, TumRgbd, build_flow_estimator
from movo.experiments.aggregate import data_version, format_per_seed_table, format_table, plot_representative
from movo.experiments.data import check_prepared, realistic_valid, write_json_atomic
from movo.experiments.runner import ExperimentDataModule, build_task, test_and_predict
from movo.experiments.spec import RunSpec, TableSpec
from movo.geometry import resize_camera_matrix, rigid_flow
from movo.lightning.callbacks import PredictionWriter, TrajectoryMetrics
from movo.lightning.trainer import build_trainer
from movo.sample import resize_depth, resize_image

__all__ = ["REAL_DATASETS", "evaluate_real", "evaluate_run_real", "prepare_real", "write_real_table"]

#: datasets ``movo experiment real`` reads, with the reader each uses.
REAL_DATASETS = {
    "kitti": "movo.data.KittiOdometry (camera 0, depth from StereoSGBM at the native size)",
    "tum": "movo.data.TumRgbd (Kinect depth, freiburg intrinsics from the folder name)",
}
#: version of the real-data pack, recorded in its metadata.
REAL_FORMAT = 1


def _reader(dataset: str, root: Path, stride: int, step: int):
    if dataset == "kitti":
        return KittiOdometry(root, camera=0, depth="stereo", stride=stride, step=step)
    if dataset == "tum":
        with warnings.catch_warnings():
            # excerpts list frames whose files are not shipped; the reader uses the ones that exist
            warnings.simplefilter("ignore", UserWarning)
            return TumRgbd(root, stride=stride, step=step)
    raise ValueError(f"dataset must be one of {sorted(REAL_DATASETS)}, got {dataset!r}")


def _settings(dataset: str, root: Path, benchmark: dict[str, Any], estimator: Any) -> dict[str, Any]:
    settings = {
        "format": REAL_FORMAT,
        "dataset": dataset,
        "root": str(root.resolve()),
        "image_size": list(benchmark["image_size"]),
        "stride": int(benchmark["stride"]),
        "step": int(benchmark["step"]),
        "flow": estimator.config() if hasattr(estimator, "config") else dict(benchmark["flow"]),
    }
    return json.loads(json.dumps(settings))


def prepare_real(
    dataset: str,
    root: str | os.PathLike,
    benchmark: dict[str, Any],
    folder: str | os.PathLike,
    log: Callable[[str], None] = print,
) -> dict[str, Any]:
    """Pack the real frame pairs of ``root`` for a table's ``benchmark`` into ``folder`` (see module doc).

    Args:
        dataset: "kitti" or "tum".
        root: the dataset folder (a KITTI sequence folder or ``sequences/`` root; a TUM sequence folder).
        benchmark: the table's ``benchmark`` section (``image_size``, ``stride``, ``step``, ``flow``).
        folder: output folder; ``test/<sequence>.pt`` and ``metadata.json`` are written there.
        log: where one-line messages go.

    Returns:
        The metadata: settings, sequences, pair counts and, per sequence, the median end-point error of
        the estimated flow against the rigid flow of the measured depth and the ground-truth pose (a
        check of the inputs, not an error of the estimator alone: depth errors and moving objects count).

    Raises:
        FileNotFoundError: ``root`` does not exist (or lacks the reader's files).
        ValueError: ``folder`` holds data prepared with other settings.
    """
    root, folder = Path(root), Path(folder)
    if not root.exists():
        raise FileNotFoundError(f"--root {root}: no such folder")
    estimator = build_flow_estimator(benchmark["flow"]["estimator"], **benchmark["flow"]["params"])
    settings = _settings(dataset, root, benchmark, estimator)
    metadata_path = folder / "metadata.json"
    existing = check_prepared(folder, settings, "real data")
    if existing is not None and existing.get("complete"):
        return existing
    reader = _reader(dataset, root, int(benchmark["stride"]), int(benchmark["step"]))
    size = tuple(int(s) for s in benchmark["image_size"])
    summary: dict[str, Any] = {}
    for sequence in reader.sequences:
        indices = [i for i, (name, _, _) in enumerate(reader.pairs) if name == sequence]
        samples = [reader[i] for i in indices]
        native = samples[0]["image"].shape[-2:]

        def image(x: torch.Tensor) -> torch.Tensor:
            x = resize_image(x, size)
            x = x.expand(3, -1, -1) if x.shape[0] == 1 else x
            return (x.clamp(0, 1) * 255).round() / 255  # 8 bits, as the synthetic renders

        images = torch.stack([image(s["image"]) for s in samples])
        images_next = torch.stack([image(s["image_next"]) for s in samples])
        depth = torch.stack([resize_depth(s["depth"].float(), size) for s in samples])
        depth_next = torch.stack([resize_depth(s["depth_next"].float(), size) for s in samples])
        camera_matrix = resize_camera_matrix(
            samples[0]["camera_matrix"].double(), size[1] / native[1], size[0] / native[0]
        ).float()
        camera_matrix = camera_matrix.expand(len(samples), 3, 3).contiguous()
        T_rel = torch.stack([s["T_rel"] for s in samples]).float()
        with torch.no_grad():
            flow = estimator(images, images_next).float()
        flow = torch.nan_to_num(flow, nan=0.0, posinf=0.0, neginf=0.0)
        valid = realistic_valid(flow, depth)
        rigid, inside = rigid_flow(depth.double(), T_rel.double(), camera_matrix.double())
        check = (valid & inside)[:, 0]
        epe = (flow.double() - rigid).norm(dim=1)[check].float()
        packed = {
            "image": (images * 255).round().to(torch.uint8),
            "image_next": (images_next * 255).round().to(torch.uint8),
            "depth": depth,
            "depth_next": depth_next,
            "flow": flow,
            "valid": valid,
            "camera_matrix": camera_matrix,
            "T_rel": T_rel,
            "pose": torch.stack([s["pose"] for s in samples]).float(),
            "frame": torch.tensor([reader.pairs[i][1] for i in indices], dtype=torch.int64),
            "frame_next": torch.tensor([reader.pairs[i][2] for i in indices], dtype=torch.int64),
            "trajectory": torch.from_numpy(np.asarray(reader.trajectory(sequence), dtype=np.float64)),
            "epe": epe,
        }
        with atomic_path(folder / "test" / f"{sequence}.pt", suffix=".tmp") as tmp:
            torch.save(packed, tmp)
        summary[sequence] = {
            "pairs": len(samples),
            "native_size": list(native),
            "valid_fraction": float(valid.float().mean()),
            "flow_vs_rigid_epe_median_px": float(epe.median()) if epe.numel() else math.nan,
            "depth_measured_fraction": float((depth > 0).float().mean()),
        }
        log(
            f"movo experiment: real {dataset} {sequence}: {len(samples)} pairs at {size[0]}x{size[1]}, "
            f"flow vs GT rigid flow median {summary[sequence]['flow_vs_rigid_epe_median_px']:.3g} px"
        )
    metadata = {"settings": settings, "complete": True, "sequences": summary}
    write_json_atomic(metadata_path, metadata)
    return metadata


def _checkpoint(run: RunSpec, out: Path) -> Path | None:
    folder = run.folder(out) / "checkpoints"
    for name in ("best.ckpt", "last.ckpt"):
        if (folder / name).is_file():
            return folder / name
    return None


def evaluate_run_real(
    run: RunSpec,
    out: str | os.PathLike,
    dataset: str,
    data_folder: str | os.PathLike,
    log: Callable[[str], None] = print,
) -> dict[str, Any] | None:
    """Evaluate one finished run on prepared real pairs; ``None`` when the run is not finished.

    Writes ``<run>/real_<dataset>/metrics.json`` (the layout of the run's own ``metrics.json``: ``test``
    with the per-sequence metrics, their mean and the success rate) and the trajectories; a run whose
    file names the same checkpoint and data is skipped.
    """
    out = Path(out)
    folder = run.folder(out)
    if not (folder / "done.json").is_file():
        return None
    target = folder / f"real_{dataset}"
    data_folder = Path(data_folder)
    task = build_task(run)
    ckpt = _checkpoint(run, out) if task.is_trainable else None
    if task.is_trainable and ckpt is None:
        raise FileNotFoundError(f"{folder / 'checkpoints'}: finished run without a checkpoint")
    stamp = {
        "checkpoint": None if ckpt is None else str(ckpt.resolve()),
        "checkpoint_mtime": None if ckpt is None else ckpt.stat().st_mtime,
        "data": json.loads((data_folder / "metadata.json").read_text())["settings"],
    }
    metrics_file = target / "metrics.json"
    if metrics_file.is_file():
        existing = json.loads(metrics_file.read_text())
        if existing.get("source") == stamp:
            log(f"movo experiment: real {dataset}: {run.run_id}: evaluated already, skipped")
            return existing
    started = time.perf_counter()
    metrics = TrajectoryMetrics(stages=("test",), rpe_delta=1)
    trainer = build_trainer(
        target, [metrics, PredictionWriter(output_dir=str(target / "trajectories"), format="kitti")]
    )
    datamodule = ExperimentDataModule(
        data_folder, batch_size=1, eval_batch_size=16, num_workers=0, stride=run.table.benchmark["stride"]
    )
    ckpt_path = None if ckpt is None else str(ckpt)
    test = test_and_predict(
        trainer, task, datamodule, ckpt_path, metrics, target / "trajectories", run.table.protocol
    )
    mean = test["mean"]
    result = json_safe(
        {
            "run": run.run_id,
            "dataset": dataset,
            "configuration": run.configuration.name,
            "label": run.configuration.label,
            "seed": run.seed,
            "test": test,
            "training": {"wall_time_s": time.perf_counter() - started},
            "source": stamp,
        }
    )
    write_json_atomic(metrics_file, result)
    summary = ", ".join(f"{k}={v:.4g}" for k, v in mean.items() if isinstance(v, float) and math.isfinite(v))
    log(f"movo experiment: real {dataset}: {run.run_id}: {summary}")
    return result


def write_real_table(table: TableSpec, out: str | os.PathLike, dataset: str, plots: bool = True) -> str:
    """``<out>/real_<dataset>/table.md``: mean ± std over seeds of the runs' real-data numbers, and each
    seed's values below (the layout of :func:`movo.experiments.aggregate.write_table`).

    With ``plots``, top views of the sequences (ground truth and seed 0 of the first six methods) go to
    ``<out>/real_<dataset>/plots/``.
    """
    out = Path(out)
    results: dict[str, list[dict[str, Any]]] = {}
    for run in table.runs():
        path = run.folder(out) / f"real_{dataset}" / "metrics.json"
        if path.is_file():
            results.setdefault(run.configuration.name, []).append(json.loads(path.read_text()))
    metadata = json.loads((out / f"real_{dataset}" / "data" / "metadata.json").read_text())
    size = metadata["settings"]["image_size"]
    parts = []
    for sequence, info in metadata["sequences"].items():
        parts.append(
            f"{sequence}: {info['pairs']} pairs (native {info['native_size'][0]}x{info['native_size'][1]}), "
            f"measured depth on {100 * info['depth_measured_fraction']:.0f} % of the pixels, estimated flow "
            "vs the rigid flow of measured depth and GT pose: median "
            f"{info['flow_vs_rigid_epe_median_px']:.3g} px"
        )
    heading = f"### {table.title} models on real {dataset} frames" + (
        f" — profile `{table.profile}`" if table.profile else ""
    )
    line = (
        f"{REAL_DATASETS[dataset]}, resized to {size[0]}x{size[1]}, "
        f"pairs (t, t+{metadata['settings']['stride']}), "
        f"flow {metadata['settings']['flow']}; " + "; ".join(parts) + ". Each trained run's own checkpoint, "
        "no fine-tuning; the last column is the evaluation's wall time. The models were trained on the "
        f"table's synthetic data, data version: {data_version(out / 'data')}."
    )
    metrics = list(dict.fromkeys([*table.protocol["metrics"], "ate", "rpe_t", "rpe_r"]))
    defined = {
        k
        for runs in results.values()
        for r in runs
        for k, v in r["test"]["mean"].items()
        if isinstance(v, float) and math.isfinite(v)
    }
    metrics = [m for m in metrics if m in defined] or metrics  # t_rel / r_rel: undefined below 100 m
    if table.protocol.get("success") is not None:
        metrics.append("success_rate")
    markdown = "\n".join(
        [
            heading,
            "",
            line,
            "",
            format_table(table, results, metrics),
            "",
            "Per seed:",
            "",
            format_per_seed_table(table, results, metrics),
            "",
        ]
    )
    write_text_atomic(out / f"real_{dataset}" / "table.md", markdown)
    if plots:
        plot_representative(
            table, out, subfolder=f"real_{dataset}", title=f"{table.title} models, real {dataset}"
        )
    return markdown


def evaluate_real(
    table: TableSpec,
    out: str | os.PathLike,
    dataset: str,
    root: str | os.PathLike,
    only: Sequence[str] | None = None,
    log: Callable[[str], None] = print,
) -> str:
    """Prepare the real pairs, evaluate every finished (selected) run, write and return the table."""
    if dataset not in REAL_DATASETS:
        raise ValueError(f"dataset must be one of {sorted(REAL_DATASETS)}, got {dataset!r}")
    out = Path(out)
    if not (out / "table.yaml").is_file():
        raise FileNotFoundError(f"{out}: no table output folder here (run the table first)")
    data_folder = out / f"real_{dataset}" / "data"
    prepare_real(dataset, root, table.benchmark, data_folder, log=log)
    evaluated = 0
    for run in table.runs(only):
        if evaluate_run_real(run, out, dataset, data_folder, log=log) is not None:
            evaluated += 1
    if evaluated == 0:
        log(f"movo experiment: real {dataset}: no finished run in {out}")
    return write_real_table(table, out, dataset)
