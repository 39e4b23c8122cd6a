"""KITTI odometry reader (and the same layout written by movo's synthetic generator).

Layout (``root``)::

    sequences/<seq>/image_0 .. image_3/<frame:06d>.png   cams 0/1 gray, 2/3 colour (left/right)
    sequences/<seq>/calib.txt                            P0..P3 (3x4, with or without "P0:" labels)
    sequences/<seq>/times.txt                            optional, one timestamp per frame
    sequences/<seq>/depth_<cam>/<frame:06d>.npy          optional float32 (H, W) z-depth, 0 = unknown
    sequences/<seq>/flow_<cam>/<frame:06d>.npy           optional float32 (2, H, W) flow frame -> frame+1,
                                                         NaN where invalid
    poses/<seq>.txt                                      optional (the ground truth; the test sequences
                                                         11-21 have none): 12 numbers per frame,
                                                         T_w_cam0, row-major 3x4

A single sequence folder (``calib.txt``, ``image_N/``, and the poses, if any, in ``poses.txt``) is
accepted as ``root`` too.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from movo.data._opencv import cv2
from movo.data.base import StereoFramePairDataset, split_depth_argument
from movo.data.depth_sources import StereoSGBMDepth
from movo.data.io import check_image_sizes, existing_file, read_image, read_npy, read_times
from movo.data.pairs import sequence_name
from movo.metrics.trajectory import read_trajectory

__all__ = [
    "KITTI_TRAIN_SEQUENCES",
    "KITTI_VAL_SEQUENCES",
    "KittiOdometry",
    "camera_offsets",
    "read_kitti_calib",
    "read_kitti_poses",
]

#: the paper's split (section 5); the authors' code trained on 00, 02, 08, 09 instead.
KITTI_TRAIN_SEQUENCES = ("00", "01", "02", "08")
#: the validation split: the other sequences with ground truth (``sequences="val"``).
KITTI_VAL_SEQUENCES = ("03", "04", "05", "06", "07", "10")
_SPLITS = {"train": KITTI_TRAIN_SEQUENCES, "val": KITTI_VAL_SEQUENCES}
_STEREO_PARTNER = {0: 1, 1: 0, 2: 3, 3: 2}


def read_kitti_calib(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """Read a KITTI ``calib.txt``: ``{"P0": (3, 4), ..., "Tr": (3, 4)}`` float64.

    Lines may carry labels (``"P0: ..."``, the official files) or not (then they are P0, P1, P2, P3, Tr in
    order). Every line must hold 12 numbers.

    **Convention:** every projection is a rectified ``P_i = K_i [I | t_i]``: its left 3x3 block is a
    camera matrix (finite, ``fx, fy > 0``, zeros below the diagonal, last row ``(0, 0, 1)``), so it is
    invertible. Camera 0 is the reference of the rig and of the poses file: ``P0 = K_0 [I | 0]``. An
    unlabelled file that lost its first line reads P1 as P0 and fails that check instead of giving
    camera 1's offsets to every camera.

    Raises:
        FileNotFoundError / ValueError naming the file and line.
    """
    path = existing_file(path, "KITTI calibration file")
    matrices: dict[str, np.ndarray] = {}
    lines: dict[str, int] = {}
    positional: set[str] = set()
    unlabelled = ["P0", "P1", "P2", "P3", "Tr"]
    for number, line in enumerate(path.read_text().splitlines(), start=1):
        line = line.strip()
        if not line:
            continue
        label = None
        if ":" in line:
            label, line = (part.strip() for part in line.split(":", 1))
        try:
            values = [float(x) for x in line.split()]
        except ValueError as error:
            raise ValueError(f"{path}:{number}: not a list of numbers ({error})") from error
        if len(values) != 12:
            raise ValueError(f"{path}:{number}: expected 12 numbers, got {len(values)}")
        if label is None:
            if not unlabelled:
                raise ValueError(f"{path}:{number}: too many unlabelled lines")
            label = unlabelled[0]
            positional.add(label)
        if label in unlabelled:
            unlabelled.remove(label)
        matrices[label] = np.array(values, dtype=np.float64).reshape(3, 4)
        lines[label] = number
    if "P0" not in matrices:
        raise ValueError(f"{path}: no P0 matrix")
    for label in ("P0", "P1", "P2", "P3"):
        if label in matrices:
            _check_projection(path, lines[label], label, matrices[label])
    P0 = matrices["P0"]
    if np.abs(P0[:, 3]).max() > 1e-9 * P0[0, 0]:
        hint = " (an unlabelled file missing its first line reads P1 as P0)" if "P0" in positional else ""
        raise ValueError(
            f"{path}:{lines['P0']}: P0 must be K [I | 0], camera 0 being the rig's reference, but its last "
            f"column is {P0[:, 3].tolist()}{hint}"
        )
    return matrices


def _check_projection(path: Path, number: int, label: str, P: np.ndarray) -> None:
    K = P[:, :3]
    if not np.isfinite(P).all():
        raise ValueError(f"{path}:{number}: {label} has non-finite values")
    scale = max(abs(K[0, 0]), abs(K[1, 1]), 1.0)
    below = np.abs([K[1, 0], K[2, 0], K[2, 1]]).max()
    if K[0, 0] <= 0 or K[1, 1] <= 0 or below > 1e-9 * scale or abs(K[2, 2] - 1.0) > 1e-9:
        raise ValueError(
            f"{path}:{number}: {label} is not a rectified projection K [I | t] (its left 3x3 block "
            f"{K.tolist()} must have fx, fy > 0, zeros below the diagonal and a last row (0, 0, 1))"
        )


def read_kitti_poses(path: str | os.PathLike) -> np.ndarray:
    """Read a KITTI ``poses/NN.txt``: ``(N, 4, 4)`` float64 ``T_w_cam0``, one line per frame.

    Read by :func:`movo.metrics.read_trajectory`, with its checks: 12 numbers per line (or 13 with frame
    ids 0, 1, ... N-1), finite values, rotations orthonormal to 1e-4 with ``det R > 0``.

    Raises:
        FileNotFoundError: the file does not exist.
        ValueError (:class:`~movo.metrics.TrajectoryFileError`): naming the file and line.
    """
    path = existing_file(path, "KITTI poses file")
    trajectory = read_trajectory(path, format="kitti")
    if not np.array_equal(trajectory.frames, np.arange(len(trajectory))):
        missing = int(np.flatnonzero(trajectory.frames != np.arange(len(trajectory)))[0])
        raise ValueError(
            f"{path}: frame ids must be 0 .. N-1, one line per frame; frame {missing} is missing"
        )
    return trajectory.poses


def camera_offsets(calib: dict[str, np.ndarray]) -> dict[int, np.ndarray]:
    """``T_ci_c0`` (4, 4) of every camera of a rectified KITTI rig: cam0 points -> cam i points.

    The rectified projections are P_i = K_i [I | t_i] with t_i = K_i⁻¹ P_i[:, 3], so a point X of cam0
    is X + t_i in cam i (cam1 is 0.54 m to the right of cam0: t_1 ≈ (−0.54, 0, 0)).
    """
    offsets = {}
    for index in range(4):
        P = calib.get(f"P{index}")
        if P is None:
            continue
        T = np.eye(4)
        T[:3, 3] = np.linalg.solve(P[:, :3], P[:, 3])
        offsets[index] = T
    return offsets


class KittiOdometry(StereoFramePairDataset):
    """KITTI odometry frame pairs in movo's sample schema.

    **Convention:** the poses file holds ``T_w_cam0``. For another camera i the trajectory is
    ``T_w_ci = T_w_c0 · T_c0_ci`` with ``T_ci_c0`` from ``camera_offsets`` (a pure translation in the
    rectified rig), so relative poses are conjugated: ``T_rel,i = T_ci_c0 · T_rel,0 · T_c0_ci``.
    Grayscale cameras (0, 1) repeat their channel. Stereo depth is the z-depth of the chosen camera:
    fx·baseline/disparity against its partner (0↔1, 2↔3), computed at the output size (for the right
    cameras 1 and 3, on horizontally mirrored images so that the chosen camera is the reference).
    Every frame of a sequence (and of its stereo partner) has one size, checked on the PNG headers when
    the reader is built: the calibration's intrinsics are for that size.

    Args:
        root: the dataset root (``sequences/``, ``poses/``) or one sequence folder (with ``poses.txt``).
        sequences: list of names (integers are KITTI's two-digit names, ``0`` -> ``"00"``: YAML reads an
            unquoted ``00`` as 0), ``"train"`` / ``"val"`` (``split``), or ``None`` for every sequence
            that has a poses file (every folder under ``sequences/`` when there is no poses file at
            all). A sequence without a poses file has no ground truth: its samples lack ``T_rel`` and
            ``pose`` and :meth:`~movo.data.FramePairDataset.trajectory` raises
            :class:`~movo.data.MissingGroundTruthError`.
        camera: 0, 1 (gray) or 2, 3 (colour).
        depth: ``"stereo"``, ``"files"`` (``depth_<camera>/*.npy``), ``None`` (no depth), ``"auto"``
            (files when the folder exists, else stereo when OpenCV and the partner images are there), or
            a depth source called on each image (e.g. :class:`~movo.data.TorchDepth`).
        flow: ``"files"`` (``flow_<camera>/*.npy``, stride 1 only), a flow estimator or its name
            (``"dis"``, ``"tvl1"``, ``"ilk"``, ``"farneback"``), or ``None``.
        image_size: ``(H, W)`` of the samples (the paper: 96x320); ``None`` keeps the native size.
        stride, step: pair sampling (:func:`movo.data.make_pairs`).
        stereo: the :class:`~movo.data.StereoSGBMDepth` to use; by default one with a
            disparity range of about a tenth of the image width (16·ceil(W / 160)).
        split: ``{"train": [...], "val": [...]}`` overriding the paper's split.

    Example:
        >>> ds = KittiOdometry("kitti", sequences="train", image_size=(96, 320))  # doctest: +SKIP
        >>> ds[0]["image"].shape  # doctest: +SKIP
        torch.Size([3, 96, 320])
    """

    def __init__(
        self,
        root: str | os.PathLike,
        sequences: Sequence[str | int] | str | None = None,
        camera: int = 2,
        depth: str | None = "auto",
        flow: Any = None,
        image_size: tuple[int, int] | None = None,
        stride: int = 1,
        step: int = 1,
        stereo: StereoSGBMDepth | None = None,
        split: dict[str, Sequence[str | int]] | None = None,
    ) -> None:
        depth, source = split_depth_argument(depth, ("auto", "stereo", "files"))
        estimator = None if flow in (None, "files") else flow
        super().__init__(image_size, stride, step, estimator, source, stereo=stereo)
        if camera not in (0, 1, 2, 3):
            raise ValueError(f"camera must be 0, 1, 2 or 3, got {camera!r}")
        if flow == "files" and stride != 1:
            raise ValueError("flow='files' holds flow between consecutive frames: it needs stride=1")
        self.root = Path(root)
        if not self.root.is_dir():
            raise FileNotFoundError(f"KITTI root not found: {self.root}")
        self.camera = camera
        self.flow_files = flow == "files"
        self._folders: dict[str, Path] = {}
        self._calib: dict[str, dict[str, np.ndarray]] = {}
        splits = {**_SPLITS, **(split or {})}
        single = (self.root / "calib.txt").is_file() and not (self.root / "sequences").is_dir()
        if single:
            names = [sequences] if isinstance(sequences, str) else list(sequences or [self.root.name])
            names = [sequence_name(name) for name in names]
            if len(names) != 1:
                raise ValueError(f"{self.root} is a single sequence folder; pass one name, got {names}")
            self._add_sequence(names[0], self.root, self.root / "poses.txt", depth)
        else:
            if isinstance(sequences, str):
                if sequences not in splits:
                    raise ValueError(f"sequences must be a list, 'train' or 'val', got {sequences!r}")
                sequences = splits[sequences]
            if sequences is None:
                sequences = sorted(p.stem for p in (self.root / "poses").glob("*.txt"))
                if not sequences:  # no ground truth at all (e.g. only the test sequences)
                    sequences = sorted(p.parent.name for p in (self.root / "sequences").glob("*/calib.txt"))
                if not sequences:
                    raise FileNotFoundError(
                        f"no poses files in {self.root / 'poses'} and no sequence folders with calib.txt "
                        f"in {self.root / 'sequences'}"
                    )
            for name in map(sequence_name, sequences):
                self._add_sequence(
                    name, self.root / "sequences" / name, self.root / "poses" / f"{name}.txt", depth
                )
        self._finish()

    def _add_sequence(self, name: str, folder: Path, poses_path: Path, depth: str | None) -> None:
        image_dir = folder / f"image_{self.camera}"
        if not image_dir.is_dir():
            raise FileNotFoundError(f"KITTI image folder not found: {image_dir}")
        calib = read_kitti_calib(folder / "calib.txt")
        if f"P{self.camera}" not in calib:
            raise ValueError(f"{folder / 'calib.txt'}: no P{self.camera} for camera {self.camera}")
        images = sorted(image_dir.glob("*.png"))
        if not images:
            raise FileNotFoundError(f"no PNG images in {image_dir}")
        poses = read_kitti_poses(poses_path) if poses_path.is_file() else None
        if poses is not None and len(images) != len(poses):
            raise ValueError(f"{len(images)} images in {image_dir} but {len(poses)} poses in {poses_path}")
        expected = [f"{i:06d}.png" for i in range(len(images))]
        if [p.name for p in images] != expected:
            raise ValueError(f"{image_dir}: image names must be 000000.png ... {expected[-1]} without gaps")
        self._sizes[name] = check_image_sizes(images)
        offsets = camera_offsets(calib)
        T_c0_ci = np.linalg.inv(offsets[self.camera])
        self._poses[name] = None if poses is None else poses @ T_c0_ci
        self._num_frames[name] = len(images)
        self._folders[name] = folder
        self._calib[name] = calib
        times = folder / "times.txt"
        self._times[name] = read_times(times) if times.is_file() else None
        if self._times[name] is not None and len(self._times[name]) != len(images):
            raise ValueError(f"{len(self._times[name])} timestamps in {times} but {len(images)} images")
        self._depth_mode[name] = self._choose_depth(name, folder, depth)
        if self._depth_mode[name] == "stereo":
            partner = folder / f"image_{_STEREO_PARTNER[self.camera]}"
            partner_size = check_image_sizes([partner / path.name for path in images])
            if partner_size != self._sizes[name]:
                raise ValueError(
                    f"{partner}: stereo partner frames of {partner_size[1]}x{partner_size[0]} pixels, but "
                    f"{image_dir} holds {self._sizes[name][1]}x{self._sizes[name][0]}"
                )

    def _choose_depth(self, name: str, folder: Path, depth: str | None) -> str | None:
        partner = folder / f"image_{_STEREO_PARTNER[self.camera]}"
        files = folder / f"depth_{self.camera}"
        if depth == "auto":
            if files.is_dir():
                return "files"
            if cv2 is None:
                return None
            has_partner = partner.is_dir() and f"P{_STEREO_PARTNER[self.camera]}" in self._calib[name]
            return "stereo" if has_partner else None
        if depth == "files" and not files.is_dir():
            raise FileNotFoundError(f"depth='files' but the depth folder is missing: {files}")
        if depth == "stereo":
            if not partner.is_dir():
                raise FileNotFoundError(f"depth='stereo' needs the partner camera images: {partner}")
            if f"P{_STEREO_PARTNER[self.camera]}" not in self._calib[name]:
                raise ValueError(
                    f"{folder / 'calib.txt'}: depth='stereo' needs P{_STEREO_PARTNER[self.camera]}"
                )
        return depth

    # -- loaders ------------------------------------------------------------------------------------
    def _image_path(self, sequence: str, frame: int, camera: int | None = None) -> Path:
        camera = self.camera if camera is None else camera
        return self._folders[sequence] / f"image_{camera}" / f"{frame:06d}.png"

    def load_image(self, sequence: str, frame: int) -> np.ndarray:
        return read_image(self._image_path(sequence, frame))

    def native_camera_matrix(self, sequence: str) -> np.ndarray:
        return self._calib[sequence][f"P{self.camera}"][:, :3].copy()

    def baseline(self, sequence: str) -> float:
        """Distance (m) between the chosen camera and its stereo partner, from the P matrices."""
        offsets = camera_offsets(self._calib[sequence])
        partner = _STEREO_PARTNER[self.camera]
        return float(abs(offsets[self.camera][0, 3] - offsets[partner][0, 3]))

    def load_depth_file(self, sequence: str, frame: int) -> torch.Tensor:
        path = self._folders[sequence] / f"depth_{self.camera}" / f"{frame:06d}.npy"
        return self._depth_from_file(sequence, frame, path, read_npy(path))

    def stereo_frames(self, sequence: str, frame: int) -> tuple[np.ndarray, np.ndarray, float, bool]:
        partner = _STEREO_PARTNER[self.camera]
        other = read_image(self._image_path(sequence, frame, partner))
        return self.load_image(sequence, frame), other, self.baseline(sequence), partner < self.camera

    def load_flow(self, sequence: str, frame: int, frame_next: int) -> tuple[np.ndarray, np.ndarray] | None:
        if not self.flow_files:
            return None
        if frame_next != frame + 1:
            raise ValueError(f"flow files hold consecutive pairs only, asked for ({frame}, {frame_next})")
        path = self._folders[sequence] / f"flow_{self.camera}" / f"{frame:06d}.npy"
        flow = read_npy(path).astype(np.float32)
        if flow.shape != (2, *self.native_size(sequence)):
            raise ValueError(
                f"{path}: flow of shape {flow.shape}, expected (2, {self.native_size(sequence)})"
            )
        return flow, np.isfinite(flow).all(axis=0)
