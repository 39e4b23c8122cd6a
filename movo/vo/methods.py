"""Pose methods of ``movo odometry``: a batch of pairs (no ground truth) -> relative poses ``T_rel``.

A method is a callable ``method(batch) -> (B, 4, 4) float64 T_rel`` with a ``config()`` (JSON-able, part
of the run's protocol) and ``needs_depth``. :class:`LeastSquaresMethod` is the robust solver
(:func:`movo.geometry.solve_pose`) on a regular subset of the pixels; :class:`NetworkMethod` a trained
:class:`~movo.lightning.VisualOdometryTask`; the hybrid of both is :class:`movo.vo.hybrid.HybridMethod`.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch

from movo.geometry import pose_from_vector, solve_pose
from movo.vo.fusion import fuse_gated_convolutions

__all__ = ["DEFAULT_MAX_PIXELS", "LeastSquaresMethod", "NetworkMethod", "auto_stride", "load_checkpoint"]

#: pixels the solver uses by default: every s-th row and column with the smallest s that keeps at most
#: this many (240x320 -> s = 3, 480x640 -> s = 6). benchmarks/bench_odometry.py shows the accuracy is
#: that of the full solve on synthetic pairs (exact and DIS flow) and on real TUM frames.
DEFAULT_MAX_PIXELS = 10_000


def auto_stride(size: tuple[int, int], max_pixels: int = DEFAULT_MAX_PIXELS) -> int:
    """Smallest pixel stride s with ceil(H / s) * ceil(W / s) <= ``max_pixels``.

    Example:
        >>> auto_stride((240, 320)), auto_stride((480, 640)), auto_stride((96, 320))
        (3, 6, 2)
    """
    height, width = size
    stride = 1
    while math.ceil(height / stride) * math.ceil(width / stride) > max_pixels:
        stride += 1
    return stride


def _require(batch: Mapping[str, Any], keys: tuple[str, ...], what: str) -> None:
    missing = [key for key in keys if key not in batch]
    if missing:
        raise KeyError(f"{what} needs the pair keys {list(keys)}; missing {missing}")


class LeastSquaresMethod:
    """Robust least squares (:func:`movo.geometry.solve_pose`) on the pairs' flow and depth.

    **Convention:** pixels are those of ``valid``; with ``sample_stride="auto"`` the solver uses every
    s-th row and column (:func:`auto_stride` of the pair size). Without ``initial`` the solve starts at
    the identity.

    Args:
        iterations: Gauss-Newton iterations at most.
        huber_delta: Huber threshold in pixels.
        tolerance: stop when every update component is below it (rad, m).
        sample_stride: pixel stride, or ``"auto"`` (at most ``DEFAULT_MAX_PIXELS`` pixels).
        max_pixels: the budget of ``"auto"``.

    Example:
        >>> K = torch.tensor([[[50.0, 0, 16], [0, 50, 12], [0, 0, 1]]])
        >>> batch = {"flow": torch.zeros(1, 2, 24, 32), "depth": torch.full((1, 1, 24, 32), 3.0),
        ...          "camera_matrix": K}
        >>> LeastSquaresMethod()(batch).shape
        torch.Size([1, 4, 4])
    """

    name = "least_squares"
    needs_depth = True
    image_size: tuple[int, int] | None = None

    def __init__(
        self,
        iterations: int = 20,
        huber_delta: float | None = 1.0,
        tolerance: float = 1e-8,
        sample_stride: int | str = "auto",
        max_pixels: int = DEFAULT_MAX_PIXELS,
    ) -> None:
        if sample_stride != "auto" and (not isinstance(sample_stride, int) or sample_stride < 1):
            raise ValueError(f"sample_stride must be a positive integer or 'auto', got {sample_stride!r}")
        self.iterations = int(iterations)
        self.huber_delta = huber_delta
        self.tolerance = float(tolerance)
        self.sample_stride = sample_stride
        self.max_pixels = int(max_pixels)

    def stride(self, size: tuple[int, int]) -> int:
        """The pixel stride used for pairs of ``size``."""
        return auto_stride(size, self.max_pixels) if self.sample_stride == "auto" else int(self.sample_stride)

    def solve(
        self,
        batch: Mapping[str, Any],
        initial: torch.Tensor | None = None,
        prior: torch.Tensor | None = None,
        information: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """``T_rel`` (B, 4, 4) float64 of a batch, optionally from ``initial`` and with a pose prior."""
        _require(batch, ("flow", "depth", "camera_matrix"), "least squares")
        # One pair per solve: a batched solve iterates until its slowest pair converges and its larger
        # working set is slower per pair on a CPU; a pair's result then does not depend on its batch.
        # Float64 inputs: the solver works in float64 anyway, and a float64 result stays a rotation to
        # 1e-16 (float32-rounded rotations would be projected when written as TUM quaternions).
        flow = batch["flow"].double()
        depth = batch["depth"].double()
        camera_matrix = batch["camera_matrix"].double()
        valid = batch.get("valid")
        stride = self.stride(tuple(flow.shape[-2:]))
        poses = []
        for b in range(flow.shape[0]):
            one = slice(b, b + 1)
            poses.append(
                solve_pose(
                    flow[one],
                    depth[one],
                    camera_matrix[one],
                    valid=None if valid is None else valid[one],
                    iterations=self.iterations,
                    huber_delta=self.huber_delta,
                    tolerance=self.tolerance,
                    initial_T_rel=None if initial is None else initial[one],
                    prior_T_rel=None if prior is None else prior[one],
                    prior_information=None if information is None else information[one],
                    sample_stride=stride,
                )
            )
        return torch.cat(poses)

    def __call__(self, batch: Mapping[str, Any]) -> torch.Tensor:
        return self.solve(batch)

    def config(self) -> dict[str, Any]:
        return {
            "solver": "movo.geometry.solve_pose",
            "iterations": self.iterations,
            "huber_delta": self.huber_delta,
            "tolerance": self.tolerance,
            "sample_stride": self.sample_stride,
            "max_pixels": self.max_pixels,
        }


def load_checkpoint(path: str | os.PathLike) -> Any:
    """Load a trained :class:`~movo.lightning.VisualOdometryTask` from a Lightning checkpoint, on the CPU,
    in evaluation mode.

    Raises:
        FileNotFoundError: ``path`` does not exist (nothing is ever downloaded).
        ValueError: the file is not a checkpoint of a ``VisualOdometryTask``.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint not found: {path} (movo never downloads checkpoints)")
    # Lightning is imported only to load a checkpoint: the least-squares method runs without it
    from movo.lightning.task import VisualOdometryTask

    try:
        task = VisualOdometryTask.load_from_checkpoint(path, map_location="cpu", weights_only=False)
    except Exception as error:  # a corrupt file or another kind of checkpoint
        raise ValueError(f"{path}: not a checkpoint of a movo VisualOdometryTask ({error})") from error
    return task.eval()


class NetworkMethod:
    """A trained pose network: its 6-DoF output as ``T_rel`` (:func:`movo.geometry.pose_from_vector`).

    **Convention:** the network runs at its own input size (``task.input_size``, from the checkpoint's
    hyperparameters): ``image_size`` asks the caller for pairs of that size; pairs of another size
    are resized by the task's input representation. Inference runs without autograd, on a copy of the
    network whose gated convolutions are fused (:func:`movo.vo.fuse_gated_convolutions`: the
    same poses up to float rounding, one convolution per layer instead of two).

    Args:
        task: a :class:`~movo.lightning.VisualOdometryTask` (see :func:`load_checkpoint`).
        checkpoint: the file it came from, recorded in ``config``.
        fuse: fuse the gated convolutions.
    """

    name = "checkpoint"

    def __init__(self, task: Any, checkpoint: str | os.PathLike | None = None, fuse: bool = True) -> None:
        self.task = task.eval()
        self.fused = fuse and task.hparams.get("network") != "least_squares"
        self._network = fuse_gated_convolutions(task.network) if self.fused else None
        self.checkpoint = None if checkpoint is None else str(Path(checkpoint).resolve())
        self.image_size = tuple(int(s) for s in task.input_size)
        hparams = dict(task.hparams)
        self.network = str(hparams.get("network"))
        self.input = str(hparams.get("input"))
        # flow-only inputs need no depth; every other representation reads depth
        self.needs_depth = self.input not in ("flow",)

    def pose(self, batch: Mapping[str, Any]) -> torch.Tensor:
        """The network's 6-DoF vectors (B, 6)."""
        with torch.inference_mode():
            if self._network is None:
                return self.task(dict(batch)).double()
            return self._network(self.task.network_input(dict(batch))).double()

    def __call__(self, batch: Mapping[str, Any]) -> torch.Tensor:
        return pose_from_vector(self.pose(batch))

    def config(self) -> dict[str, Any]:
        return {
            "checkpoint": self.checkpoint,
            "network": self.network,
            "input": self.input,
            "input_size": list(self.image_size),
        }
