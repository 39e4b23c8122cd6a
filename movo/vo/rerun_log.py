"""A Rerun recording of a visual-odometry run: ``movo odometry --rerun FILE.rrd`` (the ``rerun`` extra).

Open the file with the Rerun viewer (``rerun FILE.rrd``). One entity tree per sequence, on the timeline
``frame``:

=======================================  ===========================================================
``<sequence>/world``                     movo's frame convention (x right, y down, z forward: Rerun's
                                         RDF); the world is the first camera of the run
``<sequence>/world/camera``              the estimated ``T_w_c`` of the frame
``<sequence>/world/camera/image``        the frame (RGB) with its pinhole camera ``K``
``<sequence>/world/camera/image/depth``  the depth the method used, metres (0 = unknown)
``<sequence>/world/trajectory/estimate`` the estimated camera centres so far
``<sequence>/world/trajectory/ground_truth``  where there is ground truth: its camera centres, in its
                                         first camera's frame (the estimate's origin; no other alignment)
``<sequence>/flow``                      the flow t -> t+1 as colours (hue: direction, value: magnitude)
``<sequence>/flow/uv``                   the flow itself, pixels, ``(H, W, 2)`` (channel 0 = du)
``<sequence>/motion_maps/<DoF>``         the seven motion maps of flow and depth
                                         (:func:`movo.geometry.motion_maps`), 0 where undefined
=======================================  ===========================================================

The frame, its depth, flow and maps are logged at the time of the pair's first frame ``t``, the camera of
frame ``t + 1`` and the trajectories at ``t + 1``. ``every`` logs the images of one pair in ``every``
(cameras and trajectories of all): a recording holds about 46 bytes per pixel and logged pair (5.4 MB
per pair at 188 x 620), so a KITTI sequence of thousands of frames wants ``every`` well above 1.
Without depth (a flow-only network) there are no depth and motion maps.

Rerun is imported only by :class:`RerunRecording`: ``movo odometry`` without ``--rerun`` never imports it.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import Any

import numpy as np
import torch

from movo.geometry import MOTION_MAP_CHANNELS, motion_maps

__all__ = ["RerunRecording", "flow_to_rgb"]

#: colours of the estimated and the ground-truth trajectory (RGB).
ESTIMATE_COLOUR = (255, 255, 255)
GROUND_TRUTH_COLOUR = (40, 200, 80)


def flow_to_rgb(flow: np.ndarray, max_magnitude: float | None = None) -> np.ndarray:
    """Colours of a flow field: hue = direction, value = magnitude / ``max_magnitude`` (saturated).

    **Convention:** hue 0 (red) is flow along +u (right), a quarter turn (yellow-green) along +v (down);
    ``max_magnitude`` defaults to the largest finite magnitude; non-finite flow is black.

    Args:
        flow: ``(2, H, W)`` flow in pixels.
        max_magnitude: the magnitude shown at full brightness.

    Returns:
        ``(H, W, 3)`` uint8 RGB.

    Example:
        >>> flow = np.zeros((2, 1, 3)); flow[0, 0, 0] = 2.0; flow[1, 0, 1] = 1.0
        >>> flow_to_rgb(flow).tolist()
        [[[255, 0, 0], [64, 128, 0], [0, 0, 0]]]
    """
    from matplotlib.colors import hsv_to_rgb

    flow = np.asarray(flow, dtype=np.float64)
    if flow.ndim != 3 or flow.shape[0] != 2:
        raise ValueError(f"flow must be (2, H, W), got {flow.shape}")
    finite = np.isfinite(flow).all(axis=0)
    u, v = np.where(finite, flow[0], 0.0), np.where(finite, flow[1], 0.0)
    magnitude = np.hypot(u, v)
    if max_magnitude is None:
        max_magnitude = float(magnitude.max()) if magnitude.size else 0.0
    hue = (np.arctan2(v, u) / (2 * np.pi)) % 1.0
    value = np.clip(magnitude / max(max_magnitude, 1e-12), 0.0, 1.0)
    rgb = hsv_to_rgb(np.stack([hue, np.ones_like(hue), value], axis=-1))
    return np.round(rgb * 255.0).astype(np.uint8)


def _image(image: torch.Tensor) -> np.ndarray:
    """``(C, H, W)`` float in [0, 1] -> ``(H, W, 3)`` uint8."""
    array = image.detach().float().cpu().clamp(0.0, 1.0).mul(255.0).round().to(torch.uint8).numpy()
    array = np.repeat(array, 3, axis=0) if array.shape[0] == 1 else array[:3]
    return np.ascontiguousarray(array.transpose(1, 2, 0))


class RerunRecording:
    """A ``.rrd`` file that :meth:`sequence` callbacks fill, pair by pair, while odometry runs.

    Args:
        path: the ``.rrd`` file to write (replaced if it exists).
        every: log the images of one pair in ``every`` (cameras and trajectories of every pair).
        application_id: the name the viewer shows.

    Example:
        >>> with RerunRecording("run.rrd") as recording:  # doctest: +SKIP
        ...     T_rel = relative_poses(ds, seq, method, on_pairs=recording.sequence(seq, ds))
    """

    def __init__(
        self, path: str | os.PathLike, every: int = 1, application_id: str = "movo odometry"
    ) -> None:
        try:
            import rerun as rr
        except ImportError as error:
            raise ImportError(
                "--rerun needs the Rerun SDK: pip install 'movo[rerun]' (or pip install rerun-sdk)"
            ) from error
        if isinstance(every, bool) or not isinstance(every, int) or every < 1:
            raise ValueError(f"every must be a positive whole number, got {every!r}")
        self._rr = rr
        self.every = every
        self.path = os.fspath(path)
        self.stream = rr.RecordingStream(application_id)
        self.stream.save(self.path)
        self._roots: list[str] = []

    def __enter__(self) -> RerunRecording:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def close(self) -> None:
        """Write everything logged so far, with the viewer's layout, to the file and close it."""
        if self._roots:
            self.stream.send_blueprint(self._blueprint())
        self.stream.flush()
        self.stream.disconnect()

    def sequence(
        self, name: str, dataset: Any = None, done: np.ndarray | None = None
    ) -> Callable[[dict[str, Any], np.ndarray], None]:
        """The per-batch callback of one sequence (``relative_poses(..., on_pairs=...)``).

        Args:
            name: the sequence (the root of its entities).
            dataset: its dataset, for the ground truth (``trajectory``; none where it has none).
            done: the relative poses of the pairs before the first one logged (a resumed run).

        Returns:
            ``callback(batch, T_rel)``: a batch of pairs (``image``, ``flow``, ``camera_matrix``,
            ``frame``, optionally ``depth`` and ``valid``) and its ``(B, 4, 4)`` estimate.
        """
        rr, stream = self._rr, self.stream
        root = name.strip("/").replace(".", "_") or "sequence"
        self._roots.append(root)
        stream.log(f"{root}/world", rr.ViewCoordinates.RDF, static=True)
        T_w_c = np.eye(4)
        centres = [T_w_c[:3, 3].copy()]
        for T in [] if done is None else np.asarray(done, dtype=np.float64):  # a resumed run's path so far
            T_w_c = T_w_c @ T
            centres.append(T_w_c[:3, 3].copy())
        first = 0 if done is None else len(done)
        ground_truth = _ground_truth(dataset, name)
        self._log_camera(root, first, T_w_c)

        def log_pairs(batch: dict[str, Any], T_rel: np.ndarray) -> None:
            nonlocal T_w_c
            T_rel = np.asarray(T_rel, dtype=np.float64)
            has_depth = batch.get("depth") is not None
            maps = None
            if has_depth:
                maps = motion_maps(
                    batch["flow"].float(), batch["depth"].float(), batch["camera_matrix"].float()
                )
                if batch.get("valid") is not None:  # the maps of pixels without flow are undefined
                    maps = maps * batch["valid"].to(maps.dtype)
            for i in range(len(T_rel)):
                frame = int(batch["frame"][i])
                if frame % self.every == 0:
                    stream.set_time("frame", sequence=frame)
                    self._log_pair(root, batch, i, None if maps is None else maps[i])
                T_w_c = T_w_c @ T_rel[i]
                centres.append(T_w_c[:3, 3].copy())
                self._log_camera(root, frame + 1, T_w_c)
                stream.log(
                    f"{root}/world/trajectory/estimate",
                    rr.LineStrips3D([np.stack(centres)], colors=[ESTIMATE_COLOUR]),
                )
                if ground_truth is not None and frame + 1 < len(ground_truth):
                    stream.log(
                        f"{root}/world/trajectory/ground_truth",
                        rr.LineStrips3D([ground_truth[: frame + 2]], colors=[GROUND_TRUTH_COLOUR]),
                    )

        return log_pairs

    def _blueprint(self) -> Any:
        """One tab per sequence: the 3-D world (cameras, depth, trajectories), the frame and its depth, the
        flow, and the seven motion maps."""
        import rerun.blueprint as rrb

        tabs = []
        for root in self._roots:
            image = f"{root}/world/camera/image"
            maps = [
                rrb.TensorView(origin=f"{root}/motion_maps/{name.replace('|', '_')}", name=name)
                for name in MOTION_MAP_CHANNELS
            ]
            tabs.append(
                rrb.Horizontal(
                    rrb.Spatial3DView(
                        origin=f"{root}/world", name="world: estimate white, ground truth green"
                    ),
                    rrb.Vertical(
                        rrb.Spatial2DView(
                            origin=image, contents=["$origin", f"- {image}/depth"], name="frame"
                        ),
                        rrb.Spatial2DView(origin=image, contents=[f"{image}/depth"], name="depth (m)"),
                        rrb.Spatial2DView(origin=f"{root}/flow", contents=["$origin"], name="flow"),
                    ),
                    rrb.Grid(*maps, grid_columns=2, name="motion maps"),
                    column_shares=[2, 1, 1.2],
                    name=root,
                )
            )
        return rrb.Blueprint(rrb.Tabs(*tabs) if len(tabs) > 1 else tabs[0], collapse_panels=True)

    def _log_camera(self, root: str, frame: int, T_w_c: np.ndarray) -> None:
        self.stream.set_time("frame", sequence=frame)
        self.stream.log(
            f"{root}/world/camera", self._rr.Transform3D(translation=T_w_c[:3, 3], mat3x3=T_w_c[:3, :3])
        )

    def _log_pair(self, root: str, batch: dict[str, Any], i: int, maps: torch.Tensor | None) -> None:
        rr, stream = self._rr, self.stream
        image = _image(batch["image"][i])
        height, width = image.shape[:2]
        K = batch["camera_matrix"][i].detach().double().cpu().numpy()
        stream.log(f"{root}/world/camera/image", rr.Pinhole(image_from_camera=K, resolution=[width, height]))
        stream.log(f"{root}/world/camera/image", rr.Image(image))
        flow = batch["flow"][i].detach().float().cpu().numpy()
        stream.log(f"{root}/flow", rr.Image(flow_to_rgb(flow)))
        stream.log(
            f"{root}/flow/uv",
            rr.Tensor(np.ascontiguousarray(flow.transpose(1, 2, 0)), dim_names=["height", "width", "uv"]),
        )
        if batch.get("depth") is not None:
            depth = batch["depth"][i, 0].detach().float().cpu().numpy()
            stream.log(f"{root}/world/camera/image/depth", rr.DepthImage(depth, meter=1.0))
        if maps is not None:
            for name, values in zip(MOTION_MAP_CHANNELS, maps.detach().float().cpu().numpy(), strict=True):
                stream.log(
                    f"{root}/motion_maps/{name.replace('|', '_')}",
                    rr.Tensor(values, dim_names=["height", "width"]),
                )


def _ground_truth(dataset: Any, sequence: str) -> np.ndarray | None:
    """Camera centres of the ground truth in its first camera's frame, ``(N, 3)``, or ``None``."""
    if dataset is None:
        return None
    has = getattr(dataset, "has_ground_truth", None)
    if callable(has) and not has(sequence):
        return None
    trajectory = getattr(dataset, "trajectory", None)
    if not callable(trajectory):
        return None
    try:
        poses = np.asarray(trajectory(sequence), dtype=np.float64)
    except (ValueError, KeyError, FileNotFoundError):  # MissingGroundTruthError is a ValueError
        return None
    relative = np.linalg.inv(poses[0]) @ poses
    return np.ascontiguousarray(relative[:, :3, 3])
