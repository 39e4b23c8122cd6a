"""TUM RGB-D reader: timestamp association, ground-truth interpolation, Kinect intrinsics.

Layout of a sequence folder (``rgbd_dataset_freiburg1_desk`` ...)::

    rgb.txt, depth.txt        "timestamp filename" lines ('#' comments)
    groundtruth.txt           optional: "timestamp tx ty tz qx qy qz qw", T_world_cam of the colour camera
    rgb/<timestamp>.png       640x480 RGB
    depth/<timestamp>.png     640x480 16-bit, metres = value / 5000, 0 = no measurement

Only the listed files that exist are used (short excerpts ship the full lists). Each rgb frame is paired
with a depth frame by TUM's ``associate.py`` rule, and the ground truth, when there is one, is
interpolated at the rgb timestamp.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from kornia.geometry.conversions import quaternion_to_rotation_matrix, rotation_matrix_to_quaternion
from kornia.geometry.quaternion import Quaternion

from movo._digest import sha256_value
from movo.data._opencv import cv2, missing_opencv
from movo.data.base import FramePairDataset, split_depth_argument
from movo.data.io import check_image_sizes, existing_file, read_depth_png, read_image
from movo.data.pairs import sequence_name
from movo.metrics.association import associate_timestamps
from movo.metrics.trajectory import read_trajectory

__all__ = [
    "TUM_CAMERAS",
    "TumRgbd",
    "UnknownCameraError",
    "interpolate_poses",
    "read_tum_list",
    "read_tum_trajectory",
]

#: Kinect colour intrinsics of the TUM RGB-D benchmark (fx, fy, cx, cy) and distortion
#: (k1, k2, p1, p2, k3), from the dataset's "file formats" page. "ros" is the default OpenNI calibration
#: TUM recommends for the already-undistorted depth.
TUM_CAMERAS: dict[str, tuple[tuple[float, float, float, float], tuple[float, ...]]] = {
    "freiburg1": ((517.3, 516.5, 318.6, 255.3), (0.2624, -0.9531, -0.0054, 0.0026, 1.1633)),
    "freiburg2": ((520.9, 521.0, 325.1, 249.7), (0.2312, -0.7849, -0.0033, -0.0001, 0.9172)),
    "freiburg3": ((535.4, 539.2, 320.1, 247.6), (0.0, 0.0, 0.0, 0.0, 0.0)),
    "ros": ((525.0, 525.0, 319.5, 239.5), (0.0, 0.0, 0.0, 0.0, 0.0)),
}


def read_tum_list(path: str | os.PathLike) -> list[tuple[float, str]]:
    """Read ``rgb.txt`` / ``depth.txt``: ``[(timestamp, relative file name), ...]``."""
    path = existing_file(path, "TUM list file")
    entries = []
    for number, line in enumerate(path.read_text().splitlines(), start=1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        parts = line.replace(",", " ").split()
        if len(parts) < 2:
            raise ValueError(f"{path}:{number}: expected 'timestamp filename'")
        try:
            entries.append((float(parts[0]), parts[1]))
        except ValueError as error:
            raise ValueError(f"{path}:{number}: bad timestamp {parts[0]!r}") from error
    return entries


def read_tum_trajectory(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """Read ``groundtruth.txt``: timestamps ``(N,)`` and quaternions-with-positions ``(N, 7)`` as
    ``(tx, ty, tz, qw, qx, qy, qz)`` (converted from the file's x, y, z, w order to Kornia's w, x, y, z).

    Read by :func:`movo.metrics.read_trajectory`, with its checks: 8 finite numbers per line, unit
    quaternions (normalised; a warning where off unit length), rows ordered by time (a repeated or
    decreasing timestamp is kept and reordered stably, with a warning).

    Raises:
        FileNotFoundError: the file does not exist.
        ValueError (:class:`~movo.metrics.TrajectoryFileError`): naming the file and line.
    """
    path = existing_file(path, "TUM ground-truth file")
    trajectory = read_trajectory(path, format="tum")
    rotation = torch.from_numpy(np.ascontiguousarray(trajectory.poses[:, :3, :3]))
    quaternion = rotation_matrix_to_quaternion(rotation).numpy()  # (w, x, y, z); sign is free for slerp
    return trajectory.timestamps, np.concatenate([trajectory.poses[:, :3, 3], quaternion], axis=1)


def interpolate_poses(
    stamps: np.ndarray, poses: np.ndarray, query: np.ndarray, max_gap: float = 0.1
) -> tuple[np.ndarray, np.ndarray]:
    """Camera-to-world poses at ``query`` times: linear in position, slerp in rotation.

    Args:
        stamps: ``(N,)`` sorted ground-truth timestamps.
        poses: ``(N, 7)`` rows ``(tx, ty, tz, qw, qx, qy, qz)``.
        query: ``(M,)`` times.
        max_gap: a query whose bracketing ground-truth samples are further apart than this (a tracking
            dropout), or that lies outside ``[stamps[0], stamps[-1]]``, gets no pose.

    Returns:
        ``T_w_c`` ``(M, 4, 4)`` float64 (identity where unknown) and ``known`` ``(M,)`` bool.

    Example:
        >>> stamps = np.array([0.0, 0.1])
        >>> poses = np.array([[0.0, 0, 0, 1, 0, 0, 0], [1.0, 0, 0, 1, 0, 0, 0]])  # 1 m along x, no turn
        >>> T, known = interpolate_poses(stamps, poses, np.array([0.025, 0.5]))
        >>> T[:, 0, 3].tolist(), known.tolist()  # a quarter of the way; 0.5 s is after the last sample
        ([0.25, 0.0], [True, False])
    """
    query = np.asarray(query, dtype=np.float64)
    right = np.clip(np.searchsorted(stamps, query, side="left"), 1, len(stamps) - 1)
    left = right - 1
    span = stamps[right] - stamps[left]
    known = (query >= stamps[0]) & (query <= stamps[-1]) & (span <= max_gap)
    weight = np.where(span > 0, (query - stamps[left]) / np.where(span > 0, span, 1.0), 0.0)
    weight = np.clip(weight, 0.0, 1.0)
    position = poses[left, :3] + weight[:, None] * (poses[right, :3] - poses[left, :3])
    q0 = Quaternion(torch.from_numpy(poses[left, 3:]))
    q1 = Quaternion(torch.from_numpy(poses[right, 3:]))
    q = q0.slerp(q1, torch.from_numpy(weight)).data
    T = np.tile(np.eye(4), (len(query), 1, 1))
    T[:, :3, :3] = quaternion_to_rotation_matrix(q).numpy()
    T[:, :3, 3] = position
    T[~known] = np.eye(4)
    return T, known


class UnknownCameraError(ValueError):
    """A TUM recording whose folder name does not say its camera (freiburg1, 2 or 3), and no camera given.

    Attributes:
        folder: the recording's folder.
    """

    def __init__(self, folder: Path) -> None:
        self.folder = folder
        super().__init__(
            f"cannot tell the camera of {folder} from its name: pass camera='freiburg1'|'freiburg2'|"
            "'freiburg3'|'ros' or camera_matrix="
        )


def _camera_for(folder: Path, camera: str | None) -> str:
    if camera is not None:
        if camera not in TUM_CAMERAS:
            raise ValueError(f"camera must be one of {sorted(TUM_CAMERAS)}, got {camera!r}")
        return camera
    for name in ("freiburg1", "freiburg2", "freiburg3"):
        if name in folder.name:
            return name
    raise UnknownCameraError(folder)


class TumRgbd(FramePairDataset):
    """TUM RGB-D frame pairs in movo's sample schema (Kinect depth, motion-capture ground truth).

    **Convention:** frames are the rgb frames that have an associated depth frame (``associate``,
    ``max_difference``; rgb frames without one are left out with a warning and listed by
    :meth:`fingerprint`); ``frame_timestamps`` lists them, and every sample carries its rgb time as
    ``timestamp``. The ground truth never decides which frames there are: it is interpolated at the rgb
    timestamps (linear position + slerp), and a frame inside a mocap dropout longer than ``max_gt_gap``
    or outside its span keeps its place with a NaN pose in ``trajectory()`` (a warning says how
    many); ``pairs`` (the training pairs) holds only pairs with ground truth at both ends. A
    recording without ``groundtruth.txt``, or with no frame inside its span, has no ground truth: its
    samples lack ``T_rel`` / ``pose`` and ``trajectory()`` raises
    :class:`~movo.data.MissingGroundTruthError`. ``groundtruth.txt`` is the pose of the
    colour camera (x right, y down, z forward, as movo's camera). Depth is value / ``depth_scale``
    (5000) metres, 0 = unknown; it is registered to the colour image and is not undistorted. With
    ``undistort=True`` the colour images are undistorted with the camera's distortion (OpenCV) and K is
    unchanged.

    Args:
        root: a sequence folder (with ``rgb.txt``) or a folder of sequence folders.
        sequences: names of sequence folders under ``root`` (default all).
        camera: ``"freiburg1"|"freiburg2"|"freiburg3"|"ros"``; default from the folder name.
        camera_matrix: ``(3, 3)`` K overriding ``camera``'s (then no distortion unless ``distortion``).
        distortion: (k1, k2, p1, p2, k3) overriding the camera's.
        undistort: undistort the colour images (needs OpenCV).
        depth: ``"files"`` (the Kinect depth images; ``"auto"`` means the same), ``None``, or a depth
            source called on each image (e.g. :class:`~movo.data.TorchDepth`).
        flow: a flow estimator, its name (``"dis"``, ``"tvl1"``, ``"ilk"``, ``"farneback"``), or ``None``.
        image_size, stride, step: as for every reader.
        max_difference: rgb-depth association window (s), TUM's default 0.02.
        max_gt_gap: largest ground-truth gap (s) to interpolate across.
        depth_scale: raw depth units per metre.
    """

    def __init__(
        self,
        root: str | os.PathLike,
        sequences: Sequence[str | int] | None = None,
        camera: str | None = None,
        camera_matrix: Any = None,
        distortion: Sequence[float] | None = None,
        undistort: bool = False,
        depth: str | None = "files",
        flow: Any = None,
        image_size: tuple[int, int] | None = None,
        stride: int = 1,
        step: int = 1,
        max_difference: float = 0.02,
        max_gt_gap: float = 0.1,
        depth_scale: float = 5000.0,
    ) -> None:
        depth, source = split_depth_argument(depth, ("auto", "files"))
        super().__init__(image_size, stride, step, flow, source)
        if undistort and cv2 is None:
            raise missing_opencv("undistort=True")
        self.root = Path(root)
        if not self.root.is_dir():
            raise FileNotFoundError(f"TUM root not found: {self.root}")
        self.depth = None if depth is None else "files"
        self.undistort = bool(undistort)
        self.max_difference = float(max_difference)
        self.depth_scale = float(depth_scale)
        self.frame_timestamps: dict[str, np.ndarray] = {}
        self._rgb: dict[str, list[Path]] = {}
        self._depth_files: dict[str, list[Path]] = {}
        self._left_out: dict[str, list[float]] = {}
        self._camera_names: dict[str, str | None] = {}
        self._K: dict[str, np.ndarray] = {}
        self._distortion: dict[str, np.ndarray] = {}
        if sequences is not None:
            sequences = [sequence_name(name) for name in sequences]
        if (self.root / "rgb.txt").is_file():
            folders = [self.root]
            if sequences is not None and list(sequences) != [self.root.name]:
                raise ValueError(
                    f"{self.root} is a single sequence; sequences={list(sequences)} do not name it"
                )
        else:
            names = (
                sorted(p.parent.name for p in self.root.glob("*/rgb.txt")) if sequences is None else sequences
            )
            folders = [self.root / name for name in names]
            if not folders:
                raise FileNotFoundError(f"no TUM sequence (a folder with rgb.txt) in {self.root}")
        for folder in folders:
            self._add_sequence(folder, camera, camera_matrix, distortion, max_gt_gap)
        self._finish()
        # training pairs need ground truth at both ends; odometry reads every frame (num_frames)
        self.pairs = [pair for pair in self.pairs if self._known(pair[0], pair[1], pair[2])]

    def _known(self, sequence: str, *frames: int) -> bool:
        poses = self._poses[sequence]
        return poses is None or all(bool(np.isfinite(poses[f]).all()) for f in frames)

    def _add_sequence(self, folder, camera, camera_matrix, distortion, max_gt_gap) -> None:
        name = folder.name
        listed = read_tum_list(folder / "rgb.txt")
        rgb = [(t, folder / f) for t, f in listed if (folder / f).is_file()]
        depth = [(t, folder / f) for t, f in read_tum_list(folder / "depth.txt") if (folder / f).is_file()]
        if not rgb:
            raise FileNotFoundError(f"none of the images listed in {folder / 'rgb.txt'} exist")
        if self.depth is not None:
            if not depth:
                raise FileNotFoundError(f"none of the depth images listed in {folder / 'depth.txt'} exist")
            matches = associate_timestamps(
                [t for t, _ in rgb], [t for t, _ in depth], self.max_difference
            ).pairs()
        else:
            matches = [(i, None) for i in range(len(rgb))]
        # An excerpt ships the full lists: listed files outside the span of the present ones are not
        # part of it; a listed file missing inside that span is a frame left out.
        missing = [t for t, f in listed if rgb[0][0] < t < rgb[-1][0] and not (folder / f).is_file()]
        matched = {i for i, _ in matches}
        no_depth = [rgb[i][0] for i in range(len(rgb)) if i not in matched]
        for times, why in (
            (missing, "have no file"),
            (no_depth, f"have no depth frame within {self.max_difference} s"),
        ):
            if times:
                warnings.warn(
                    f"{folder}: {len(times)} rgb frames listed in rgb.txt {why} and are left out (the "
                    f"first at {times[0]!r} s): the trajectory has a gap there",
                    stacklevel=3,
                )
        self._left_out[name] = sorted(missing + no_depth)
        if not matches:
            raise ValueError(f"{folder}: no rgb frame has a depth frame within {self.max_difference} s")
        query = np.array([rgb[i][0] for i, _ in matches])
        poses = None
        if (folder / "groundtruth.txt").is_file():
            stamps, gt = read_tum_trajectory(folder / "groundtruth.txt")
            poses, known = interpolate_poses(stamps, gt, query, max_gap=max_gt_gap)
            poses[~known] = np.nan
            if not known.any():
                warnings.warn(
                    f"{folder}: no frame lies inside groundtruth.txt's span: no ground truth", stacklevel=3
                )
                poses = None
            elif not known.all():
                warnings.warn(
                    f"{folder}: {int((~known).sum())} of {len(known)} frames have no ground-truth pose (a "
                    f"mocap dropout longer than {max_gt_gap} s, or outside its span): they are estimated, "
                    "and left out of the metrics and of the training pairs",
                    stacklevel=3,
                )
        self._rgb[name] = [rgb[i][1] for i, _ in matches]
        self._sizes[name] = check_image_sizes(self._rgb[name])
        self._depth_files[name] = [depth[j][1] for _, j in matches] if self.depth is not None else []
        self.frame_timestamps[name] = query.astype(np.float64)
        self._times[name] = self.frame_timestamps[name]
        self._poses[name] = poses
        self._num_frames[name] = len(matches)
        self._camera_names[name] = None if camera_matrix is not None else _camera_for(folder, camera)
        if camera_matrix is not None:
            K = np.asarray(camera_matrix, dtype=np.float64)
            if K.shape != (3, 3):
                raise ValueError(f"camera_matrix must have shape (3, 3), got {K.shape}")
            dist = np.zeros(5)
        else:
            (fx, fy, cx, cy), dist = TUM_CAMERAS[_camera_for(folder, camera)]
            K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
        if distortion is not None:
            dist = distortion
        self._K[name] = K
        self._distortion[name] = np.asarray(dist, dtype=np.float64)

    def native_camera_matrix(self, sequence: str) -> np.ndarray:
        return self._K[sequence].copy()

    def fingerprint(self, sequence: str) -> dict[str, Any]:
        """:meth:`FramePairDataset.fingerprint` with the camera's name, the depth scale, a digest of the
        rgb and depth file names, and the times of the rgb frames left out (no depth frame)."""
        files = [p.name for p in self._rgb[sequence]] + [p.name for p in self._depth_files[sequence]]
        return {
            **super().fingerprint(sequence),
            "camera": self._camera_names[sequence],
            "distortion": self._distortion[sequence].tolist(),
            "undistort": self.undistort,
            "depth_scale": self.depth_scale,
            "files_sha256": sha256_value(files),
            "left_out": list(self._left_out[sequence]),
        }

    def distortion(self, sequence: str) -> np.ndarray:
        """(k1, k2, p1, p2, k3) of the sequence's colour camera (zeros after ``undistort``)."""
        self._check_sequence(sequence)
        return np.zeros(5) if self.undistort else self._distortion[sequence].copy()

    def load_image(self, sequence: str, frame: int) -> np.ndarray:
        image = read_image(self._rgb[sequence][frame])
        if self.undistort and np.any(self._distortion[sequence]):
            image = cv2.undistort(image, self._K[sequence], self._distortion[sequence])
        return image

    def load_depth(self, sequence: str, frame: int) -> torch.Tensor | None:
        if self.depth is None:
            return None
        path = self._depth_files[sequence][frame]
        return self._depth_from_file(sequence, frame, path, read_depth_png(path, self.depth_scale))
