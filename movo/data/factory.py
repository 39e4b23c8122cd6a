"""Sequence sources by name: the one way to build a reader from a name and JSON-able options.

``movo prepare`` builds its dataset with :func:`sequence_source`, and a cache's ``metadata.json`` records
the same name and options so that :func:`movo.data.open_cache` rebuilds it; the calibration of the hybrid
builds its synthetic validation data with it. The depth of every source is chosen with one vocabulary,
:data:`DEPTHS`, whatever the reader calls it.
"""

from __future__ import annotations

from typing import Any

from movo.data.discoman import Discoman
from movo.data.folder import FrameFolder
from movo.data.kitti import KittiOdometry
from movo.data.synthetic.dataset import SyntheticDataset
from movo.data.tum import TumRgbd

__all__ = ["DATASETS", "DEPTHS", "SOURCE_DEPTHS", "sequence_source"]

#: the source names :func:`sequence_source` knows.
DATASETS = ("kitti", "tum", "discoman", "folder", "synthetic")
#: the depth of a source, one vocabulary for every reader, ``movo prepare``, ``movo odometry`` and the
#: data modules: ``"files"`` (the depth the dataset ships: KITTI ``depth_N/``, TUM's Kinect images,
#: DISCOMAN's depth renders, a frame folder's ``depth/``, the synthetic renderer's exact depth),
#: ``"stereo"`` (SGBM on a rectified stereo pair: KITTI, stereo frame folders), ``None`` (no depth) or
#: ``"auto"`` (the reader's default: files where there are some, else stereo).
DEPTHS = ("auto", "files", "stereo", None)
#: source name -> the depths of :data:`DEPTHS` it has.
SOURCE_DEPTHS: dict[str, tuple[str | None, ...]] = {
    "kitti": DEPTHS,
    "folder": DEPTHS,
    "tum": ("auto", "files", None),
    "discoman": ("auto", "files", None),
    "synthetic": ("auto", "files", None),  # None too: it renders its exact depth all the same
}
_READERS = {"kitti": KittiOdometry, "tum": TumRgbd, "discoman": Discoman, "folder": FrameFolder}


def sequence_source(name: str, options: dict[str, Any], depth: str | None = "auto") -> Any:
    """A dataset of frame pairs by source name, from JSON-able options (as a cache's metadata records them).

    Args:
        name: one of :data:`DATASETS`.
        options: keyword arguments of the reader (``root``, ``image_size``, ``stride``, ...); ``synthetic``
            takes its scene as ``options["scene"]`` (default ``"outdoor"``).
        depth: one of :data:`DEPTHS` that the source has (:data:`SOURCE_DEPTHS`).

    Raises:
        ValueError: an unknown name or depth, or a depth the source does not have (``"stereo"`` for a
            dataset without a stereo pair).

    Example:
        >>> options = {"scene": "indoor", "sequence_length": 3, "image_size": [24, 40]}
        >>> ds = sequence_source("synthetic", options, depth="files")
        >>> type(ds).__name__, len(ds)
        ('SyntheticDataset', 2)
    """
    if name not in DATASETS:
        raise ValueError(f"unknown dataset {name!r}; choose one of {DATASETS}")
    if depth not in DEPTHS:
        raise ValueError(f"depth must be one of {DEPTHS}, got {depth!r}")
    if depth not in SOURCE_DEPTHS[name]:
        raise ValueError(f"depth {depth!r}: the {name} dataset has no stereo pair; use 'files'")
    options = dict(options)
    if options.get("image_size") is not None:
        options["image_size"] = tuple(options["image_size"])
    if name == "synthetic":
        return SyntheticDataset(options.pop("scene", "outdoor"), **options)
    return _READERS[name](depth=depth, **options)
