"""Trajectory files: KITTI (12 or 13 columns) and TUM, reading and writing.

A trajectory is a stack of camera-to-world poses ``T_w_c`` (N, 4, 4) float64, with either integer frame
ids (KITTI) or timestamps in seconds (TUM). Pairing two trajectories is :mod:`movo.metrics.association`
(its names are also importable from here).
"""

from __future__ import annotations

import os
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from movo._atomic import write_text_atomic
from movo.metrics._se3 import as_poses, matrix_to_quaternion, nearest_rotation, quaternion_to_matrix

__all__ = [
    "Trajectory",
    "TrajectoryFileError",
    "TrajectoryFileWarning",
    "read_trajectory",
    "write_trajectory",
]

#: Largest accepted entry of |R^T R - I| when reading (KITTI files with 7 digits reach about 2e-7).
ORTHONORMALITY_TOLERANCE = 1e-4

#: TUM quaternions are normalised on reading; a warning names the lines where ``| |q| - 1 |`` exceeds this.
QUATERNION_NORM_WARNING = 1e-3

#: TUM quaternions shorter than this are refused (no rotation can be read from them).
QUATERNION_NORM_MIN = 1e-6

#: Largest accepted |frame id|: 2**53, beyond which float64 no longer holds every integer.
MAX_FRAME_ID = 2**53


class TrajectoryFileError(ValueError):
    """A trajectory file that cannot be read; the message names the file and, where known, the line."""


class TrajectoryFileWarning(UserWarning):
    """A trajectory file read with a repair (rows reordered by time, quaternions normalised)."""


@dataclass(repr=False)
class Trajectory:
    """Poses read from a file.

    Attributes:
        poses: (N, 4, 4) float64 camera-to-world poses ``T_w_c``.
        frames: (N,) int64 frame ids (KITTI: the line number, or the first column of 13-column files);
            ``None`` for TUM files.
        timestamps: (N,) float64 seconds (TUM), non-decreasing; ``None`` for KITTI files.
        path: the file read, if any.
        format: ``"kitti"`` or ``"tum"``.
    """

    poses: np.ndarray
    frames: np.ndarray | None = None
    timestamps: np.ndarray | None = None
    path: Path | None = None
    format: str = "kitti"

    def __len__(self) -> int:
        return len(self.poses)

    def __repr__(self) -> str:
        if self.frames is not None and len(self.frames):
            ids = f", frames {int(self.frames[0])}..{int(self.frames[-1])}"
        elif self.timestamps is not None and len(self.timestamps):
            ids = f", timestamps {self.timestamps[0]:.6f}..{self.timestamps[-1]:.6f} s"
        else:
            ids = ""
        where = f", path={str(self.path)!r}" if self.path is not None else ""
        return f"Trajectory(format={self.format!r}, poses {self.poses.shape}{ids}{where})"

    @property
    def positions(self) -> np.ndarray:
        """(N, 3) camera centres in the world frame."""
        return self.poses[:, :3, 3]

    @classmethod
    def of_frames(cls, poses: Any, timestamps: Any = None) -> Trajectory:
        """The trajectory of a sequence's frames: TUM (with the frames' times) where the frames have times,
        KITTI (frame ids 0 .. N-1) otherwise; movo's one rule for the format of an estimate's file.

        Example:
            >>> Trajectory.of_frames(np.tile(np.eye(4), (3, 1, 1))).format
            'kitti'
            >>> Trajectory.of_frames(np.tile(np.eye(4), (3, 1, 1)), [0.0, 0.1, 0.2]).format
            'tum'
        """
        poses = np.asarray(poses, dtype=np.float64)
        if timestamps is None:
            return cls(poses=poses, frames=np.arange(len(poses), dtype=np.int64), format="kitti")
        timestamps = np.asarray(timestamps, dtype=np.float64)
        if timestamps.shape != (len(poses),):
            raise ValueError(f"{len(timestamps)} timestamps for {len(poses)} frames")
        return cls(poses=poses, timestamps=timestamps, format="tum")

    def subset(self, index: np.ndarray) -> Trajectory:
        """The trajectory restricted to ``index`` (an integer array of rows)."""
        return Trajectory(
            poses=self.poses[index],
            frames=None if self.frames is None else self.frames[index],
            timestamps=None if self.timestamps is None else self.timestamps[index],
            path=self.path,
            format=self.format,
        )


def _line_list(line_numbers: np.ndarray, limit: int = 8) -> str:
    """``"12, 13 and 40"`` or ``"12, 13, ... (25 lines)"``."""
    shown = [str(int(n)) for n in line_numbers[:limit]]
    if len(line_numbers) > limit:
        return ", ".join(shown) + f", ... ({len(line_numbers)} lines)"
    return shown[0] if len(shown) == 1 else ", ".join(shown[:-1]) + " and " + shown[-1]


def _read_text(path: Path) -> str:
    """The file as text: UTF-8, a leading byte-order mark dropped (as evo does)."""
    try:
        data = path.read_bytes()
    except OSError as error:
        raise TrajectoryFileError(f"{path}: cannot read trajectory file ({error.strerror})") from error
    if b"\0" in data:
        line = data.count(b"\n", 0, data.index(b"\0")) + 1
        raise TrajectoryFileError(
            f"{path}:{line}: NUL byte: a binary file (or UTF-16 text), not a UTF-8 text trajectory file"
        )
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as error:
        line = data.count(b"\n", 0, error.start) + 1
        raise TrajectoryFileError(
            f"{path}:{line}: not UTF-8 text (byte 0x{data[error.start]:02x}); trajectory files are plain "
            "text (a binary file, or text in another encoding such as Latin-1?)"
        ) from None


def _parse_rows(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Numbers of the data lines of ``path`` and their 1-based line numbers; blank and ``#`` lines skipped."""
    text = _read_text(path)
    rows: list[list[float]] = []
    line_numbers: list[int] = []
    width = None
    for number, line in enumerate(text.splitlines(), start=1):
        stripped = line.strip()
        if not stripped or stripped.startswith("#"):
            continue
        fields = stripped.replace(",", " ").split()
        if width is None:
            width = len(fields)
            if width not in (8, 12, 13):
                raise TrajectoryFileError(
                    f"{path}:{number}: expected 12 or 13 (KITTI) or 8 (TUM) numbers per line, got {width}"
                )
        elif len(fields) != width:
            raise TrajectoryFileError(
                f"{path}:{number}: expected {width} numbers like line 1, got {len(fields)}"
            )
        try:
            values = [float(field) for field in fields]
        except ValueError as error:
            raise TrajectoryFileError(f"{path}:{number}: not a number ({error})") from None
        if not all(np.isfinite(values)):
            raise TrajectoryFileError(f"{path}:{number}: non-finite value")
        rows.append(values)
        line_numbers.append(number)
    if not rows:
        raise TrajectoryFileError(f"{path}: empty trajectory file (no pose lines)")
    return np.asarray(rows, dtype=np.float64), np.asarray(line_numbers)


def _check_rotations(path: Path, poses: np.ndarray, line_numbers: np.ndarray, tolerance: float) -> None:
    rotation = poses[:, :3, :3]
    gram = np.swapaxes(rotation, 1, 2) @ rotation
    deviation = np.abs(gram - np.eye(3)).max(axis=(1, 2))
    bad = np.flatnonzero((deviation > tolerance) | (np.linalg.det(rotation) <= 0))
    if bad.size:
        i = int(bad[0])
        raise TrajectoryFileError(
            f"{path}:{line_numbers[i]}: rotation is not orthonormal (max |R^T R - I| = {deviation[i]:.3g}, "
            f"det = {np.linalg.det(rotation[i]):.6g}; tolerance {tolerance:g})"
        )


def _frame_ids(path: Path, ids: np.ndarray, line_numbers: np.ndarray) -> np.ndarray:
    """The first column of a 13-column file as int64 frame ids: integers, in range, strictly increasing."""
    bad = np.flatnonzero(ids != np.round(ids))
    if bad.size:
        raise TrajectoryFileError(
            f"{path}:{line_numbers[bad[0]]}: frame id {float(ids[bad[0]]):g} is not an integer"
        )
    bad = np.flatnonzero(np.abs(ids) > MAX_FRAME_ID)
    if bad.size:
        raise TrajectoryFileError(
            f"{path}:{line_numbers[bad[0]]}: frame id {float(ids[bad[0]]):g} is out of range (|id| <= 2**53)"
        )
    frames = ids.astype(np.int64)
    bad = np.flatnonzero(np.diff(frames) <= 0)
    if bad.size:
        raise TrajectoryFileError(f"{path}:{line_numbers[bad[0] + 1]}: frame ids must be strictly increasing")
    return frames


def _tum_rows(path: Path, rows: np.ndarray, line_numbers: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Timestamps and poses of TUM rows, ordered by time (stable); warnings for the repairs."""
    timestamps = rows[:, 0].copy()
    quaternion = rows[:, 4:8]
    norm = np.linalg.norm(quaternion, axis=1)
    bad = np.flatnonzero(norm < QUATERNION_NORM_MIN)
    if bad.size:
        raise TrajectoryFileError(
            f"{path}:{line_numbers[bad[0]]}: quaternion norm {norm[bad[0]]:.3g} is (near) zero: no rotation"
        )
    off = np.flatnonzero(np.abs(norm - 1.0) > QUATERNION_NORM_WARNING)
    if off.size:
        low, high = norm[off].min(), norm[off].max()
        norms = f"norm {low:.6g}" if low == high else f"norms {low:.6g} to {high:.6g}"
        warnings.warn(
            f"{path}: quaternions not of unit length (| |q| - 1 | > {QUATERNION_NORM_WARNING:g}, {norms}) "
            f"on line {_line_list(line_numbers[off])}; normalised, as evo does",
            TrajectoryFileWarning,
            stacklevel=3,
        )
    poses = np.zeros((len(rows), 4, 4))
    poses[:, 3, 3] = 1.0
    poses[:, :3, :3] = quaternion_to_matrix(quaternion)
    poses[:, :3, 3] = rows[:, 1:4]
    back = np.flatnonzero(np.diff(timestamps) <= 0) + 1
    if back.size:
        order = np.argsort(timestamps, kind="stable")
        warnings.warn(
            f"{path}: timestamps not strictly increasing (line {_line_list(line_numbers[back])}: not later "
            "than the line before); all rows are kept and ordered by time, equal timestamps in file order",
            TrajectoryFileWarning,
            stacklevel=3,
        )
        timestamps, poses = timestamps[order], poses[order]
    return timestamps, poses


def read_trajectory(
    path: str | os.PathLike,
    format: str = "auto",
    *,
    orthonormalize: bool = False,
    tolerance: float = ORTHONORMALITY_TOLERANCE,
) -> Trajectory:
    """Read a KITTI or TUM trajectory file.

    Formats (UTF-8 text; a leading byte-order mark is skipped):

    - KITTI: 12 numbers per line, the top 3x4 rows of ``T_w_c`` row-major
      (``r00 r01 r02 tx r10 r11 r12 ty r20 r21 r22 tz``); line i (0-based, blank and ``#`` lines skipped)
      is frame i.
    - KITTI with frame ids (kitti-odom-eval's 13-column variant): ``frame r00 ... tz``, frames may be
      missing; ids must be integers of at most 2**53 in magnitude and strictly increasing.
    - TUM: ``timestamp tx ty tz qx qy qz qw`` (quaternion scalar last); ``#`` comments. Quaternions are
      normalised, as evo does; a :class:`TrajectoryFileWarning` names the lines whose norm is off 1 by
      more than ``QUATERNION_NORM_WARNING`` (1e-3), and a norm below ``QUATERNION_NORM_MIN``
      (1e-6) is refused. Timestamps that repeat or decrease (the official fr2/desk ground truth repeats
      one) are kept, as evo keeps them: the rows are sorted by time (stable: equal timestamps stay in
      file order) and one :class:`TrajectoryFileWarning` names the lines. The association
      (:func:`~movo.metrics.associate_timestamps`) then decides which rows are used.

    **Convention:** poses are camera-to-world ``T_w_c`` in float64. Rotations are accepted when
    ``max |R^T R - I| <= tolerance`` and ``det R > 0`` (KITTI files printed with 7 significant digits
    are orthonormal to about 2e-7 and pass); they are kept as printed unless ``orthonormalize=True``,
    which replaces each by its nearest rotation (SVD polar factor). The reference tools evaluate the
    printed matrices, so keep the default to reproduce their numbers.

    Args:
        path: the file.
        format: ``"auto"`` (by the number of columns: 12/13 KITTI, 8 TUM), ``"kitti"`` or ``"tum"``.
        orthonormalize: replace rotations by their nearest rotation matrix.
        tolerance: largest accepted entry of ``|R^T R - I|``.

    Returns:
        A :class:`Trajectory` with ``frames`` (KITTI) or ``timestamps`` (TUM, non-decreasing).

    Raises:
        TrajectoryFileError: naming the file and line, for a file that is not UTF-8 text (binary, Latin-1),
            a wrong column count, text that is not a number, non-finite values, an empty file, a rotation
            far from orthonormal, a (near) zero quaternion, or frame ids that are not integers, out of
            range or not strictly increasing.

    Example:
        >>> import tempfile, pathlib
        >>> path = pathlib.Path(tempfile.mkdtemp()) / "00.txt"
        >>> _ = path.write_text("1 0 0 0 0 1 0 0 0 0 1 0\\n1 0 0 0 0 1 0 0 0 0 1 1.5\\n")
        >>> trajectory = read_trajectory(path)
        >>> trajectory.poses.shape, trajectory.frames.tolist(), trajectory.positions[1].tolist()
        ((2, 4, 4), [0, 1], [0.0, 0.0, 1.5])
    """
    path = Path(path)
    if format not in ("auto", "kitti", "tum"):
        raise ValueError(f"format must be 'auto', 'kitti' or 'tum', got {format!r}")
    rows, line_numbers = _parse_rows(path)
    width = rows.shape[1]
    if format == "auto":
        format = "tum" if width == 8 else "kitti"
    if format == "kitti" and width not in (12, 13):
        raise TrajectoryFileError(f"{path}:{line_numbers[0]}: KITTI lines have 12 or 13 numbers, got {width}")
    if format == "tum" and width != 8:
        raise TrajectoryFileError(f"{path}:{line_numbers[0]}: TUM lines have 8 numbers, got {width}")

    n = len(rows)
    frames = timestamps = None
    if format == "kitti":
        poses = np.zeros((n, 4, 4))
        poses[:, 3, 3] = 1.0
        poses[:, :3, :] = rows[:, -12:].reshape(n, 3, 4)
        if width == 13:
            frames = _frame_ids(path, rows[:, 0], line_numbers)
        else:
            frames = np.arange(n, dtype=np.int64)
        _check_rotations(path, poses, line_numbers, tolerance)
    else:
        timestamps, poses = _tum_rows(path, rows, line_numbers)
    if orthonormalize:
        poses[:, :3, :3] = nearest_rotation(poses[:, :3, :3])
    return Trajectory(poses=poses, frames=frames, timestamps=timestamps, path=path, format=format)


def write_trajectory(
    path: str | os.PathLike,
    poses: Any,
    format: str = "kitti",
    timestamps: Any = None,
    frames: Any = None,
) -> Path:
    """Write poses as a KITTI or TUM file, atomically (temporary file in the same folder, then rename).

    Numbers are written with 17 significant digits (TUM times as the shortest text that reads back to the
    same float64), so reading the file back gives the same float64 values.

    **Convention:** ``poses`` are camera-to-world ``T_w_c``. TUM quaternions are written ``qx qy qz qw``
    with ``qw >= 0`` (rotations are taken as orthonormal).

    Args:
        path: the output file.
        poses: (N, 4, 4) or (N, 3, 4), numpy or torch.
        format: ``"kitti"`` (12 columns, or 13 with ``frames``) or ``"tum"`` (needs ``timestamps``).
        timestamps: (N,) seconds, for TUM.
        frames: (N,) integer frame ids: KITTI files then get the 13-column layout.

    Returns:
        The path written.

    Example:
        >>> import tempfile, pathlib
        >>> path = pathlib.Path(tempfile.mkdtemp()) / "poses.txt"
        >>> _ = write_trajectory(path, np.eye(4)[None].repeat(3, 0))
        >>> read_trajectory(path).poses.shape
        (3, 4, 4)
    """
    path = Path(path)
    poses = as_poses(poses, "poses")
    n = len(poses)
    if format == "kitti":
        table = poses[:, :3, :].reshape(n, 12)
        if frames is not None:
            frames = np.asarray(frames)
            if frames.shape != (n,):
                raise ValueError(f"frames must have shape ({n},), got {frames.shape}")
            lines = [f"{int(f)} " + " ".join(f"{v:.17g}" for v in row) for f, row in zip(frames, table)]
        else:
            lines = [" ".join(f"{v:.17g}" for v in row) for row in table]
    elif format == "tum":
        if timestamps is None:
            raise ValueError("timestamps are required for format='tum'")
        if hasattr(timestamps, "detach"):
            timestamps = timestamps.detach().cpu().numpy()
        timestamps = np.asarray(timestamps, dtype=np.float64)
        if timestamps.shape != (n,):
            raise ValueError(f"timestamps must have shape ({n},), got {timestamps.shape}")
        quaternion = matrix_to_quaternion(poses[:, :3, :3])
        table = np.concatenate([timestamps[:, None], poses[:, :3, 3], quaternion], axis=1)
        # the time as the shortest text that reads back to the same float64 (a TUM time is written
        # 1305031453.423683, not 1305031453.4236829)
        lines = ["# timestamp tx ty tz qx qy qz qw"] + [
            " ".join([repr(float(row[0]))] + [f"{v:.17g}" for v in row[1:]]) for row in table
        ]
    else:
        raise ValueError(f"format must be 'kitti' or 'tum', got {format!r}")
    write_text_atomic(path, "\n".join(lines) + "\n")
    return path
