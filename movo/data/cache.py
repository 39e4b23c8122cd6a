"""Precomputed flow and depth (the ``movo prepare`` cache) and the dataset that reads them back.

Layout of a cache folder::

    metadata.json                                  dataset, its options, image size, pair sampling,
                                                   flow estimator and depth source with their parameters
    <sequence>/flow/<frame:06d>_<frame_next:06d>.npy   float32 (2, H, W) forward flow, NaN = invalid
    <sequence>/depth/<frame:06d>.npy                   float32 (H, W) z-depth, 0 = unknown

(the ``.npy`` conventions of the KITTI-layout extras; ``<sequence>`` is the sequence name with ``/``
written as ``__`` and ``.`` as ``_root``). Every file is written atomically, so a file that exists is
complete and a killed run resumes where it stopped; the hidden temporary file a killed run was writing
(``.<name>.<8 random characters>.tmp``, :func:`movo.data.io.atomic_write`) is removed by the next run.
"""

from __future__ import annotations

import os
import re
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import Dataset

from movo.data.factory import sequence_source
from movo.data.io import read_json, read_npy, write_npy
from movo.sample import valid_pixels

__all__ = ["CACHE_FORMAT", "CacheLayout", "CachedDataset", "open_cache"]

#: version of the cache layout, recorded in ``metadata.json``.
CACHE_FORMAT = 1
#: the temporary name :func:`movo._atomic.atomic_write` gives a cache file while writing it
#: (``tempfile.mkstemp(prefix=".<name>.", suffix=".tmp")``: 8 characters of ``[a-z0-9_]``).
_TEMPORARY_NAME = re.compile(r"\.(metadata\.json|\d{6}(_\d{6})?\.npy)\.[a-z0-9_]{8}\.tmp")


class CacheLayout:
    """File names of a cache folder."""

    def __init__(self, root: str | os.PathLike) -> None:
        self.root = Path(root)

    @property
    def metadata(self) -> Path:
        return self.root / "metadata.json"

    @staticmethod
    def folder_name(sequence: str) -> str:
        return "_root" if sequence in ("", ".") else sequence.replace("/", "__")

    def flow(self, sequence: str, frame: int, frame_next: int) -> Path:
        return self.root / self.folder_name(sequence) / "flow" / f"{frame:06d}_{frame_next:06d}.npy"

    def depth(self, sequence: str, frame: int) -> Path:
        return self.root / self.folder_name(sequence) / "depth" / f"{frame:06d}.npy"

    def write_flow(self, sequence: str, frame: int, frame_next: int, flow: torch.Tensor, valid=None) -> None:
        flow = flow.detach().float().cpu().clone()
        invalid = ~torch.isfinite(flow).all(dim=0)
        if valid is not None:
            invalid |= ~valid.reshape(flow.shape[-2:]).cpu()
        flow[:, invalid] = float("nan")
        write_npy(self.flow(sequence, frame, frame_next), flow.numpy())

    def write_depth(self, sequence: str, frame: int, depth: torch.Tensor) -> None:
        write_npy(self.depth(sequence, frame), depth.detach().float().cpu().reshape(depth.shape[-2:]).numpy())

    def remove_temporary_files(self, targets: set[Path] | None = None) -> list[Path]:
        """Delete the temporary files a killed writer left (nothing else), and return their paths.

        Only movo's own names are touched, and only where the cache writes: ``.metadata.json.*.tmp`` in
        the root, ``.<frame>[_<frame>].npy.*.tmp`` in ``<sequence>/flow`` and ``<sequence>/depth``. Two
        writers must not fill the same files at the same time (the one starting would delete the
        other's file in progress): writers of disjoint parts (``movo prepare --shard``) pass ``targets``.

        Args:
            targets: remove only the temporary files of these final paths (default: all).
        """
        if not self.root.is_dir():
            return []
        folders = [self.root, *self.root.glob("*/flow"), *self.root.glob("*/depth")]
        removed = []
        for folder in folders:
            for path in folder.glob(".*.tmp"):
                if path.is_file() and not path.is_symlink() and _TEMPORARY_NAME.fullmatch(path.name):
                    # ``.<name>.<8 characters>.tmp`` is the temporary file of ``<name>``.
                    if targets is not None and path.with_name(path.name[1:-13]) not in targets:
                        continue
                    path.unlink()
                    removed.append(path)
        return sorted(removed)


class CachedDataset(Dataset):
    """A frame-pair dataset whose ``flow`` (and ``depth``) come from a ``movo prepare`` cache.

    **Convention:** ``flow`` and ``valid`` follow ``movo.sample.valid_pixels`` (as the uncached
    dataset's): finite cached flow and, when the sample has them, the dataset's own ``valid`` (the
    synthetic generator's occlusion mask) and measured depth; the flow is 0 where it is invalid (NaN in
    the cache or masked by the dataset) and kept where only depth is unknown. Cached depth replaces ``depth``
    and ``depth_next``. Everything else comes from ``dataset``. A pair missing from the cache raises an error
    naming the file (run ``movo prepare`` again: it resumes).

    Args:
        dataset: the dataset the cache was made from (same image size and pairs); build it without its
            own flow estimator and, for stereo depth, without depth, to avoid recomputing them.
        cache: the cache folder.

    Example:
        >>> ds = open_cache("cache/kitti_dis")  # doctest: +SKIP
        >>> ds[0]["flow"].shape  # doctest: +SKIP
        torch.Size([2, 96, 320])
    """

    def __init__(self, dataset: Any, cache: str | os.PathLike) -> None:
        super().__init__()
        self.dataset = dataset
        self.layout = CacheLayout(cache)
        self.metadata = read_json(self.layout.metadata)
        if self.metadata.get("format") != CACHE_FORMAT:
            raise ValueError(
                f"{self.layout.metadata}: cache format {self.metadata.get('format')!r}, "
                f"this movo reads format {CACHE_FORMAT}"
            )
        self.has_flow = self.metadata.get("flow") is not None
        self.has_depth = self.metadata.get("depth") is not None

    @property
    def sequences(self) -> list[str]:
        return self.dataset.sequences

    @property
    def pairs(self) -> list[tuple[str, int, int]]:
        return self.dataset.pairs

    def trajectory(self, sequence: str) -> np.ndarray:
        return self.dataset.trajectory(sequence)

    def __len__(self) -> int:
        return len(self.dataset)

    def __getattr__(self, name: str) -> Any:
        if name in ("dataset", "layout", "metadata"):
            raise AttributeError(name)
        return getattr(self.dataset, name)

    def __getitem__(self, index: int) -> dict[str, Any]:
        sample = dict(self.dataset[index])
        sequence, frame, frame_next = self.dataset.pairs[index]
        size = tuple(sample["image"].shape[-2:])
        if self.has_depth:
            for key, f in (("depth", frame), ("depth_next", frame_next)):
                path = self.layout.depth(sequence, f)
                if not path.is_file():
                    raise FileNotFoundError(f"depth of ({sequence!r}, {f}) not in the cache: {path}")
                depth = read_npy(path)
                if depth.shape != size:
                    raise ValueError(f"{path}: cached depth {depth.shape} but images of size {size}")
                sample[key] = torch.from_numpy(np.nan_to_num(depth.astype(np.float32)))[None].clamp_min(0.0)
        if self.has_flow:
            path = self.layout.flow(sequence, frame, frame_next)
            if not path.is_file():
                raise FileNotFoundError(
                    f"pair ({sequence!r}, {frame}, {frame_next}) not in the cache: {path}"
                )
            flow = torch.from_numpy(read_npy(path).astype(np.float32))
            if tuple(flow.shape) != (2, *size):
                raise ValueError(f"{path}: cached flow {tuple(flow.shape)} but images of size {size}")
            # the dataset's own ``valid`` is e.g. the synthetic generator's occlusion mask
            sample["flow"], sample["valid"] = valid_pixels(flow, sample.get("depth"), sample.get("valid"))
        return sample


def open_cache(cache: str | os.PathLike, root: str | os.PathLike | None = None) -> CachedDataset:
    """Rebuild the dataset a cache was made from (its metadata) and read flow/depth from the cache.

    Args:
        cache: the cache folder.
        root: the dataset folder when it moved since ``movo prepare`` (default: the recorded one).
    """
    metadata = read_json(CacheLayout(cache).metadata)
    options = dict(metadata["dataset_options"])
    if root is not None:
        options["root"] = str(root)
    uses_cache_depth = metadata.get("depth") is not None
    dataset = sequence_source(metadata["dataset"], options, depth=None if uses_cache_depth else "auto")
    return CachedDataset(dataset, cache)
