"""DISCOMAN reader (the paper's synthetic indoor dataset, renderer output layout).

Layout of one trajectory folder (e.g. ``train/000001``)::

    0_traj.json            optional (the ground truth): {"trajectory": {"delta_time": 1/150, "frames":
                           [{"id": "000000", "state": {"global": {"orientation": [w, x, y, z],
                           "position": [x, y, z]}}}, ...]}}
    <id>_raycast.jpg       RGB render (640x360)
    <id>_depth.png         16-bit depth in millimetres, 0 = no value

The JSON has one entry per rendered frame (150 Hz); the images exist for every ``frame_step``-th
(5: 30 Hz, as the authors' parser kept). A folder of renders without ``0_traj.json`` is a sequence
without ground truth and without times; its frames are its ``*_raycast.jpg`` files in id order. The
intrinsics are in neither the files nor the public code:
the user passes ``camera_matrix``.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from kornia.geometry.conversions import quaternion_to_rotation_matrix

from movo.data.base import FramePairDataset, split_depth_argument
from movo.data.io import check_image_sizes, read_depth_png, read_image, read_json
from movo.data.pairs import sequence_name

__all__ = ["DISCOMAN_TO_MOVO_CAMERA", "Discoman", "read_discoman_trajectory"]

#: ``T_body_cam``: movo's camera axes (x right, y down, z forward) expressed in the renderer's body
#: axes (x left, y up, z forward). A rotation by pi about the common z axis.
DISCOMAN_TO_MOVO_CAMERA = np.diag([-1.0, -1.0, 1.0, 1.0])
#: Largest accepted |norm - 1| of a stored quaternion, as :func:`movo.metrics.read_trajectory` accepts in
#: TUM files (the renderer's float32 quaternions are unit to about 1e-7).
_QUATERNION_NORM_TOLERANCE = 1e-3


def read_discoman_trajectory(path: str | os.PathLike) -> tuple[list[str], np.ndarray]:
    """Read ``0_traj.json``: frame ids and the renderer's body-to-world poses ``(N, 4, 4)`` float64.

    The poses are as stored (y-up world, the renderer's body axes); :class:`Discoman` converts them to
    movo's camera convention.
    """
    path = Path(path)
    return _parse_trajectory(read_json(path), path)


def _parse_trajectory(data: Any, path: Path) -> tuple[list[str], np.ndarray]:
    try:
        frames = data["trajectory"]["frames"]
    except (KeyError, TypeError) as error:
        raise ValueError(f"{path}: no trajectory.frames list") from error
    ids, poses = [], []
    for index, frame in enumerate(frames):
        try:
            state = frame["state"]["global"]
            q = np.asarray(state["orientation"], dtype=np.float64)  # (w, x, y, z)
            t = np.asarray(state["position"], dtype=np.float64)
            ids.append(str(frame["id"]))
        except (KeyError, TypeError) as error:
            raise ValueError(f"{path}: frame {index} lacks id or global orientation/position") from error
        except ValueError as error:  # text, or ragged lists
            raise ValueError(
                f"{path}: frame {index}: orientation/position are not numbers ({error})"
            ) from None
        if q.shape != (4,) or t.shape != (3,) or not np.isfinite(q).all() or not np.isfinite(t).all():
            raise ValueError(f"{path}: frame {index} has a bad orientation {q} or position {t}")
        norm = np.linalg.norm(q)
        if abs(norm - 1.0) > _QUATERNION_NORM_TOLERANCE:
            raise ValueError(
                f"{path}: frame {index} (id {ids[-1]}): orientation {q.tolist()} is not a unit quaternion "
                f"(norm {norm:.6g})"
            )
        pose = np.eye(4)
        pose[:3, :3] = quaternion_to_rotation_matrix(torch.from_numpy(q / norm)).numpy()
        pose[:3, 3] = t
        poses.append(pose)
    if not poses:
        raise ValueError(f"{path}: the trajectory has no frames")
    return ids, np.stack(poses)


def _delta_time(data: Any, path: Path) -> float | None:
    """The JSON's seconds per entry, or ``None`` when it has no ``delta_time``."""
    value = data["trajectory"].get("delta_time")
    if value is None:
        return None
    if not isinstance(value, int | float) or isinstance(value, bool) or not 0 < value < float("inf"):
        raise ValueError(f"{path}: trajectory.delta_time must be a positive number, got {value!r}")
    return float(value)


class Discoman(FramePairDataset):
    """DISCOMAN frame pairs in movo's sample schema.

    **Convention:** the JSON's ``state.global`` is the body-to-world pose of the camera in a y-up world
    (orientation (w, x, y, z), Kornia's order) whose body axes are x left, y up, z forward: the body moves
    along its +z (forward) and the sample's images agree with that reading (a yaw whose quaternion turns
    +z towards −x shows the scene moving left in the images, i.e. a turn to the right). movo's camera is
    x right, y down, z forward, so ``T_w_c = T_w_body · diag(−1, −1, 1, 1)``
    (``DISCOMAN_TO_MOVO_CAMERA``); the world frame stays the renderer's y-up one (only relative poses
    matter for odometry). Frames are the every-``frame_step``-th JSON entries (frame index k is id
    ``k·frame_step``), at ``timestamp`` = entry index · ``delta_time`` seconds; depth is millimetres /
    1000. A folder without ``0_traj.json`` has no ground truth (samples without ``T_rel`` / ``pose``,
    :meth:`~movo.data.FramePairDataset.trajectory` raises
    :class:`~movo.data.MissingGroundTruthError`) and no times.

    Args:
        root: a trajectory folder (with ``0_traj.json``, or only ``*_raycast.jpg`` renders) or a folder
            of them (searched recursively).
        camera_matrix: ``(3, 3)`` K of the native renders.
        sequences: names (folder paths relative to ``root``) to keep; default all.
        frame_step: JSON entries per image (5: 150 Hz poses, 30 Hz images).
        depth: ``"files"`` (the depth renders; ``"auto"`` means the same), ``None``, or a depth source
            called on each image.
        flow: a flow estimator, its name (``"dis"``, ...), or ``None`` (the layout has no flow files).
        image_size, stride, step: as for every reader (the paper: 90x160, ``stride=2, step=2``).
        depth_scale: raw depth units per metre.
    """

    def __init__(
        self,
        root: str | os.PathLike,
        camera_matrix: Any,
        sequences: Sequence[str | int] | None = None,
        frame_step: int = 5,
        depth: str | None = "files",
        flow: Any = None,
        image_size: tuple[int, int] | None = None,
        stride: int = 1,
        step: int = 1,
        depth_scale: float = 1000.0,
    ) -> None:
        if flow == "files":
            raise ValueError("flow='files': the DISCOMAN layout has no flow files; pass a flow estimator")
        depth, source = split_depth_argument(depth, ("auto", "files"))
        super().__init__(image_size, stride, step, flow, source)
        if not isinstance(frame_step, int) or frame_step < 1:
            raise ValueError(f"frame_step must be a positive int, got {frame_step!r}")
        K = np.asarray(torch.as_tensor(camera_matrix, dtype=torch.float64).numpy())
        if K.shape != (3, 3) or not np.isfinite(K).all() or K[0, 0] <= 0 or K[1, 1] <= 0:
            raise ValueError(f"camera_matrix must be a 3x3 K with positive focal lengths, got {K.tolist()}")
        self.root = Path(root)
        if not self.root.is_dir():
            raise FileNotFoundError(f"DISCOMAN root not found: {self.root}")
        self.depth = None if depth is None else "files"
        self.depth_scale = float(depth_scale)
        self.frame_step = frame_step
        self._K = K
        self._folders: dict[str, Path] = {}
        self._ids: dict[str, list[str]] = {}
        folders = {f.parent for f in self.root.rglob("0_traj.json")}
        folders |= {f.parent for f in self.root.rglob("*_raycast.jpg")}  # renders without ground truth
        if not folders:
            raise FileNotFoundError(f"no DISCOMAN trajectory (0_traj.json) or renders under {self.root}")
        found = {f.relative_to(self.root).as_posix(): f for f in sorted(folders)}  # "." for root itself
        if sequences is None:
            names = list(found)
        else:
            names = [sequence_name(s) for s in sequences]
            missing = [name for name in names if name not in found]
            if missing:
                hint = ""
                if any(isinstance(s, int) for s in sequences):
                    hint = " (YAML reads unquoted numbers such as 000010 as integers: quote the names)"
                raise FileNotFoundError(
                    f"no 0_traj.json or *_raycast.jpg renders for sequences {missing} under {self.root}{hint}"
                )
        for name in names:
            if (found[name] / "0_traj.json").is_file():
                self._add_sequence(name, found[name] / "0_traj.json")
            else:
                self._add_renders(name, found[name])
        self._finish()

    def _add_renders(self, name: str, folder: Path) -> None:
        suffix = "_raycast.jpg"
        ids = sorted(p.name[: -len(suffix)] for p in folder.glob(f"*{suffix}"))
        self._check_files(folder, ids, f"{folder} (no 0_traj.json)")
        self._folders[name] = folder
        self._ids[name] = ids
        self._poses[name] = None
        self._num_frames[name] = len(ids)

    def _check_files(self, folder: Path, ids: list[str], source: str) -> None:
        for frame_id in ids:
            for path in [folder / f"{frame_id}_raycast.jpg"] + (
                [folder / f"{frame_id}_depth.png"] if self.depth is not None else []
            ):
                if not path.is_file():
                    raise FileNotFoundError(f"{source} lists frame {frame_id}: {path} missing")

    def _add_sequence(self, name: str, json_path: Path) -> None:
        folder = json_path.parent
        data = read_json(json_path)
        ids, T_w_body = _parse_trajectory(data, json_path)
        delta_time = _delta_time(data, json_path)
        entries = np.arange(len(ids))[:: self.frame_step]
        ids, T_w_body = ids[:: self.frame_step], T_w_body[:: self.frame_step]
        self._check_files(folder, ids, f"{json_path} (frame_step {self.frame_step})")
        images = sorted(folder.glob("*_raycast.jpg"))
        if len(images) != len(ids):
            raise ValueError(
                f"{len(images)} images in {folder} but {len(ids)} poses in {json_path} "
                f"at frame_step={self.frame_step}"
            )
        self._sizes[name] = check_image_sizes([folder / f"{frame_id}_raycast.jpg" for frame_id in ids])
        self._folders[name] = folder
        self._ids[name] = ids
        self._poses[name] = T_w_body @ DISCOMAN_TO_MOVO_CAMERA
        self._times[name] = None if delta_time is None else entries * delta_time
        self._num_frames[name] = len(ids)

    def frame_ids(self, sequence: str) -> list[str]:
        """The file ids (``"000005"`` ...) of the frames of a sequence."""
        self._check_sequence(sequence)
        return list(self._ids[sequence])

    def native_camera_matrix(self, sequence: str) -> np.ndarray:
        return self._K.copy()

    def load_image(self, sequence: str, frame: int) -> np.ndarray:
        return read_image(self._folders[sequence] / f"{self._ids[sequence][frame]}_raycast.jpg")

    def load_depth(self, sequence: str, frame: int) -> torch.Tensor | None:
        if self.depth is None:
            return None
        path = self._folders[sequence] / f"{self._ids[sequence][frame]}_depth.png"
        return self._depth_from_file(sequence, frame, path, read_depth_png(path, self.depth_scale))
