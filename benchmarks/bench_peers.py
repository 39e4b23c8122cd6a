"""movo odometry against the tools users already have: one process, the same frames, one evaluation.

    python benchmarks/bench_peers.py --dataset tum --root $MOVO_TEST_DATA/real/tum_rgbd \\
        --sequences rgbd_dataset_freiburg1_rpy_200frames --size 240 320 [--json OUT.json]
    python benchmarks/bench_peers.py --dataset kitti \\
        --root $MOVO_TEST_DATA/real/kitti_odom_01_000000-000050 --size 96 320

Every row is one trajectory of all frames of a sequence, from the identity, chained from the row's
relative poses, and scored by :func:`movo.metrics.score_odometry`: ATE (SE(3)-aligned RMSE of positions),
RPE over one frame (RMSE, translation in mm, rotation in deg), and for TUM the RPE over 1 s (TUM
``evaluate_rpe.py``'s pairs, m/s and deg/s). TUM rows are scored twice: against the mocap file, each frame
paired with the mocap pose nearest in time within 0.02 s (TUM ``associate.py``'s rule), and against the
ground truth interpolated at the frame times (what ``movo odometry``'s ``metrics.json`` scores). KITTI
rows against its poses (equal frame ids).

Every row reads its frames through movo's reader of the dataset (``movo.data.TumRgbd``,
``KittiOdometry``, ``FrameFolder``) at the row's size: the same RGB, the same depth (TUM: Kinect; KITTI: the
reader's StereoSGBM of the left/right pair, :class:`movo.data.StereoSGBMDepth`) and the same intrinsics
for every tool. The rows (``--movo-methods``, ``--peers``), each at the native size and at ``--size``:

- ``standing still``: the identity for every pair.
- movo: :func:`movo.odometry`'s loop with DIS flow and a method of :data:`MOVO_METHODS`, a name of
  :func:`movo.vo.build_method` (``checkpoint`` / ``hybrid`` with ``--checkpoint`` / ``--prior``), or
  ``module:factory`` (a callable returning a method). A method may flag the pairs it failed on in an
  attribute ``failed_pairs`` (pair indices or a boolean mask over the sequence's pairs, read after the
  run); non-finite poses count as failed and become the identity.
- OpenCV 5 ``cv2.Odometry`` (``opencv-python-headless``, the ``opencv`` extra), types RGB (photometric,
  with the first frame's depth), DEPTH (ICP) and RGB_DEPTH, ``OdometryAlgoType_COMMON``, OpenCV's
  default settings but the camera matrix; on KITTI the depth range and motion bounds of a car
  (:data:`KITTI_LIMITS`: depth to 80 m, KITTI's usual depth cap, and up to 3 m per frame).
- Open3D ``o3d.pipelines.odometry.compute_rgbd_odometry`` (the ``peers`` extra), colour term and hybrid
  term, Open3D's default ``OdometryOption`` (depth to 3 m, as for its own TUM example), on KITTI to 80 m.
- ORB + PnP (:func:`orb_pnp`, written here): ORB with 2000 features per frame, brute-force Hamming
  matches kept when they pass Lowe's ratio test (0.8) and the reverse match agrees (cross check); the
  3-D points are frame t's keypoints at their depth (nearest pixel, > 0); ``cv2.solvePnPRansac`` (200
  iterations, 2 px reprojection threshold, confidence 0.999) and ``cv2.solvePnPRefineLM`` on its
  inliers; a pair with fewer than 10 inliers fails.

A failed pair (the tool says so, or gives a non-finite pose) becomes the identity and is counted.
Frames/s = pairs / wall time of the row, frames read and decoded, depth and flow computed included; the
load average (1 min) at the end of each row is printed beside it: on a shared machine, compare rows within
one run. Each tool's pose convention is checked against ground truth in tests/benchmarks/test_peers.py.
Open3D 0.20's wheel loads ``libusb-1.0.so.0`` at import: either Debian's ``libusb-1.0-0`` package, or the
``libusb-package`` wheel (in the ``peers`` extra), whose library :func:`import_open3d` loads first.

To add a movo method to the table: one line in :data:`MOVO_METHODS`, or ``--movo-methods module:factory``.
"""

from __future__ import annotations

import argparse
import importlib
import json
import math
import os
import sys
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

#: movo methods by name: name -> factory of a method (a callable batch -> (B, 4, 4) T_rel). Add a line to
#: benchmark a new method; other names go to movo.vo.build_method.
MOVO_METHODS: dict[str, Callable[[], Any]] = {
    "least_squares": lambda: _vo().build_method("least_squares"),
    "direct": lambda: _vo().build_method("direct"),
    "direct_stereo": lambda: _vo().build_method("direct", stereo=True),
    # DirectMethod's default start is the solver with its START_SETTINGS, as build_method's
    "direct_pairs": lambda: _vo().DirectMethod(keyframes=False),
    "direct_unfused": lambda: _vo().DirectMethod(fuse=False),
    # the keyframe tracker as it was before the revisits: no revisit, the full schedule for every pair
    "direct_no_revisit": lambda: _vo().DirectMethod(revisit=False, pair_iterations=None),
}

#: OpenCV / Open3D settings on KITTI (metres): a Kinect's 4 m depth range would drop every point.
KITTI_LIMITS = {"max_depth": 80.0, "max_translation": 3.0}

#: ORB + PnP parameters (see the module docstring).
ORB_PNP = {
    "features": 2000,
    "ratio": 0.8,
    "iterations": 200,
    "reprojection": 2.0,
    "confidence": 0.999,
    "min_inliers": 10,
}


def _vo():
    import movo.vo

    return movo.vo


def _load() -> float:
    return os.getloadavg()[0]


# -- frames ----------------------------------------------------------------------------------------------
class FirstFrames:
    """The first ``count`` frames of one sequence of a movo reader (everything else delegated to it)."""

    def __init__(self, dataset: Any, sequence: str, count: int | None = None) -> None:
        self.dataset = dataset
        self.sequence = sequence
        total = dataset.num_frames(sequence)
        self.count = total if count is None else min(int(count), total)
        if self.count < 2:
            raise ValueError(f"sequence {sequence}: {self.count} frames; at least 2 are needed")

    def __getattr__(self, name: str) -> Any:
        return getattr(self.dataset, name)

    @property
    def sequences(self) -> list[str]:
        return [self.sequence]

    def num_frames(self, sequence: str) -> int:
        return self.count

    def timestamps(self, sequence: str) -> np.ndarray | None:
        times = self.dataset.timestamps(sequence)
        return None if times is None else times[: self.count]

    def trajectory(self, sequence: str) -> np.ndarray:
        return self.dataset.trajectory(sequence)[: self.count]


@dataclass
class Frames:
    """What a peer reads of a frame: RGB / grey uint8, metric z-depth (0 = unknown), K; all from movo's
    reader at its output size."""

    dataset: Any
    sequence: str
    count: int
    kind: str  # "tum", "kitti" or "folder"

    @property
    def size(self) -> tuple[int, int]:
        return tuple(self.dataset.output_size(self.sequence))

    @property
    def camera_matrix(self) -> np.ndarray:
        return self.dataset.camera_matrix(self.sequence).double().numpy()

    def rgb(self, frame: int) -> np.ndarray:
        image = self.dataset.image(self.sequence, frame).permute(1, 2, 0).numpy()
        return np.clip(np.rint(image * 255.0), 0, 255).astype(np.uint8)

    def gray(self, frame: int) -> np.ndarray:
        import cv2

        return cv2.cvtColor(self.rgb(frame), cv2.COLOR_RGB2GRAY)

    def depth(self, frame: int) -> np.ndarray:
        depth = self.dataset.load_depth(self.sequence, frame)
        if depth is None:
            raise ValueError(f"sequence {self.sequence}: no depth source; the peers need depth")
        return np.ascontiguousarray(depth[0].numpy(), dtype=np.float32)


# -- peers: frames -> (N-1, 4, 4) T_rel (pose of camera t+1 in camera t), (N-1,) failed ---------------------
def _identity_pairs(count: int) -> tuple[np.ndarray, np.ndarray]:
    return np.eye(4)[None].repeat(count - 1, 0), np.zeros(count - 1, dtype=bool)


def standing_still(frames: Frames) -> tuple[np.ndarray, np.ndarray]:
    """The identity for every pair: the floor any method must beat."""
    return _identity_pairs(frames.count)


def _rigid_inverse(T: np.ndarray) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = T[:3, :3].T
    out[:3, 3] = -T[:3, :3].T @ T[:3, 3]
    return out


def opencv_odometry(frames: Frames, kind: str) -> tuple[np.ndarray, np.ndarray]:
    """OpenCV 5 ``cv2.Odometry`` of type ``kind`` ("RGB", "DEPTH", "RGB_DEPTH") on consecutive frames.

    ``compute(src, dst)`` returns ``Rt`` with ``Rt · X_src = X_dst`` (a point of camera t in camera t+1
    coordinates), so ``T_rel = inv(Rt)``.
    """
    import cv2

    odometry_type = {
        "RGB": cv2.OdometryType_RGB,
        "DEPTH": cv2.OdometryType_DEPTH,
        "RGB_DEPTH": cv2.OdometryType_RGB_DEPTH,
    }[kind]
    settings = cv2.OdometrySettings()
    settings.setCameraMatrix(frames.camera_matrix.astype(np.float32))
    if frames.kind == "kitti":
        settings.setMaxDepth(KITTI_LIMITS["max_depth"])
        settings.setMaxTranslation(KITTI_LIMITS["max_translation"])
    odometry = cv2.Odometry(odometry_type, settings, cv2.OdometryAlgoType_COMMON)

    def frame(index: int):
        depth = frames.depth(index)
        made = cv2.OdometryFrame(depth) if kind == "DEPTH" else cv2.OdometryFrame(depth, frames.gray(index))
        odometry.prepareFrame(made)
        return made

    poses, failed = _identity_pairs(frames.count)
    previous = frame(0)
    for index in range(1, frames.count):
        current = frame(index)
        ok, Rt = odometry.compute(previous, current)
        Rt = np.asarray(Rt, dtype=np.float64)
        if ok and Rt.shape == (4, 4) and np.all(np.isfinite(Rt)):
            poses[index - 1] = _rigid_inverse(Rt)
        else:
            failed[index - 1] = True
        previous = current
    return poses, failed


def import_open3d() -> Any:
    """``open3d``, loading libusb-1.0 from the ``libusb-package`` wheel first where the system lacks it.

    Raises:
        ImportError: Open3D is not installed, or libusb-1.0 is found nowhere.
    """
    try:
        import open3d
    except ImportError as error:
        if "libusb" not in str(error):
            raise
        try:
            import ctypes

            import libusb_package
        except ImportError:
            raise ImportError(
                f"{error}: install Debian's libusb-1.0-0, or the libusb-package wheel (the peers extra)"
            ) from None
        # the wheel's file is libusb-1.0.so with the soname libusb-1.0.so.0: loaded globally first, it
        # satisfies open3d's dependency (LD_LIBRARY_PATH would not: the file name differs)
        ctypes.CDLL(str(libusb_package.get_library_path()), mode=ctypes.RTLD_GLOBAL)
        import open3d
    return open3d


def open3d_odometry(frames: Frames, term: str) -> tuple[np.ndarray, np.ndarray]:
    """Open3D ``compute_rgbd_odometry`` with the ``"color"`` or ``"hybrid"`` term, source t, target t+1.

    Open3D returns the transform of source points into the target camera, ``X_t+1 = T · X_t``, so
    ``T_rel = inv(T)``.
    """
    o3d = import_open3d()
    height, width = frames.size
    K = frames.camera_matrix
    intrinsic = o3d.camera.PinholeCameraIntrinsic(width, height, K[0, 0], K[1, 1], K[0, 2], K[1, 2])
    option = o3d.pipelines.odometry.OdometryOption()
    depth_max = option.depth_max
    if frames.kind == "kitti":
        option = o3d.pipelines.odometry.OdometryOption(depth_max=KITTI_LIMITS["max_depth"])
        depth_max = KITTI_LIMITS["max_depth"]
    jacobian = {
        "color": o3d.pipelines.odometry.RGBDOdometryJacobianFromColorTerm,
        "hybrid": o3d.pipelines.odometry.RGBDOdometryJacobianFromHybridTerm,
    }[term]()

    def frame(index: int):
        color = o3d.geometry.Image(np.ascontiguousarray(frames.rgb(index)))
        depth = o3d.geometry.Image(frames.depth(index))
        return o3d.geometry.RGBDImage.create_from_color_and_depth(
            color, depth, depth_scale=1.0, depth_trunc=depth_max, convert_rgb_to_intensity=True
        )

    poses, failed = _identity_pairs(frames.count)
    previous = frame(0)
    for index in range(1, frames.count):
        current = frame(index)
        ok, T, _ = o3d.pipelines.odometry.compute_rgbd_odometry(
            previous, current, intrinsic, np.eye(4), jacobian, option
        )
        T = np.asarray(T, dtype=np.float64)
        if ok and np.all(np.isfinite(T)):
            poses[index - 1] = _rigid_inverse(T)
        else:
            failed[index - 1] = True
        previous = current
    return poses, failed


def orb_pnp(frames: Frames) -> tuple[np.ndarray, np.ndarray]:
    """ORB features + PnP with frame t's depth (parameters :data:`ORB_PNP`, see the module docstring).

    ``solvePnP`` gives the pose of frame t's points in camera t+1 (``X_t+1 = R X_t + t``), so
    ``T_rel = inv([R | t])``.
    """
    import cv2

    p = ORB_PNP
    orb = cv2.ORB_create(nfeatures=p["features"])
    matcher = cv2.BFMatcher(cv2.NORM_HAMMING)
    K = frames.camera_matrix
    K_inv = np.linalg.inv(K)

    def features(index: int):
        keypoints, descriptors = orb.detectAndCompute(frames.gray(index), None)
        points = np.array([k.pt for k in keypoints], dtype=np.float64).reshape(-1, 2)
        return points, descriptors, frames.depth(index)

    poses, failed = _identity_pairs(frames.count)
    previous = features(0)
    height, width = frames.size
    for index in range(1, frames.count):
        current = features(index)
        (points0, descriptors0, depth0), (points1, descriptors1, _) = previous, current
        previous = current
        if descriptors0 is None or descriptors1 is None or len(descriptors0) < 2 or len(descriptors1) < 2:
            failed[index - 1] = True
            continue
        backward = {m.queryIdx: m.trainIdx for m in matcher.match(descriptors1, descriptors0)}
        kept = []
        for pair in matcher.knnMatch(descriptors0, descriptors1, k=2):
            if len(pair) == 2 and pair[0].distance < p["ratio"] * pair[1].distance:
                if backward.get(pair[0].trainIdx) == pair[0].queryIdx:
                    kept.append((pair[0].queryIdx, pair[0].trainIdx))
        if len(kept) < p["min_inliers"]:
            failed[index - 1] = True
            continue
        first, second = (np.array(k) for k in zip(*kept))
        columns = np.clip(np.rint(points0[first, 0]).astype(int), 0, width - 1)
        rows = np.clip(np.rint(points0[first, 1]).astype(int), 0, height - 1)
        z = depth0[rows, columns].astype(np.float64)
        has_depth = z > 0
        if has_depth.sum() < p["min_inliers"]:
            failed[index - 1] = True
            continue
        pixels = np.c_[points0[first[has_depth]], np.ones(int(has_depth.sum()))]
        points3d = (pixels @ K_inv.T) * z[has_depth, None]
        image_points = points1[second[has_depth]]
        ok, rvec, tvec, inliers = cv2.solvePnPRansac(
            points3d,
            image_points,
            K,
            None,
            iterationsCount=p["iterations"],
            reprojectionError=p["reprojection"],
            confidence=p["confidence"],
        )
        if not ok or inliers is None or len(inliers) < p["min_inliers"]:
            failed[index - 1] = True
            continue
        inliers = inliers.ravel()
        rvec, tvec = cv2.solvePnPRefineLM(points3d[inliers], image_points[inliers], K, None, rvec, tvec)
        pose = np.eye(4)
        pose[:3, :3] = cv2.Rodrigues(rvec)[0]
        pose[:3, 3] = tvec.ravel()
        if np.all(np.isfinite(pose)):
            poses[index - 1] = _rigid_inverse(pose)
        else:
            failed[index - 1] = True
    return poses, failed


@dataclass(frozen=True)
class Peer:
    """A tool of the table: its label, the function, and the module it needs."""

    label: str
    run: Callable[[Frames], tuple[np.ndarray, np.ndarray]]
    needs: str | None = None


def _opencv_version() -> str:
    try:
        import cv2

        return f"OpenCV {cv2.__version__}"
    except ImportError:
        return "OpenCV"


PEERS: dict[str, Peer] = {
    "standing_still": Peer("standing still", standing_still),
    "opencv_rgb": Peer("{opencv} `cv2.Odometry` RGB", lambda f: opencv_odometry(f, "RGB"), "cv2"),
    "opencv_depth": Peer("{opencv} `cv2.Odometry` DEPTH (ICP)", lambda f: opencv_odometry(f, "DEPTH"), "cv2"),
    "opencv_rgb_depth": Peer(
        "{opencv} `cv2.Odometry` RGB_DEPTH", lambda f: opencv_odometry(f, "RGB_DEPTH"), "cv2"
    ),
    "open3d_color": Peer(
        "{open3d} `compute_rgbd_odometry` colour term", lambda f: open3d_odometry(f, "color"), "open3d"
    ),
    "open3d_hybrid": Peer(
        "{open3d} `compute_rgbd_odometry` hybrid term", lambda f: open3d_odometry(f, "hybrid"), "open3d"
    ),
    "orb_pnp": Peer("ORB 2000 + `solvePnPRansac` + LM refine", orb_pnp, "cv2"),
}


def peer_available(name: str) -> str | None:
    """``None`` when the peer can run here, else why not."""
    needs = PEERS[name].needs
    if needs is None:
        return None
    try:
        if needs == "open3d":
            import_open3d()
        else:
            importlib.import_module(needs)
    except ImportError as error:
        return f"{needs} is not installed ({error})"
    return None


# -- movo's methods ----------------------------------------------------------------------------------------
def resolve_movo_method(spec: str, checkpoint: Path | None = None, prior: Path | None = None) -> Any:
    """A movo method from a name of :data:`MOVO_METHODS`, of :func:`movo.vo.build_method`, or
    ``module:factory``."""
    if spec in MOVO_METHODS:
        return MOVO_METHODS[spec]()
    if ":" in spec:
        module, _, attribute = spec.partition(":")
        return getattr(importlib.import_module(module), attribute)()
    # --checkpoint for the methods with a network, --prior for the hybrid: one command can run all rows
    return _vo().build_method(
        spec,
        checkpoint=checkpoint if spec in ("checkpoint", "hybrid") else None,
        prior=prior if spec == "hybrid" else None,
    )


class _CountFailures:
    """A movo method whose non-finite poses become the identity and are counted (``movo.vo.relative_poses``
    refuses them: here a failed pair is one row of the table, not the end of the run)."""

    def __init__(self, method: Any) -> None:
        self.method = method
        self.needs_depth = getattr(method, "needs_depth", True)
        self.name = getattr(method, "name", type(method).__name__)
        self.failed_frames: list[int] = []

    def __call__(self, batch: dict[str, Any]) -> Any:
        import torch

        T = self.method(batch).detach().double().cpu()
        bad = ~torch.isfinite(T).all(dim=-1).all(dim=-1)
        if bool(bad.any()):
            T = torch.where(bad[:, None, None], torch.eye(4, dtype=T.dtype), T)
            self.failed_frames += [int(f) for f in batch["frame"][bad]]
        return T

    def resume_frame(self, done: int) -> int:
        own = getattr(self.method, "resume_frame", None)
        return own(done) if callable(own) else done


def movo_odometry(dataset: Any, method: Any) -> tuple[np.ndarray, np.ndarray]:
    """The relative poses of :func:`movo.odometry` (its loop :func:`movo.vo.relative_poses`, DIS flow) and
    the failed pairs: non-finite poses (made the identity) and those the method counted itself."""
    from movo.data import build_flow_estimator

    counting = _CountFailures(method)
    T_rel = _vo().relative_poses(dataset, dataset.sequences[0], counting, build_flow_estimator("dis"))
    failed = np.zeros(len(T_rel), dtype=bool)
    failed[counting.failed_frames] = True
    flagged = getattr(method, "failed_pairs", None)
    if flagged is not None:
        flagged = np.asarray(flagged)
        if flagged.dtype == bool:
            if flagged.shape != failed.shape:
                raise ValueError(f"failed_pairs: a mask of {flagged.shape} for {len(failed)} pairs")
            failed |= flagged
        else:
            failed[flagged.astype(np.int64)] = True
    return T_rel, failed


# -- evaluation and the table -----------------------------------------------------------------------------
@dataclass
class Row:
    sequence: str
    method: str
    size: str
    scores: dict[str, Any]
    frames_per_second: float
    failed: int
    load: float
    interpolated: dict[str, Any] | None = None
    extra: dict[str, Any] = field(default_factory=dict)


def ground_truths(kind: str, root: Path, dataset: Any, sequence: str) -> dict[str, Any]:
    """The references of a sequence: ``"nearest"`` (TUM mocap file) and/or ``"interpolated"`` / frame ids."""
    from movo.metrics import Trajectory, read_trajectory

    times = dataset.timestamps(sequence)
    gt = dataset.trajectory(sequence)
    out = {}
    if kind == "tum":
        folder = root if (root / "rgb.txt").is_file() else root / sequence
        out["nearest"] = read_trajectory(folder / "groundtruth.txt")
    if times is not None:
        out["interpolated"] = Trajectory(poses=gt, timestamps=times, format="tum")
    else:
        out["frames"] = Trajectory(poses=gt, frames=np.arange(len(gt)), format="kitti")
    return out


def score(T_rel: np.ndarray, times: np.ndarray | None, references: dict[str, Any]) -> dict[str, dict]:
    from movo.metrics import score_odometry
    from movo.vo import to_trajectory

    estimate = to_trajectory(T_rel, times)
    return {name: score_odometry(estimate, reference).as_dict() for name, reference in references.items()}


def _cell(value: float, scale: float = 1.0, digits: int = 4) -> str:
    return "" if value is None or not math.isfinite(value) else f"{value * scale:.{digits}g}"


def markdown(rows: list[Row], timed: bool) -> list[str]:
    """The table: headline scores (nearest mocap stamp for TUM), the interpolated variant beside them."""
    header = ["method", "size", "ATE (m)", "RPE_t (mm)", "RPE_r (deg)"]
    if timed:
        header += ["RPE 1 s (m/s)", "RPE 1 s (deg/s)", "interp.: ATE / RPE_t / RPE_r"]
    header += ["frames/s", "failed pairs", "load"]
    lines = ["| " + " | ".join(header) + " |", "|" + " --- |" * len(header)]
    for row in rows:
        s = row.scores
        cells = [row.method, row.size, _cell(s["ate"]), _cell(s["rpe_t"], 1000, 3), _cell(s["rpe_r"], 1, 3)]
        if timed:
            i = row.interpolated or {}
            cells += [
                _cell(s["rpe_t_per_second"], 1, 3),
                _cell(s["rpe_r_per_second"], 1, 3),
                f"{_cell(i.get('ate', math.nan))} / {_cell(i.get('rpe_t', math.nan), 1000, 3)} / "
                f"{_cell(i.get('rpe_r', math.nan), 1, 3)}",
            ]
        fps = "" if row.method == "standing still" else f"{row.frames_per_second:.3g}"
        cells += [fps, str(row.failed), f"{row.load:.2f}"]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


# -- the run ----------------------------------------------------------------------------------------------
def build_dataset(kind: str, root: Path, sequence: str | None, size: tuple[int, int] | None) -> Any:
    import movo.data as data

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # TUM excerpts list frames they do not ship
        if kind == "tum":
            return data.TumRgbd(root, sequences=None if sequence is None else [sequence], image_size=size)
        if kind == "kitti":
            kwargs = {} if sequence is None or sequence == root.name else {"sequences": [sequence]}
            return data.KittiOdometry(root, camera=0, depth="stereo", image_size=size, **kwargs)
        kwargs = {} if sequence is None else {"sequences": [sequence]}
        return data.FrameFolder(root, image_size=size, **kwargs)


def _sizes(args: argparse.Namespace) -> list[tuple[int, int] | None]:
    sizes: list[tuple[int, int] | None] = []
    if "native" in args.sizes:
        sizes.append(None)
    if "reduced" in args.sizes and args.size is not None:
        sizes.append(tuple(args.size))
    return sizes


def run_sequence(args: argparse.Namespace, sequence: str | None) -> list[Row]:
    base = build_dataset(args.dataset, args.root, sequence, None)
    name = base.sequences[0]
    subset = FirstFrames(base, name, args.frames)
    references = ground_truths(args.dataset, args.root, subset, name)
    times = subset.timestamps(name)
    headline = "nearest" if "nearest" in references else next(iter(references))
    rows: list[Row] = []

    def add(method: str, size_label: str, T_rel: np.ndarray, failed: np.ndarray, seconds: float) -> None:
        scored = score(T_rel, times, references)
        row = Row(
            sequence=name,
            method=method,
            size=size_label,
            scores=scored[headline],
            frames_per_second=len(T_rel) / seconds if seconds > 0 else math.nan,
            failed=int(np.sum(failed)),
            load=_load(),
            interpolated=scored.get("interpolated") if headline != "interpolated" else None,
        )
        rows.append(row)
        print(
            f"  {name} | {method} | {size_label}: ATE {row.scores['ate']:.4g} m, RPE_t "
            f"{row.scores['rpe_t'] * 1000:.3g} mm, RPE_r {row.scores['rpe_r']:.3g} deg, "
            f"{row.frames_per_second:.3g} frames/s, {row.failed} failed, load {row.load:.2f}",
            file=sys.stderr,
            flush=True,
        )

    peers = [p for p in args.peers if p != "standing_still"]
    if "standing_still" in args.peers:
        add("standing still", "", *standing_still(Frames(subset, name, subset.count, args.dataset)), 1.0)
    for size in _sizes(args):
        dataset = FirstFrames(build_dataset(args.dataset, args.root, sequence, size), name, args.frames)
        height, width = dataset.output_size(name)
        label = "native" if size is None else f"{height}x{width}"
        for spec in args.movo_methods:
            method = resolve_movo_method(spec, args.checkpoint, args.prior)
            own = getattr(method, "image_size", None)
            if own is not None and tuple(own) != (height, width):
                continue  # a network runs at its own size: one row, at the size that matches it
            start = time.perf_counter()
            T_rel, failed = movo_odometry(dataset, method)
            add(f"movo `{spec}`", label, T_rel, failed, time.perf_counter() - start)
        for peer in peers:
            frames = Frames(dataset, name, dataset.count, args.dataset)
            start = time.perf_counter()
            T_rel, failed = PEERS[peer].run(frames)
            add(_peer_label(peer), label, T_rel, failed, time.perf_counter() - start)
    return rows


def _peer_label(name: str) -> str:
    open3d = "Open3D"
    if PEERS[name].needs == "open3d":
        open3d = f"Open3D {import_open3d().__version__}"
    return PEERS[name].label.format(opencv=_opencv_version(), open3d=open3d)


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--dataset", required=True, choices=("tum", "kitti", "folder"), help="reader of --root"
    )
    parser.add_argument("--root", required=True, type=Path, help="dataset folder")
    parser.add_argument("--sequences", nargs="+", help="sequences (default: every sequence of --root)")
    parser.add_argument("--frames", type=int, help="use the first N frames of each sequence")
    parser.add_argument("--size", nargs=2, type=int, metavar=("H", "W"), help="the reduced size of the rows")
    parser.add_argument(
        "--sizes",
        nargs="+",
        choices=("native", "reduced"),
        default=["native", "reduced"],
        help="run the rows at the native size, at --size, or both",
    )
    parser.add_argument(
        "--movo-methods",
        nargs="*",
        default=["least_squares"],
        help="movo methods: names of MOVO_METHODS or build_method, or module:factory",
    )
    parser.add_argument("--peers", nargs="*", default=list(PEERS), choices=list(PEERS), help="other tools")
    parser.add_argument("--checkpoint", type=Path, help="the network of movo methods checkpoint / hybrid")
    parser.add_argument("--prior", type=Path, help="the hybrid's prior calibration")
    parser.add_argument("--threads", type=int, default=1, help="torch and OpenCV threads")
    parser.add_argument("--json", type=Path, help="write every number to this file")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    os.environ.setdefault("OMP_NUM_THREADS", str(args.threads))  # Open3D's OpenMP, read at its import
    import cv2
    import torch

    torch.set_num_threads(args.threads)
    cv2.setNumThreads(args.threads)
    skipped = {}
    for peer in list(args.peers):
        why = peer_available(peer)
        if why is not None:
            skipped[peer] = why
            args.peers.remove(peer)
            print(f"skipping {peer}: {why}", file=sys.stderr)
    start_load = " ".join(f"{x:.2f}" for x in os.getloadavg())
    rows: list[Row] = []
    for sequence in args.sequences or [None]:
        rows.extend(run_sequence(args, sequence))
    timed = any(row.interpolated is not None for row in rows)
    end_load = " ".join(f"{x:.2f}" for x in os.getloadavg())
    print(
        f"\n{args.dataset} {args.root}, {args.frames or 'all'} frames, torch/OpenCV threads {args.threads}, "
        f"{os.cpu_count()} cores, load average {start_load} at start, {end_load} at end"
    )
    if timed:
        print(
            "ATE / RPE against the mocap pose nearest each frame (within 0.02 s, TUM associate.py); "
            "interp.: against the ground truth interpolated at the frame times (movo odometry's "
            "metrics.json)"
        )
    for sequence in dict.fromkeys(row.sequence for row in rows):
        print(f"\n{sequence}\n")
        for line in markdown([row for row in rows if row.sequence == sequence], timed):
            print(line)
    if args.json is not None:
        document = {
            "command": " ".join(sys.argv),
            "load_average_start": start_load,
            "load_average_end": end_load,
            "threads": args.threads,
            "skipped": skipped,
            "rows": [row.__dict__ for row in rows],
        }
        args.json.write_text(json.dumps(document, indent=2, default=float) + "\n")
        print(f"\nwrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
