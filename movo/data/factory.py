"""Datasets by name from JSON-able options: how a ``movo prepare`` cache rebuilds its dataset.

The cache's ``metadata.json`` records a dataset name (``"kitti"``, ``"tum"``, ``"discoman"``,
``"synthetic"``, ``"folder"``) and the keyword arguments of its class; :func:`build_dataset` turns them
back into the dataset, choosing its depth source by one name for every dataset.
"""

from __future__ import annotations

from typing import Any

from movo.data.discoman import Discoman
from movo.data.folder import FrameFolder
from movo.data.kitti import KittiOdometry
from movo.data.synthetic.dataset import SyntheticDataset
from movo.data.tum import TumRgbd

__all__ = ["DATASETS", "build_dataset"]

#: the dataset names :func:`build_dataset` knows.
DATASETS = ("kitti", "tum", "discoman", "synthetic", "folder")
#: ``depth`` of :func:`build_dataset` -> the ``depth`` argument of ``KittiOdometry`` and ``FrameFolder``.
_STEREO_DEPTH = {"stereo": "stereo", "sensor": "files", None: None, "keep": "auto"}


def build_dataset(name: str, options: dict[str, Any], depth: str | None = "keep") -> Any:
    """Build a dataset from JSON-able options (as recorded in a cache's metadata).

    Args:
        name: ``"kitti"``, ``"tum"``, ``"discoman"``, ``"synthetic"`` or ``"folder"``
            (:class:`~movo.data.FrameFolder`).
        options: keyword arguments of the dataset class (``root``, ``image_size``, ``stride``, ...);
            ``synthetic`` takes its scene as ``options["scene"]`` (default ``"outdoor"``).
        depth: ``"stereo"`` (KITTI and stereo frame folders), ``"sensor"`` (the dataset's depth files;
            KITTI ``depth_N``, a frame folder's ``depth/``),
            ``None`` (no depth) or ``"keep"`` (the dataset's default).

    Raises:
        ValueError: an unknown name, or ``depth="stereo"`` for a dataset without a stereo pair.

    Example:
        >>> ds = build_dataset("synthetic", {"scene": "indoor", "sequence_length": 3, "image_size": [24, 40]})
        >>> type(ds).__name__, len(ds)
        ('SyntheticDataset', 2)
    """
    options = dict(options)
    if options.get("image_size") is not None:
        options["image_size"] = tuple(options["image_size"])
    if name not in DATASETS:
        raise ValueError(f"unknown dataset {name!r}; choose one of {DATASETS}")
    if name == "kitti":
        return KittiOdometry(depth=_STEREO_DEPTH[depth], **options)
    if name == "folder":
        return FrameFolder(depth=_STEREO_DEPTH[depth], **options)
    if depth == "stereo":
        has = "renders exact depth" if name == "synthetic" else "has no stereo pair"
        raise ValueError(f"--depth stereo: the {name} dataset {has}; use 'sensor'")
    if name == "synthetic":
        scene = options.pop("scene", "outdoor")
        return SyntheticDataset(scene, **options)
    reader = TumRgbd if name == "tum" else Discoman
    return reader(depth=None if depth is None else "sensor", **options)
