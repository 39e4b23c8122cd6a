"""File I/O of movo.data: atomic writes, images, depth files, ``.npy`` arrays, Middlebury ``.flo``,
timestamp lists, and the checks the readers run on them before trusting a folder.

Every reader raises an error that names the file (and line, for text files); every writer writes to a
temporary name in the target folder and renames it (``os.replace``), so an interrupted run never leaves a
truncated file behind. Images are read with OpenCV when it is installed (faster, reads 16-bit PNGs
unchanged) and with scikit-image otherwise; image sizes come from the file headers (Pillow's lazy open).
"""

from __future__ import annotations

import json
import os
import struct
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from PIL import Image

from movo._atomic import atomic_write

try:  # the ``opencv`` extra
    import cv2
except ImportError:  # pragma: no cover - exercised only without the extra
    cv2 = None

__all__ = [
    "FLO_MAGIC",
    "atomic_write",
    "check_image_sizes",
    "existing_file",
    "image_to_tensor",
    "read_depth_png",
    "read_flo",
    "read_image",
    "read_image_size",
    "read_json",
    "read_npy",
    "read_times",
    "write_flo",
    "write_json",
    "write_npy",
]

#: The float32 tag at the start of every Middlebury ``.flo`` file ("PIEH" in ASCII).
FLO_MAGIC = 202021.25
#: Middlebury marks unknown flow with values above this threshold.
FLO_UNKNOWN = 1e9
_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def existing_file(path: str | os.PathLike, what: str) -> Path:
    """``path`` as a :class:`~pathlib.Path`, checked to be a file.

    Raises:
        FileNotFoundError: ``"<what> not found: <path>"``.

    Example:
        >>> existing_file("no/such.txt", "KITTI poses file")
        Traceback (most recent call last):
        ...
        FileNotFoundError: KITTI poses file not found: no/such.txt
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{what} not found: {path}")
    return path


def write_npy(path: str | os.PathLike, array: np.ndarray | torch.Tensor) -> Path:
    """Save an array as ``.npy`` atomically (tensors are moved to the CPU first)."""
    if isinstance(array, torch.Tensor):
        array = array.detach().cpu().numpy()
    return atomic_write(path, lambda f: np.save(f, np.asarray(array), allow_pickle=False))


def read_npy(path: str | os.PathLike) -> np.ndarray:
    """Load a ``.npy`` array; a missing or unreadable file raises an error naming it."""
    path = existing_file(path, "array file")
    try:
        return np.load(path, allow_pickle=False)
    except (ValueError, OSError, EOFError) as error:
        raise OSError(f"cannot read array file {path}: {error}") from error


def write_json(path: str | os.PathLike, obj: Any) -> Path:
    """Write ``obj`` as indented JSON atomically."""
    text = json.dumps(obj, indent=2, sort_keys=True) + "\n"
    return atomic_write(path, lambda f: f.write(text), mode="w")


def read_json(path: str | os.PathLike) -> Any:
    """Read a JSON file; errors name the file (and the line of a syntax error)."""
    path = existing_file(path, "JSON file")
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as error:
        raise ValueError(f"{path}:{error.lineno}: invalid JSON: {error.msg}") from error


def _read_raw(path: Path, unchanged: bool) -> np.ndarray:
    existing_file(path, "image")
    image = None
    if cv2 is not None:
        flag = cv2.IMREAD_UNCHANGED if unchanged else cv2.IMREAD_COLOR
        image = cv2.imread(str(path), flag)
        if image is not None and image.ndim == 3:
            image = cv2.cvtColor(image, cv2.COLOR_BGRA2RGB if image.shape[2] == 4 else cv2.COLOR_BGR2RGB)
    if image is None:
        try:
            # Deferred: scikit-image's reader pulls in imageio (about a second), needed only without OpenCV
            # or for a file OpenCV cannot decode.
            from skimage import io as skio

            with warnings.catch_warnings():  # imageio's plugin search and decoders warn around the error
                warnings.simplefilter("ignore")
                image = skio.imread(str(path))
        except Exception as error:  # skimage raises many types for a corrupt file
            # the first line only: imageio appends advice on plugins to install, which does not apply
            reason = str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__
            raise OSError(f"cannot read image {path}: damaged, or not an image ({reason})") from error
    if image is None or image.size == 0:
        raise OSError(f"cannot read image {path}")
    return np.asarray(image)


def read_image(path: str | os.PathLike) -> np.ndarray:
    """Read an 8-bit image as RGB.

    Args:
        path: a PNG / JPEG file.

    Returns:
        ``(H, W, 3)`` uint8 array; grayscale files repeat their channel, alpha is dropped.

    Raises:
        FileNotFoundError: the file does not exist.
        OSError: the file cannot be decoded.
    """
    path = Path(path)
    image = _read_raw(path, unchanged=False)
    if image.ndim == 2:
        image = np.repeat(image[..., None], 3, axis=2)
    elif image.shape[2] == 4:
        image = image[..., :3]
    elif image.shape[2] == 1:
        image = np.repeat(image, 3, axis=2)
    if image.dtype != np.uint8:
        raise OSError(f"expected an 8-bit image, got {image.dtype} in {path}")
    return np.ascontiguousarray(image)


def read_gray(path: str | os.PathLike) -> np.ndarray:
    """Read an 8-bit image as one channel ``(H, W)`` uint8 (colour files are converted to luminance)."""
    image = read_image(path)
    if (image[..., 0] == image[..., 1]).all() and (image[..., 1] == image[..., 2]).all():
        return np.ascontiguousarray(image[..., 0])
    weights = np.array([0.299, 0.587, 0.114])
    return np.clip(np.rint(image @ weights), 0, 255).astype(np.uint8)


def read_depth_png(path: str | os.PathLike, scale: float) -> np.ndarray:
    """Read a 16-bit depth PNG as metric depth.

    **Convention:** only 16-bit single-channel images are depth. An 8-bit image (a preview, or a
    colour-mapped rendering) would read as depths of at most 255 / ``scale`` (0.05 m for TUM) and a
    3-channel one has no single depth per pixel: both are refused, naming the file.

    Args:
        path: the PNG (TUM: value / 5000 = metres; DISCOMAN: millimetres, value / 1000).
        scale: raw value per metre.

    Returns:
        ``(H, W)`` float32 depth in metres, 0 where the file holds 0 (no measurement).

    Raises:
        FileNotFoundError: the file does not exist.
        OSError: the file cannot be decoded, or is not a 16-bit single-channel image.

    Example:
        >>> import tempfile, pathlib, numpy as np, cv2
        >>> path = str(pathlib.Path(tempfile.mkdtemp()) / "d.png")
        >>> _ = cv2.imwrite(path, np.array([[0, 5000]], np.uint16))
        >>> read_depth_png(path, scale=5000.0).tolist()
        [[0.0, 1.0]]
    """
    path = Path(path)
    raw = _read_raw(path, unchanged=True)
    if raw.ndim != 2:
        raise OSError(
            f"{path}: a depth image must be 16-bit single-channel, this one has {raw.shape[2]} channels"
        )
    if raw.dtype != np.uint16:
        raise OSError(
            f"{path}: a depth image must be 16-bit single-channel, this one holds {raw.dtype} values"
            + (
                f" (at most {255 / float(scale):.3g} m at {float(scale):g} per metre)"
                if raw.dtype == np.uint8
                else ""
            )
        )
    return (raw.astype(np.float64) / float(scale)).astype(np.float32)


def read_image_size(path: str | os.PathLike) -> tuple[int, int]:
    """``(H, W)`` of an image from its header, without decoding the pixels.

    PNG headers are read directly (the IHDR chunk, bytes 16-24: about ten times faster than a lazy
    Pillow open, which matters for the thousands of frames of a KITTI sequence); other formats through
    Pillow's lazy open.

    Raises:
        FileNotFoundError: the file does not exist.
        OSError: the header cannot be read (not an image Pillow knows).
    """
    path = existing_file(path, "image")
    with path.open("rb") as handle:
        head = handle.read(24)
    if head[:8] == _PNG_SIGNATURE and head[12:16] == b"IHDR":
        width, height = struct.unpack(">II", head[16:24])
        return int(height), int(width)
    try:
        with Image.open(path) as image:  # lazy: reads the header only
            width, height = image.size
    except OSError as error:  # PIL.UnidentifiedImageError is an OSError
        raise OSError(f"cannot read the header of image {path}: {error}") from error
    return int(height), int(width)


def check_image_sizes(paths: Sequence[str | os.PathLike]) -> tuple[int, int]:
    """The common ``(H, W)`` of a sequence's frames, from their headers (cheap: no pixel is decoded).

    The intrinsics of a sequence belong to one image size, and every frame is resized to the output size
    with them: a frame of another size would get wrong intrinsics. Such a sequence is refused.

    Args:
        paths: the frames, in order (at least one).

    Returns:
        ``(H, W)`` of every frame.

    Raises:
        ValueError: a frame's size differs from the first frame's; the message names both files.
    """
    if not paths:
        raise ValueError("check_image_sizes: no image files given")
    first = read_image_size(paths[0])
    for path in paths[1:]:
        size = read_image_size(path)
        if size != first:
            raise ValueError(
                f"{path}: frame of {size[1]}x{size[0]} pixels, but {paths[0]} is {first[1]}x{first[0]}: "
                "the frames of a sequence must all have one size (its intrinsics are for that size)"
            )
    return first


def read_times(path: str | os.PathLike) -> np.ndarray:
    """Read a timestamp list (``times.txt``): one number per line, seconds, strictly increasing.

    Blank lines and ``#`` comments are skipped.

    Returns:
        ``(N,)`` float64 seconds.

    Raises:
        FileNotFoundError: the file does not exist.
        ValueError: naming the file and line, for a line that is not one finite number or a time that
            does not follow the previous one.

    Example:
        >>> import tempfile, pathlib
        >>> path = pathlib.Path(tempfile.mkdtemp()) / "times.txt"
        >>> _ = path.write_text("0.000000e+00\\n1.036224e-01\\n")
        >>> read_times(path).tolist()
        [0.0, 0.1036224]
    """
    path = existing_file(path, "timestamp file")
    times: list[float] = []
    previous = None
    for number, line in enumerate(path.read_text(encoding="utf-8-sig").splitlines(), start=1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        fields = line.split()
        if len(fields) != 1:
            raise ValueError(f"{path}:{number}: expected one timestamp per line, got {len(fields)} fields")
        try:
            value = float(fields[0])
        except ValueError:
            raise ValueError(f"{path}:{number}: not a number: {fields[0]!r}") from None
        if not np.isfinite(value):
            raise ValueError(f"{path}:{number}: non-finite timestamp {fields[0]!r}")
        if previous is not None and value <= previous:
            raise ValueError(
                f"{path}:{number}: timestamp {value!r} does not follow {previous!r} (line before): "
                "the times must increase"
            )
        times.append(value)
        previous = value
    if not times:
        raise ValueError(f"{path}: no timestamps")
    return np.asarray(times, dtype=np.float64)


def read_flo(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """Read a Middlebury ``.flo`` file.

    Format: float32 magic 202021.25, int32 width, int32 height, then float32 (u, v) interleaved
    row-major (little-endian). Values above 1e9 mean unknown.

    Returns:
        ``flow`` ``(2, H, W)`` float32 (channel 0 = du, channel 1 = dv; unknown entries set to NaN) and
        ``valid`` ``(H, W)`` bool.
    """
    path = existing_file(path, "flow file")
    data = path.read_bytes()
    if len(data) < 12:
        raise OSError(f"{path}: too short for a .flo header")
    magic = np.frombuffer(data, "<f4", 1)[0]
    if magic != np.float32(FLO_MAGIC):
        raise OSError(f"{path}: bad .flo magic {magic} (expected {FLO_MAGIC})")
    width, height = (int(x) for x in np.frombuffer(data, "<i4", 2, offset=4))
    expected = 12 + 8 * width * height
    if width <= 0 or height <= 0 or len(data) != expected:
        raise OSError(f"{path}: {len(data)} bytes for a {width}x{height} .flo (expected {expected})")
    flow = np.frombuffer(data, "<f4", 2 * width * height, offset=12).reshape(height, width, 2)
    flow = np.ascontiguousarray(flow.transpose(2, 0, 1)).astype(np.float32)
    valid = (np.abs(flow) < FLO_UNKNOWN).all(axis=0) & np.isfinite(flow).all(axis=0)
    flow[:, ~valid] = np.nan
    return flow, valid


def write_flo(path: str | os.PathLike, flow: np.ndarray) -> Path:
    """Write ``(2, H, W)`` flow as a Middlebury ``.flo`` file (NaN becomes the unknown marker 1e10)."""
    flow = np.asarray(flow, dtype=np.float32)
    if flow.ndim != 3 or flow.shape[0] != 2:
        raise ValueError(f"flow must have shape (2, H, W), got {flow.shape}")
    values = np.where(np.isfinite(flow), flow, np.float32(1e10)).transpose(1, 2, 0)
    header = np.array([FLO_MAGIC], "<f4").tobytes() + np.array(flow.shape[:0:-1], "<i4").tobytes()
    return atomic_write(path, lambda f: f.write(header + np.ascontiguousarray(values, "<f4").tobytes()))


def image_to_tensor(image: np.ndarray) -> torch.Tensor:
    """``(H, W, 3)`` uint8 -> ``(3, H, W)`` float32 in [0, 1]."""
    if image.ndim != 3 or image.shape[2] != 3:
        raise ValueError(f"image must have shape (H, W, 3), got {image.shape}")
    return torch.from_numpy(np.ascontiguousarray(image.transpose(2, 0, 1))).float().div_(255.0)
