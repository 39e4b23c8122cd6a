"""The files of a ``movo odometry`` run: protocol check, partial states, trajectories, figures.

Helpers of :mod:`movo.vo.cli`; every file is written atomically (:mod:`movo._atomic`).
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

import numpy as np

from movo._atomic import write_text_atomic
from movo.metrics import Trajectory, write_trajectory
from movo.metrics.plots import plot_top_view

__all__ = [
    "OdometryError",
    "check_protocol",
    "ground_truth",
    "load_partial",
    "partial_path",
    "plot_estimate",
    "sha256",
    "stem",
    "write",
]


class OdometryError(Exception):
    """A user error: printed as ``movo odometry: error: ...`` with exit status 2."""


def sha256(path: Path) -> str:
    """SHA-256 of a file (hex), recorded in the protocol for the checkpoint."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def check_protocol(out: Path, protocol: dict[str, Any]) -> None:
    """Write ``out/protocol.json``, or refuse (``OdometryError``) when it holds another protocol."""
    path = out / "protocol.json"
    if path.is_file():
        try:
            existing = json.loads(path.read_text())
        except ValueError as error:
            raise OdometryError(f"{path}: unreadable ({error}); remove it or use another --out") from None
        if existing != protocol:
            keys = sorted(k for k in {*existing, *protocol} if existing.get(k) != protocol.get(k))
            raise OdometryError(
                f"{out} holds a run with another protocol (differs in {', '.join(keys)}): rerun with the "
                "same options to continue it, or use another --out"
            )
        return
    write_text_atomic(path, json.dumps(protocol, indent=2) + "\n")


def stem(sequence: str) -> str:
    """The file name of a sequence's outputs (a reader of a single folder may name it "." or a path)."""
    return str(sequence).strip("./").replace("/", "_").replace("\\", "_")


def partial_path(out: Path, stem: str) -> Path:
    """Where the partial state of a sequence lives."""
    return out / ".partial" / f"{stem}.npy"


def load_partial(out: Path, stem: str) -> Any:
    """The relative poses (k, 4, 4) of an interrupted run of a sequence, or ``None``."""
    path = partial_path(out, stem)
    if not path.is_file():
        return None
    poses = np.load(path)
    if poses.ndim != 3 or poses.shape[1:] != (4, 4):
        raise OdometryError(f"{path}: not a partial state of (k, 4, 4) poses; remove it to start over")
    return poses


def ground_truth(dataset: Any, sequence: str, estimate: Any) -> Any:
    """The ground truth of a sequence as a trajectory of the estimate's kind (timestamps or frame ids)."""
    times = None if estimate.timestamps is None else estimate.timestamps.copy()
    return Trajectory.of_frames(dataset.trajectory(sequence), times)


def write(path: Path, trajectory: Any) -> None:
    """Write a trajectory in its format (:meth:`movo.metrics.Trajectory.of_frames`'s rule), atomically."""
    write_trajectory(path, trajectory.poses, trajectory.format, timestamps=trajectory.timestamps)


def plot_estimate(path: Path, positions: Any, title: str) -> None:
    """Top view (x-z, the camera's ground plane) of an estimate without ground truth
    (:func:`movo.metrics.plots.plot_top_view`)."""
    plot_top_view(path, None, positions, title=title)
