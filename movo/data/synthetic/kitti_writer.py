"""Synthetic sequences written in the KITTI odometry layout, with depth and flow files.

:func:`write_kitti` turns a :class:`~movo.data.SyntheticDataset` into folders that
:class:`movo.data.KittiOdometry` reads, so that the file-based pipeline (``movo prepare``, the readers,
the cache) can be exercised on data with exact ground truth.
"""

from __future__ import annotations

import io
import math
import os
import shutil
from collections.abc import Iterable
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch
from PIL import Image
from tqdm import tqdm

from movo._atomic import atomic_write

if TYPE_CHECKING:
    from movo.data.synthetic.dataset import SyntheticDataset

__all__ = ["write_kitti"]

# what write_kitti uses of a SyntheticDataset
_DATASET_API = ("sequences", "camera_matrix", "num_frames", "make_sample", "timestamps", "trajectory")


def _atomic_write(path: Path, data: bytes) -> None:
    atomic_write(path, lambda handle: handle.write(data))


def _npy_bytes(array: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    np.save(buffer, array, allow_pickle=False)
    return buffer.getvalue()


def _png_bytes(image: torch.Tensor) -> bytes:
    # one rounding to the nearest level (adding 0.5 then truncating rounds twice in float32)
    rgb = torch.round(image.permute(1, 2, 0) * 255.0).clamp(0, 255).to(torch.uint8).numpy()
    buffer = io.BytesIO()
    Image.fromarray(rgb, mode="RGB").save(buffer, format="PNG")
    return buffer.getvalue()


def write_kitti(
    root: str | os.PathLike,
    dataset: SyntheticDataset,
    sequences: Iterable[str] | None = None,
    *,
    overwrite: bool = False,
    progress: bool = False,
) -> list[Path]:
    """Write sequences of a synthetic dataset in the KITTI odometry layout, with depth and flow files.

    Layout (what :class:`movo.data.KittiOdometry` reads)::

        <root>/sequences/<seq>/image_2/<frame:06d>.png   8-bit RGB
        <root>/sequences/<seq>/calib.txt                 P0: .. P3: 12 numbers each, all [K | 0]
        <root>/sequences/<seq>/times.txt                 one timestamp (s) per frame
        <root>/poses/<seq>.txt                           12 numbers of T_w_c per frame (first = identity)
        <root>/sequences/<seq>/depth_2/<frame:06d>.npy   float32 (H, W) metric z-depth, 0 = unknown
        <root>/sequences/<seq>/flow_2/<frame:06d>.npy    float32 (2, H, W) flow frame -> frame + 1,
                                                         NaN where not valid; none for the last frame

    Images, depth and flow are what the dataset yields (its noise, holes, brightness and estimator
    included) for the pairs (t, t + 1), whatever the dataset's ``stride``. There is a single camera: the
    four projection matrices are equal (no stereo baseline). Every file is written to a temporary name in
    its folder, then renamed.

    Args:
        root: output folder (created).
        dataset: the dataset to write: a :class:`~movo.data.SyntheticDataset` (or an object with
            the same ``sequences``, ``camera_matrix``, ``num_frames``, ``make_sample``, ``timestamps`` and
            ``trajectory``).
        sequences: names to write; default all of ``dataset.sequences``.
        overwrite: replace existing sequence folders instead of raising.
        progress: show a tqdm progress bar.

    Returns:
        The sequence folders written.

    Raises:
        FileExistsError: a sequence folder exists and ``overwrite`` is False.
        KeyError: an unknown sequence name.
    """
    if not all(hasattr(dataset, name) for name in _DATASET_API):
        raise TypeError(f"dataset must be a SyntheticDataset, got {type(dataset).__name__}")
    root = Path(root)
    names = list(dataset.sequences if sequences is None else sequences)
    for name in names:
        if name not in dataset.sequences:
            raise KeyError(f"unknown sequence {name!r}; this dataset has {dataset.sequences}")
        folder = root / "sequences" / name
        if folder.exists() and not overwrite:
            raise FileExistsError(f"{folder} exists; pass overwrite=True to replace it")
    K = dataset.camera_matrix.double().numpy()
    P = np.concatenate([K, np.zeros((3, 1))], axis=1).reshape(-1)
    calib = "".join(f"P{i}: " + " ".join(f"{v:.12e}" for v in P) + "\n" for i in range(4))
    written = []
    iterator: Iterable[str] = names
    if progress:
        iterator = tqdm(names, desc="write_kitti", unit="seq")
    for name in iterator:
        folder = root / "sequences" / name
        if folder.exists():  # overwrite=True (checked above): no stale frames of an older, longer sequence
            shutil.rmtree(folder)
        for sub in ("image_2", "depth_2", "flow_2"):
            (folder / sub).mkdir(parents=True, exist_ok=True)
        (root / "poses").mkdir(parents=True, exist_ok=True)
        n = dataset.num_frames(name)
        for t in range(n):
            if t + 1 < n:
                sample = dataset.make_sample(name, t, t + 1)
                flow = torch.where(sample["valid"], sample["flow"], torch.tensor(math.nan)).numpy()
                _atomic_write(folder / "flow_2" / f"{t:06d}.npy", _npy_bytes(flow.astype(np.float32)))
                image, depth = sample["image"], sample["depth"]
            else:
                sample = dataset.make_sample(name, t - 1, t)
                image, depth = sample["image_next"], sample["depth_next"]
            _atomic_write(folder / "image_2" / f"{t:06d}.png", _png_bytes(image))
            _atomic_write(
                folder / "depth_2" / f"{t:06d}.npy", _npy_bytes(depth[0].numpy().astype(np.float32))
            )
        _atomic_write(folder / "calib.txt", calib.encode())
        times = "".join(f"{s:.6e}\n" for s in dataset.timestamps(name))
        _atomic_write(folder / "times.txt", times.encode())
        poses = dataset.trajectory(name)[:, :3, :].reshape(n, 12)
        _atomic_write(
            root / "poses" / f"{name}.txt",
            "".join(" ".join(f"{v:.12e}" for v in row) + "\n" for row in poses).encode(),
        )
        written.append(folder)
    return written
