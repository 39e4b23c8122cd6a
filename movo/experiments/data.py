"""The frame pairs of a benchmark, rendered and run through the flow estimator once, then kept on disk.

:func:`prepare_benchmark` renders every pair of the train / val / test splits of a table's benchmark with
:class:`movo.data.SyntheticDataset` (fixed sequence seeds, depth noise and holes, moving objects,
brightness changes), runs the table's flow estimator on the rendered RGB (the estimator runs once per pair,
as with ``movo prepare``) and writes one file per sequence, ``<folder>/<split>/<sequence>.pt``, plus a
``metadata.json`` recording the settings and the estimator's error against the exact flow. A killed
preparation resumes at the first missing sequence; a folder made with other settings is refused.
:class:`PackedDataset` reads a split back into memory, in the sample schema of docs/conventions.md.

**Data version:** the settings record ``render_version``, the version of the rendered pixels
(:data:`movo.data.RENDER_VERSION`, bumped by every renderer change that changes a rendered value), so a
folder rendered by another renderer version is refused like one made with other settings. A folder
prepared before the version was recorded has no ``render_version``: its version is unknown, so it is
refused too (never taken for the current version), and tables aggregated from it say "unrecorded"
(:func:`recorded_render_version`).
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import Dataset

from movo._atomic import atomic_path, write_text_atomic
from movo.data import RENDER_VERSION, SyntheticDataset, build_flow_estimator
from movo.sample import valid_pixels

__all__ = ["PACK_FORMAT", "PackedDataset", "prepare_benchmark", "realistic_valid", "recorded_render_version"]

#: version of the packed layout, recorded in ``metadata.json``.
PACK_FORMAT = 1
_SPLITS = ("train", "val", "test")
_FLOAT_KEYS = ("depth", "depth_next", "flow", "camera_matrix", "T_rel", "pose")


def realistic_valid(flow: torch.Tensor, depth: torch.Tensor) -> torch.Tensor:
    """What a real pipeline knows about a pixel: ``movo.sample.valid_pixels``, target inside the image.

    **Convention:** the generator's own ``valid`` uses the exact geometry (occlusions seen from the next
    frame's true depth), which an estimator-based pipeline does not have; experiments use this mask
    instead, so neither the networks nor the least-squares solver are told where the flow is wrong.

    Args:
        flow: (B, 2, H, W) estimated flow in pixels.
        depth: (B, 1, H, W) measured depth, 0 = unknown.

    Returns:
        (B, 1, H, W) bool.

    Example:
        >>> flow = torch.zeros(1, 2, 2, 3); flow[0, 0, :, 2] = 1.0  # last column leaves the image
        >>> realistic_valid(flow, torch.ones(1, 1, 2, 3))[0, 0].tolist()
        [[True, True, False], [True, True, False]]
    """
    height, width = flow.shape[-2:]
    v, u = torch.meshgrid(
        torch.arange(height, dtype=flow.dtype), torch.arange(width, dtype=flow.dtype), indexing="ij"
    )
    u_next = u + flow[:, 0]
    v_next = v + flow[:, 1]
    inside = (u_next >= 0) & (u_next <= width - 1) & (v_next >= 0) & (v_next <= height - 1)
    _, valid = valid_pixels(flow, depth)  # finite flow and measured depth, movo's valid-pixel rule
    return valid & inside[:, None]


def _dataset_options(benchmark: Mapping[str, Any], split: str) -> dict[str, Any]:
    entry = benchmark["splits"][split]
    return {
        "scene": benchmark["scene"],
        "num_sequences": int(entry["num_sequences"]),
        "sequence_length": int(benchmark["sequence_length"]),
        "image_size": tuple(benchmark["image_size"]),
        "seed": int(entry["seed"]),
        "stride": int(benchmark["stride"]),
        "step": int(benchmark["step"]),
        "depth_noise": float(benchmark["depth_noise"]),
        "depth_holes": float(benchmark["depth_holes"]),
        "moving_objects": int(benchmark["moving_objects"]),
        "brightness": float(benchmark["brightness"]),
        # only where set: the settings (and so the caches) of the tables without them stay as they were
        **{key: float(benchmark[key]) for key in ("white_balance", "motion_blur") if benchmark.get(key)},
    }


def _settings(benchmark: Mapping[str, Any], estimator: Any) -> dict[str, Any]:
    settings = {
        "format": PACK_FORMAT,
        "render_version": RENDER_VERSION,
        "splits": {split: _dataset_options(benchmark, split) for split in _SPLITS},
        "flow": estimator.config()
        if hasattr(estimator, "config")
        else {"name": benchmark["flow"]["estimator"]},
    }
    return json.loads(json.dumps(settings))  # tuples -> lists, as they read back


def _write_atomic(path: Path, write) -> None:
    with atomic_path(path, suffix=".tmp") as tmp:
        write(tmp)


def write_json_atomic(path: str | os.PathLike, value: Any) -> None:
    """Write ``value`` as indented JSON under a temporary name in the same folder, then rename it."""
    write_text_atomic(path, json.dumps(value, indent=2, sort_keys=True, allow_nan=True) + "\n")


def check_prepared(folder: Path, settings: dict[str, Any], what: str) -> dict[str, Any] | None:
    """The metadata of a prepared ``folder`` if it was made with ``settings``; ``None`` if it has none.

    Raises:
        ValueError: ``folder`` holds ``what`` made with other settings.
    """
    metadata_path = folder / "metadata.json"
    if not metadata_path.is_file():
        return None
    existing = json.loads(metadata_path.read_text())
    if existing.get("settings") != settings:
        raise ValueError(
            f"{folder} holds {what} made with other settings ({existing.get('settings')!r}, "
            f"asked {settings!r}); use another --out folder or delete that one"
        )
    return existing


def recorded_render_version(folder: str | os.PathLike) -> int | None:
    """The renderer version a prepared data folder records; ``None`` when it records none.

    ``None`` means the folder was prepared before data versions were recorded (or is not prepared): its
    pixels may come from any renderer version.

    Raises:
        FileNotFoundError: ``folder`` has no ``metadata.json``.

    Example:
        >>> import tempfile
        >>> folder = Path(tempfile.mkdtemp())
        >>> write_json_atomic(folder / "metadata.json", {"settings": {"render_version": 1}})
        >>> recorded_render_version(folder)
        1
        >>> write_json_atomic(folder / "metadata.json", {"settings": {"format": 1}})  # an older folder
        >>> recorded_render_version(folder) is None
        True
    """
    path = Path(folder) / "metadata.json"
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no prepared data here")
    return json.loads(path.read_text()).get("settings", {}).get("render_version")


def _check_render_version(folder: Path) -> None:
    """Refuse a prepared folder whose pixels come from another (or an unrecorded) renderer version."""
    if not (folder / "metadata.json").is_file():
        return
    version = recorded_render_version(folder)
    if version != RENDER_VERSION:
        recorded = (
            "records no renderer version (prepared before data versions were recorded)"
            if version is None
            else f"was rendered by renderer version {version}"
        )
        raise ValueError(
            f"{folder} {recorded}; this movo renders version {RENDER_VERSION}, and numbers of differently "
            "rendered data must not be mixed: use another --out folder or delete that one"
        )


def prepare_benchmark(
    benchmark: Mapping[str, Any], folder: str | os.PathLike, progress: bool = False
) -> dict[str, Any]:
    """Render, estimate flow and pack every split of ``benchmark`` into ``folder`` (resumable).

    Args:
        benchmark: a table's ``benchmark`` section (:attr:`movo.experiments.TableSpec.benchmark`).
        folder: the output folder (``<out>/data`` of a table run).
        progress: print one line per sequence.

    Returns:
        The metadata: settings plus, per split, the number of pairs and the estimator's end-point error
        against the exact flow (median and mean over valid pixels, px).

    Raises:
        ValueError: ``folder`` holds data made with other settings or by another renderer version (or by
            an unrecorded one: see the module docstring).
    """
    folder = Path(folder)
    _check_render_version(folder)
    estimator = build_flow_estimator(benchmark["flow"]["estimator"], **benchmark["flow"]["params"])
    settings = _settings(benchmark, estimator)
    metadata_path = folder / "metadata.json"
    existing = check_prepared(folder, settings, "benchmark data")
    if existing is None:
        write_json_atomic(metadata_path, {"settings": settings, "complete": False})
    elif existing.get("complete"):
        return existing
    summary: dict[str, Any] = {}
    for split in _SPLITS:
        options = _dataset_options(benchmark, split)
        dataset = SyntheticDataset(**options)
        errors: list[np.ndarray] = []
        for sequence in dataset.sequences:
            path = folder / split / f"{sequence}.pt"
            if path.is_file():
                errors.append(torch.load(path, weights_only=True)["epe"].numpy())
                continue
            packed = _pack_sequence(dataset, sequence, estimator)
            errors.append(packed["epe"].numpy())
            _write_atomic(path, lambda tmp, packed=packed: torch.save(packed, tmp))
            if progress:
                print(f"movo experiment: data {split}/{sequence}: {len(packed['frame'])} pairs", flush=True)
        epe = np.concatenate(errors) if errors else np.zeros(0)
        summary[split] = {
            "sequences": list(dataset.sequences),
            "pairs": len(dataset),
            "flow_epe_median_px": float(np.median(epe)) if epe.size else math.nan,
            "flow_epe_mean_px": float(np.mean(epe)) if epe.size else math.nan,
        }
    metadata = {"settings": settings, "complete": True, "splits": summary}
    write_json_atomic(metadata_path, metadata)
    return metadata


def _pack_sequence(dataset: Any, sequence: str, estimator: Any) -> dict[str, Any]:
    indices = [i for i, (name, _, _) in enumerate(dataset.pairs) if name == sequence]
    samples = [dataset[i] for i in indices]
    batch = {key: torch.stack([s[key] for s in samples]) for key in ("image", "image_next", *_FLOAT_KEYS)}
    exact_flow = batch["flow"]
    with torch.no_grad():
        flow = estimator(batch["image"], batch["image_next"]).float()
    flow = torch.nan_to_num(flow, nan=0.0, posinf=0.0, neginf=0.0)
    valid = realistic_valid(flow, batch["depth"])
    exact_valid = torch.stack([s["valid"] for s in samples])
    # Estimator error where the exact flow is known (generator's visibility): a figure for the report.
    known = (exact_valid & valid)[:, 0]
    epe = (flow - exact_flow).norm(dim=1)[known]
    return {
        # 8-bit images, as a camera delivers them (the renderer's floats are rounded).
        "image": (batch["image"].clamp(0, 1) * 255).round().to(torch.uint8),
        "image_next": (batch["image_next"].clamp(0, 1) * 255).round().to(torch.uint8),
        "depth": batch["depth"].float(),
        "depth_next": batch["depth_next"].float(),
        "flow": flow.float(),
        "valid": valid,
        "camera_matrix": batch["camera_matrix"].float(),
        "T_rel": batch["T_rel"].float(),
        "pose": batch["pose"].float(),
        "frame": torch.tensor([dataset.pairs[i][1] for i in indices], dtype=torch.int64),
        "frame_next": torch.tensor([dataset.pairs[i][2] for i in indices], dtype=torch.int64),
        "trajectory": torch.from_numpy(np.asarray(dataset.trajectory(sequence), dtype=np.float64)),
        "epe": epe.float(),
    }


class PackedDataset(Dataset):
    """One split of a prepared benchmark, in memory, yielding the sample schema of docs/conventions.md.

    **Convention:** ``flow`` is the estimator's flow (not the exact one), ``valid`` is
    :func:`realistic_valid`, ``depth`` carries the benchmark's noise and holes, images are the 8-bit
    renders as floats in [0, 1]. ``sequences``, ``pairs`` and ``trajectory(sequence)`` (ground-truth
    ``T_w_c`` of every frame, float64) as for every ``movo.data`` dataset.

    Args:
        folder: the prepared folder (``prepare_benchmark``'s ``folder``).
        split: "train", "val" or "test".
    """

    def __init__(self, folder: str | os.PathLike, split: str) -> None:
        super().__init__()
        if split not in _SPLITS:
            raise ValueError(f"split must be one of {_SPLITS}, got {split!r}")
        root = Path(folder) / split
        files = sorted(root.glob("*.pt"))
        if not files:
            raise FileNotFoundError(f"no prepared sequences in {root}: run the table (it prepares its data)")
        self.sequences: list[str] = [f.stem for f in files]
        self._parts = [torch.load(f, weights_only=True) for f in files]
        self._index: list[tuple[int, int]] = [
            (p, i) for p, part in enumerate(self._parts) for i in range(len(part["frame"]))
        ]
        self.pairs: list[tuple[str, int, int]] = [
            (name, int(f), int(g))
            for name, part in zip(self.sequences, self._parts, strict=True)
            for f, g in zip(part["frame"], part["frame_next"], strict=True)
        ]

    def trajectory(self, sequence: str) -> np.ndarray:
        return self._parts[self.sequences.index(sequence)]["trajectory"].numpy()

    def __len__(self) -> int:
        return len(self._index)

    def __getitem__(self, index: int) -> dict[str, Any]:
        part_index, i = self._index[index]
        part = self._parts[part_index]
        sample: dict[str, Any] = {key: part[key][i] for key in _FLOAT_KEYS}
        sample["image"] = part["image"][i].float() / 255.0
        sample["image_next"] = part["image_next"][i].float() / 255.0
        sample["valid"] = part["valid"][i]
        sample["sequence"] = self.sequences[part_index]
        sample["frame"] = int(part["frame"][i])
        return sample
