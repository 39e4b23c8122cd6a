"""The files of a ``movo odometry`` run: protocol check, partial states, trajectories, figures.

Helpers of :mod:`movo.vo.cli`; every file is written atomically (:mod:`movo._atomic`).
"""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path
from typing import Any

import numpy as np

from movo._atomic import write_text_atomic
from movo.metrics import Trajectory, write_trajectory
from movo.metrics.plots import plot_top_view

__all__ = [
    "OdometryError",
    "check_protocol",
    "frame_notes",
    "ground_truth",
    "load_partial",
    "partial_path",
    "plot_estimate",
    "prepare_out",
    "print_speed",
    "remove_partial",
    "stem",
    "update_speed",
    "write",
]

#: the name movo._atomic gives a temporary file: ".<stem>.<8 hex digits><suffix>".
_TEMPORARY = re.compile(r"^\..+\.[0-9a-f]{8}(\.[A-Za-z0-9]+)*$")


class OdometryError(Exception):
    """A user error: printed as ``movo odometry: error: ...`` with exit status 2."""


def prepare_out(out: Path, protocol: dict[str, Any]) -> None:
    """Create ``out`` (or refuse a path that is a file, or under one), remove the temporary files a
    killed run left behind, and check or write its protocol (:func:`check_protocol`)."""
    if out.exists() and not out.is_dir():
        raise OdometryError(f"--out {out}: exists and is not a folder")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError):
        raise OdometryError(f"--out {out}: a part of the path is a file, not a folder") from None
    except OSError as error:
        raise OdometryError(f"--out {out}: cannot create the folder ({error.strerror})") from None
    for folder in (out, out / ".partial", out / "ground_truth"):
        for path in folder.iterdir() if folder.is_dir() else ():
            if path.is_file() and _TEMPORARY.match(path.name):
                path.unlink()  # a file movo._atomic was writing when the run was killed
    check_protocol(out, protocol)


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
    damaged = f"{path}: the partial state of sequence {stem} is damaged"
    restart = "remove it to compute the sequence again from its first pair"
    try:
        poses = np.load(path, allow_pickle=False)
    except (ValueError, OSError, EOFError) as error:
        raise OdometryError(f"{damaged} ({error}); {restart}") from None
    if not isinstance(poses, np.ndarray) or poses.ndim != 3 or poses.shape[1:] != (4, 4):
        raise OdometryError(f"{damaged} (not (k, 4, 4) poses); {restart}")
    if not np.isfinite(poses).all():
        raise OdometryError(f"{damaged} (poses that are not finite); {restart}")
    return poses


def remove_partial(out: Path, stem: str) -> None:
    """Remove a finished sequence's partial state, and ``.partial/`` once it is empty."""
    path = partial_path(out, stem)
    path.unlink(missing_ok=True)
    if path.parent.is_dir() and not any(path.parent.iterdir()):
        path.parent.rmdir()


def update_speed(out: Path, stem: str, entry: dict[str, Any]) -> None:
    """Record a sequence's pairs and pairs per second in ``speed.json``."""
    path = out / "speed.json"
    speed = json.loads(path.read_text()) if path.is_file() else {}
    speed[stem] = entry
    write_text_atomic(path, json.dumps(speed, indent=2) + "\n")


def print_speed(out: Path) -> None:
    """Print the rates of ``speed.json``."""
    path = out / "speed.json"
    for sequence, entry in (json.loads(path.read_text()) if path.is_file() else {}).items():
        if entry.get("pairs_per_second"):
            print(f"  {sequence}: {entry['pairs']} pairs at {entry['pairs_per_second']:.3g} pairs/s")


def frame_notes(dataset: Any, fingerprints: dict[str, Any]) -> dict[str, Any]:
    """Per sequence, the frames the reader left out (they are in no trajectory) and the estimated frames
    without ground truth (they are in the trajectory, not in the metrics); printed on stderr too."""
    notes = {}
    for sequence, fingerprint in fingerprints.items():
        left_out = fingerprint.get("left_out", [])
        without = 0
        if dataset.has_ground_truth(sequence):
            without = int((~np.isfinite(dataset.trajectory(sequence)).all(axis=(1, 2))).sum())
        if left_out or without:
            notes[sequence] = {"left_out": left_out, "estimated_without_ground_truth": without}
            print(
                f"  {sequence}: {len(left_out)} frames left out by the reader, {without} estimated frames "
                "without ground truth (not in the metrics)",
                file=sys.stderr,
            )
    return notes


def ground_truth(dataset: Any, sequence: str, estimate: Any) -> Any:
    """The ground truth of a sequence as a trajectory of the estimate's kind (timestamps or frame ids), at
    the frames that have a ground-truth pose (a reader marks the others with NaN)."""
    poses = dataset.trajectory(sequence)
    known = np.isfinite(poses).all(axis=(1, 2))
    if estimate.timestamps is not None:
        return Trajectory(poses=poses[known], timestamps=estimate.timestamps[known], format="tum")
    frames = np.arange(len(poses), dtype=np.int64)[known]
    return Trajectory(poses=poses[known], frames=frames, format="kitti")


def write(path: Path, trajectory: Any) -> None:
    """Write a trajectory in its format (:meth:`movo.metrics.Trajectory.of_frames`'s rule), atomically."""
    write_trajectory(path, trajectory.poses, trajectory.format, timestamps=trajectory.timestamps)


def plot_estimate(path: Path, positions: Any, title: str) -> None:
    """Top view (x-z, the camera's ground plane) of an estimate without ground truth
    (:func:`movo.metrics.plots.plot_top_view`)."""
    plot_top_view(path, None, positions, title=title)
