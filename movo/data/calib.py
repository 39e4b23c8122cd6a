"""The ``calib.txt`` of a frame folder (docs/conventions.md): intrinsics, distortion, baseline.

Format::

    fx fy cx cy [k1 k2 p1 p2 [k3]]     line 1: pixels, OpenCV's distortion coefficients
    baseline B                         optional: metres between left/ and right/ (a rectified stereo rig)
    depth_scale S                      optional: PNG depth units per metre (default 1000)

Blank lines and lines starting with ``#`` are skipped. Every error names the file and the line.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

__all__ = ["DEFAULT_DEPTH_SCALE", "FolderCalibration", "read_folder_calib"]

#: PNG depth units per metre when ``calib.txt`` has no ``depth_scale`` line (millimetres).
DEFAULT_DEPTH_SCALE = 1000.0
_SETTINGS = ("baseline", "depth_scale")
#: largest magnitude of a value (pixels, metres, units per metre): far beyond any camera, and small enough
#: that the float32 camera matrix of the samples (and its products) stays finite.
_LARGEST = 1e12
#: smallest focal length (pixels): a focal length below a thousandth of a pixel images nothing.
_SMALLEST_FOCAL = 1e-3


@dataclass(frozen=True)
class FolderCalibration:
    """What a frame folder's ``calib.txt`` says.

    **Convention:** ``camera_matrix`` is the pixel K of the images as stored (pixel centres at integer
    coordinates); ``distortion`` is OpenCV's (k1, k2, p1, p2, k3), zeros when the line has only 4 or 8
    numbers; ``baseline`` is the distance in metres from the left to the right camera of a rectified
    pair sharing K.

    Attributes:
        camera_matrix: ``(3, 3)`` float64 K.
        distortion: ``(5,)`` float64.
        baseline: metres, or ``None`` without a ``baseline`` line.
        depth_scale: PNG depth units per metre.
        path: the file read.
    """

    camera_matrix: np.ndarray
    distortion: np.ndarray = field(default_factory=lambda: np.zeros(5))
    baseline: float | None = None
    depth_scale: float = DEFAULT_DEPTH_SCALE
    path: Path | None = None

    @property
    def distorted(self) -> bool:
        """Whether any distortion coefficient is non-zero."""
        return bool(np.any(self.distortion != 0))


def _number(text: str, path: Path, number: int, what: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise ValueError(f"{path}:{number}: {what} is not a number: {text!r}") from None
    if not math.isfinite(value):
        raise ValueError(f"{path}:{number}: {what} must be finite, got {text!r}")
    if abs(value) > _LARGEST:
        raise ValueError(
            f"{path}:{number}: {what} is {text}, beyond the {_LARGEST:.0e} a pixel or metre value may be"
        )
    return value


def read_folder_calib(path: str | os.PathLike) -> FolderCalibration:
    """Read a frame folder's ``calib.txt``.

    Args:
        path: the file.

    Returns:
        A :class:`FolderCalibration`.

    Raises:
        FileNotFoundError: the file does not exist.
        ValueError: naming the file and line, for a first line without 4, 8 or 9 numbers, a value beyond
            1e12 in magnitude, focal lengths below 1e-3 pixels, an unknown or repeated setting, or a
            baseline / depth scale that is not a positive number. A UTF-8 byte-order mark is skipped.

    Example:
        >>> import tempfile, pathlib
        >>> path = pathlib.Path(tempfile.mkdtemp()) / "calib.txt"
        >>> _ = path.write_text("500 500 319.5 239.5\\nbaseline 0.12\\n")
        >>> calib = read_folder_calib(path)
        >>> calib.camera_matrix[0].tolist(), calib.baseline, calib.depth_scale
        ([500.0, 0.0, 319.5], 0.12, 1000.0)
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(
            f"calibration file not found: {path} (line 1: 'fx fy cx cy [k1 k2 p1 p2 [k3]]' in pixels)"
        )
    lines = [
        (number, line.strip())
        for number, line in enumerate(path.read_text(encoding="utf-8-sig").splitlines(), start=1)
        if line.strip() and not line.strip().startswith("#")
    ]
    if not lines:
        raise ValueError(f"{path}: empty; line 1 must be 'fx fy cx cy [k1 k2 p1 p2 [k3]]'")
    number, line = lines[0]
    parts = line.split()
    if len(parts) not in (4, 8, 9):
        raise ValueError(
            f"{path}:{number}: expected 'fx fy cx cy [k1 k2 p1 p2 [k3]]' (4, 8 or 9 numbers), "
            f"got {len(parts)} values"
        )
    values = [_number(text, path, number, f"value {i + 1}") for i, text in enumerate(parts)]
    fx, fy, cx, cy = values[:4]
    if not (fx >= _SMALLEST_FOCAL and fy >= _SMALLEST_FOCAL):
        raise ValueError(
            f"{path}:{number}: focal lengths must be at least {_SMALLEST_FOCAL} pixels, got fx={fx:g}, "
            f"fy={fy:g}"
        )
    distortion = np.zeros(5)
    distortion[: len(values) - 4] = values[4:]
    settings: dict[str, float] = {}
    for number, line in lines[1:]:
        parts = line.replace(":", " ").split()
        key = parts[0]
        if key not in _SETTINGS:
            raise ValueError(
                f"{path}:{number}: unknown setting {key!r}; expected 'baseline B' or 'depth_scale S'"
            )
        if len(parts) != 2:
            raise ValueError(f"{path}:{number}: expected '{key} <number>', got {line!r}")
        if key in settings:
            raise ValueError(f"{path}:{number}: {key} given twice")
        value = _number(parts[1], path, number, key)
        if value <= 0:
            raise ValueError(f"{path}:{number}: {key} must be positive, got {value}")
        settings[key] = value
    K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    return FolderCalibration(
        camera_matrix=K,
        distortion=distortion,
        baseline=settings.get("baseline"),
        depth_scale=settings.get("depth_scale", DEFAULT_DEPTH_SCALE),
        path=path,
    )
