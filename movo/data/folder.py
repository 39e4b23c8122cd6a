"""Frame folders: a user's own footage in the layout of docs/conventions.md, read as frame pairs.

Layout of one sequence folder::

    images/000000.png ...     frames, sorted by name (or left/ and right/ for a rectified stereo rig)
    depth/000000.png ...      optional: 16-bit PNG (value / depth_scale = metres, 0 = unknown) or .npy
                              float32 metres, same names (stems) and size as the images
    calib.txt                 fx fy cx cy [k1 k2 p1 p2 [k3]], then optional "baseline B", "depth_scale S"
                              (:func:`movo.data.calib.read_folder_calib`)
    times.txt                 optional: one timestamp (s) per frame, in order
    poses.txt                 optional, for evaluation: KITTI 12 columns (one line per frame) or TUM
                              (associated to the frames by time, which needs times.txt)

A folder holding several such folders is read as several sequences, named after them.
"""

from __future__ import annotations

import dataclasses
import functools
import os
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from movo._digest import sha256_file, sha256_value
from movo.data._opencv import cv2, missing_opencv
from movo.data.base import StereoFramePairDataset, split_depth_argument
from movo.data.calib import FolderCalibration, read_folder_calib
from movo.data.depth_sources import StereoSGBMDepth
from movo.data.io import read_depth_png, read_image, read_npy, read_times
from movo.metrics.association import associate_timestamps
from movo.metrics.trajectory import read_trajectory

__all__ = ["IMAGE_SUFFIXES", "FrameFolder", "is_frame_folder", "natural_key"]

#: File name endings read as frames (case-insensitive).
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".ppm", ".pgm", ".tif", ".tiff")


def is_frame_folder(folder: str | os.PathLike) -> bool:
    """Whether ``folder`` is one sequence of the layout (it has ``calib.txt``, ``images/`` or ``left/``)."""
    folder = Path(folder)
    return (folder / "calib.txt").is_file() or (folder / "images").is_dir() or (folder / "left").is_dir()


def natural_key(name: str) -> tuple[tuple[int, int | str], ...]:
    """Sort key of a file name with its digit runs compared as numbers (``8.png`` before ``10.png``).

    Example:
        >>> sorted(["10.png", "9.png", "frame_2.png", "frame_10.png", "8.png"], key=natural_key)
        ['8.png', '9.png', '10.png', 'frame_2.png', 'frame_10.png']
    """
    return tuple((0, int(part)) if part.isdigit() else (1, part) for part in re.split(r"(\d+)", name) if part)


def _frames(folder: Path) -> list[Path]:
    if not folder.is_dir():
        raise FileNotFoundError(f"frame folder not found: {folder}")
    files = [p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES]
    if not files:
        raise FileNotFoundError(f"no images ({', '.join(IMAGE_SUFFIXES)}) in {folder}")
    stems: dict[str, Path] = {}
    for path in sorted(files):
        if path.stem in stems:
            raise ValueError(
                f"{folder}: two images of frame {path.stem!r} ({stems[path.stem].name} and {path.name}); "
                "keep one"
            )
        stems[path.stem] = path
    return sorted(files, key=lambda p: natural_key(p.name))


class FrameFolder(StereoFramePairDataset):
    """Frame pairs of a user's own footage (docs/conventions.md's layout) as sample pairs.

    **Convention:** frames are the image files sorted by name, digit runs compared as numbers
    (``natural_key``: ``8.png``, ``9.png``, ``10.png``); two images of one name stem (``4.png`` and
    ``4.jpg``) are refused. K is ``calib.txt``'s, or ``camera_matrix`` (rescaled with the images to
    ``image_size``). Distorted footage (non-zero k's) is undistorted with OpenCV onto the same
    K (maps computed once per sequence; images bilinearly, depth files by nearest neighbour so that no
    depth is invented between surfaces). ``left/`` and ``right/`` are a rectified pair sharing K; the
    left camera is the reference, and stereo depth is its z-depth fx·baseline/disparity (SGBM at the
    output size). ``poses.txt`` holds ``T_w_c`` of the (left) camera: a KITTI file has one line per
    frame; a TUM file is associated to ``times.txt`` by TUM's rule (``associate``, within
    ``max_time_difference``), and every frame must get a pose. Without ``poses.txt`` a sequence has no
    ground truth (samples lack ``T_rel`` / ``pose``; :meth:`~movo.data.FramePairDataset.trajectory` raises
    :class:`~movo.data.MissingGroundTruthError`); with ``times.txt`` every sample has ``timestamp``.
    Image sizes are checked as frames are read (the error names the frame); the presence of depth
    files, and the counts of times and poses, when the dataset is built.

    Args:
        root: a sequence folder, or a folder of sequence folders.
        sequences: names of sequence folders to read (default: all; a single folder is named after itself).
        depth: ``"files"`` (``depth/``), ``"stereo"`` (``left/`` + ``right/`` and a ``baseline`` line),
            ``None`` (no depth), ``"auto"`` (files when ``depth/`` exists, else stereo when the folder is
            a stereo one with a baseline and OpenCV is installed, else none), or a depth source called on
            each image (e.g. :class:`~movo.data.TorchDepth`).
        flow: a flow estimator, its name (``"dis"``, ``"tvl1"``, ``"ilk"``, ``"farneback"``) or ``None``.
        image_size: ``(H, W)`` of the samples; ``None`` keeps the native size.
        stride, step: pair sampling (:func:`movo.data.make_pairs`).
        stereo: the :class:`~movo.data.StereoSGBMDepth` to use; by default one with a
            disparity range of about a tenth of the image width (16·ceil(W / 160)).
        max_time_difference: largest gap (s) between a frame time and its TUM pose.
        camera_matrix: ``(3, 3)`` K of the native images, instead of ``calib.txt``'s first line; with it
            ``calib.txt`` may be missing (no distortion, baseline or depth scale then: the default 1000).

    Example:
        >>> ds = FrameFolder("my_footage", image_size=(96, 320), flow="dis")  # doctest: +SKIP
        >>> ds[0]["flow"].shape  # doctest: +SKIP
        torch.Size([2, 96, 320])
    """

    def __init__(
        self,
        root: str | os.PathLike,
        sequences: Sequence[str] | None = None,
        depth: Any = "auto",
        flow: Any = None,
        image_size: tuple[int, int] | None = None,
        stride: int = 1,
        step: int = 1,
        stereo: StereoSGBMDepth | None = None,
        max_time_difference: float = 0.02,
        camera_matrix: Any = None,
    ) -> None:
        depth, source = split_depth_argument(depth, ("auto", "files", "stereo"))
        super().__init__(image_size, stride, step, flow, source, stereo=stereo)
        if isinstance(sequences, str):
            sequences = [sequences]
        self.root = Path(root)
        if not self.root.is_dir():
            raise FileNotFoundError(f"frame folder root not found: {self.root}")
        self.max_time_difference = float(max_time_difference)
        self._camera_matrix = None if camera_matrix is None else _check_camera_matrix(camera_matrix)
        self._folders: dict[str, Path] = {}
        self._images: dict[str, list[Path]] = {}
        self._right: dict[str, list[Path] | None] = {}
        self._depth_files: dict[str, list[Path] | None] = {}
        self._calib: dict[str, FolderCalibration] = {}
        self._maps: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        if is_frame_folder(self.root):
            if sequences is not None and list(sequences) != [self.root.name]:
                raise ValueError(
                    f"{self.root} is a single frame folder; sequences={list(sequences)} do not name it"
                )
            found = {self.root.name: self.root}
        else:
            found = {p.name: p for p in sorted(self.root.iterdir()) if p.is_dir() and is_frame_folder(p)}
            if not found:
                raise FileNotFoundError(
                    f"no frame folder (calib.txt with images/ or left/ + right/) in {self.root} "
                    "or its subfolders"
                )
            if sequences is not None:
                missing = [str(name) for name in sequences if str(name) not in found]
                if missing:
                    raise FileNotFoundError(
                        f"no frame folders {missing} in {self.root}; found {sorted(found)}"
                    )
                found = {str(name): found[str(name)] for name in sequences}
        for name, folder in found.items():
            self._add_sequence(name, folder, depth)
        self._finish()

    # -- building ---------------------------------------------------------------------------------
    def _add_sequence(self, name: str, folder: Path, depth: str | None) -> None:
        calib = self._read_calib(folder / "calib.txt")
        if calib.distorted and cv2 is None:
            raise missing_opencv(
                f"{calib.path}: distortion {calib.distortion.tolist()}",
                instead="undistort the frames beforehand and give only 'fx fy cx cy'",
            )
        stereo = (folder / "left").is_dir() or (folder / "right").is_dir()
        if stereo and (folder / "images").is_dir():
            raise ValueError(f"{folder}: has both images/ and left/ or right/; keep one layout")
        if stereo:
            images, right = _frames(folder / "left"), _frames(folder / "right")
            if [p.name for p in images] != [p.name for p in right]:
                extra = sorted({p.name for p in images} ^ {p.name for p in right})
                raise ValueError(f"{folder}: left/ and right/ hold different file names (e.g. {extra[:3]})")
        else:
            images, right = _frames(folder / "images"), None
        self._calib[name] = calib
        self._folders[name] = folder
        self._images[name] = images
        self._right[name] = right
        self._num_frames[name] = len(images)
        times_path = folder / "times.txt"
        times = read_times(times_path) if times_path.is_file() else None
        if times is not None and len(times) != len(images):
            raise ValueError(
                f"{times_path} has {len(times)} timestamps but {images[0].parent} has {len(images)} frames"
            )
        self._times[name] = times
        self._poses[name] = self._read_poses(folder / "poses.txt", times, len(images))
        self._depth_mode[name] = mode = self._choose_depth(name, depth)
        self._depth_files[name] = self._find_depth_files(folder, images) if mode == "files" else None

    def _read_calib(self, path: Path) -> FolderCalibration:
        if self._camera_matrix is None:
            return read_folder_calib(path)
        if not path.is_file():
            return FolderCalibration(camera_matrix=self._camera_matrix.copy())
        calib = read_folder_calib(path)
        return dataclasses.replace(calib, camera_matrix=self._camera_matrix.copy())

    def _choose_depth(self, name: str, depth: str | None) -> str | None:
        folder, calib = self._folders[name], self._calib[name]
        has_files = (folder / "depth").is_dir()
        stereo = self._right[name] is not None
        if depth == "auto":
            if has_files:
                return "files"
            return "stereo" if stereo and calib.baseline is not None and cv2 is not None else None
        if depth == "files" and not has_files:
            raise FileNotFoundError(f"depth='files' but the depth folder is missing: {folder / 'depth'}")
        if depth == "stereo":
            if not stereo:
                raise FileNotFoundError(f"depth='stereo' needs left/ and right/ frame folders in {folder}")
            if calib.baseline is None:
                raise ValueError(f"{calib.path}: depth='stereo' needs a 'baseline B' line (metres)")
        return depth

    @staticmethod
    def _find_depth_files(folder: Path, images: list[Path]) -> list[Path]:
        files = []
        for image in images:
            candidates = [folder / "depth" / f"{image.stem}{suffix}" for suffix in (".png", ".npy")]
            present = [p for p in candidates if p.is_file()]
            if not present:
                raise FileNotFoundError(f"depth file missing for frame {image.name}: {candidates[0]} or .npy")
            if len(present) == 2:
                raise ValueError(
                    f"{folder / 'depth'}: both {present[0].name} and {present[1].name}; keep one"
                )
            files.append(present[0])
        return files

    def _read_poses(self, path: Path, times: np.ndarray | None, count: int) -> np.ndarray | None:
        if not path.is_file():
            return None
        trajectory = read_trajectory(path)
        if trajectory.timestamps is None:  # KITTI: line i is frame i
            if len(trajectory) != count or not np.array_equal(trajectory.frames, np.arange(len(trajectory))):
                raise ValueError(
                    f"{path} has {len(trajectory)} poses (frames {_span(trajectory.frames)}) "
                    f"but {count} frames"
                )
            return trajectory.poses
        if times is None:
            raise ValueError(
                f"{path} is a TUM file (timestamps): associating it to the frames needs times.txt"
            )
        matches = dict(associate_timestamps(times, trajectory.timestamps, self.max_time_difference).pairs())
        unmatched = [i for i in range(count) if i not in matches]
        if unmatched:
            i = unmatched[0]
            raise ValueError(
                f"{path}: {len(unmatched)} of {count} frames have no pose within "
                f"{self.max_time_difference} s, the first frame {i} at {float(times[i])!r} s (times.txt)"
            )
        return trajectory.poses[[matches[i] for i in range(count)]]

    # -- per-sequence information -----------------------------------------------------------------
    def frame_files(self, sequence: str) -> list[Path]:
        """The image files of a sequence (``images/`` or ``left/``), in frame order."""
        self._check_sequence(sequence)
        return list(self._images[sequence])

    def calibration(self, sequence: str) -> FolderCalibration:
        """What the sequence's ``calib.txt`` says."""
        self._check_sequence(sequence)
        return self._calib[sequence]

    def native_camera_matrix(self, sequence: str) -> np.ndarray:
        return self._calib[sequence].camera_matrix.copy()

    def fingerprint(self, sequence: str) -> dict[str, Any]:
        """:meth:`FramePairDataset.fingerprint` with a digest of ``calib.txt`` and of the frame (and depth
        file) names, the distortion, baseline, depth scale and depth mode."""
        calib = self._calib[sequence]
        names = [p.name for p in self._images[sequence]] + [p.name for p in self._depth_files[sequence] or []]
        return {
            **super().fingerprint(sequence),
            "calib_sha256": sha256_file(calib.path) if calib.path is not None else None,
            "distortion": calib.distortion.tolist(),
            "baseline": calib.baseline,
            "depth_scale": calib.depth_scale,
            "depth": self._depth_mode[sequence],
            "files_sha256": sha256_value(names),
        }

    def native_size(self, sequence: str) -> tuple[int, int]:
        if sequence not in self._sizes:  # frame 0 read as it is: load_image checks every frame against it
            self._sizes[sequence] = tuple(read_image(self._images[sequence][0]).shape[:2])
        return self._sizes[sequence]

    # -- loaders ------------------------------------------------------------------------------------
    def _undistort(self, sequence: str, array: np.ndarray, nearest: bool = False) -> np.ndarray:
        calib = self._calib[sequence]
        if not calib.distorted:
            return array
        if sequence not in self._maps:
            height, width = self.native_size(sequence)
            K = calib.camera_matrix
            self._maps[sequence] = cv2.initUndistortRectifyMap(
                K, calib.distortion, None, K, (width, height), cv2.CV_32FC1
            )
        map_x, map_y = self._maps[sequence]
        interpolation = cv2.INTER_NEAREST if nearest else cv2.INTER_LINEAR
        return cv2.remap(array, map_x, map_y, interpolation, borderMode=cv2.BORDER_CONSTANT, borderValue=0)

    def _read_frame(self, sequence: str, path: Path, frame: int) -> np.ndarray:
        image = read_image(path)
        native = self.native_size(sequence)
        if image.shape[:2] != native:
            first = self._images[sequence][0]
            raise ValueError(
                f"{path}: frame {frame} is {image.shape[1]}x{image.shape[0]} pixels, frame 0 ({first.name}) "
                f"is {native[1]}x{native[0]}; every frame of a folder must have one size"
            )
        return self._undistort(sequence, image)

    def load_image(self, sequence: str, frame: int) -> np.ndarray:
        return self._read_frame(sequence, self._images[sequence][frame], frame)

    def load_depth_file(self, sequence: str, frame: int) -> torch.Tensor:
        path = self._depth_files[sequence][frame]
        if path.suffix == ".npy":
            depth = read_npy(path)
            if depth.dtype != np.float32:
                raise ValueError(f"{path}: depth .npy files hold float32 metres, got {depth.dtype}")
        else:
            depth = read_depth_png(path, self._calib[sequence].depth_scale)
        undistort = functools.partial(self._undistort, sequence, nearest=True)  # nearest: invents no depth
        return self._depth_from_file(sequence, frame, path, depth, remap=undistort)

    def stereo_frames(self, sequence: str, frame: int) -> tuple[np.ndarray, np.ndarray, float, bool]:
        right = self._read_frame(sequence, self._right[sequence][frame], frame)
        return self.load_image(sequence, frame), right, self._calib[sequence].baseline, False


def _check_camera_matrix(camera_matrix: Any) -> np.ndarray:
    K = np.asarray(camera_matrix, dtype=np.float64)
    if K.shape != (3, 3) or not np.isfinite(K).all() or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise ValueError(f"camera_matrix must be a finite (3, 3) K with positive fx, fy, got {K.tolist()}")
    return K


def _span(frames: np.ndarray | None) -> str:
    if frames is None or not len(frames):
        return "none"
    return f"{int(frames[0])}..{int(frames[-1])}"
