"""Pose methods of ``movo odometry``: a batch of pairs (no ground truth) -> relative poses ``T_rel``.

A method is a callable ``method(batch) -> (B, 4, 4) float64 T_rel`` with a ``config()`` (JSON-able, part
of the run's protocol) and ``needs_depth``. :class:`LeastSquaresMethod` is the robust solver
(:func:`movo.geometry.solve_pose`) on a regular subset of the pixels; :class:`NetworkMethod` a trained
:class:`~movo.lightning.VisualOdometryTask`; the hybrid of both is :class:`movo.vo.hybrid.HybridMethod`.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch

from movo.geometry import pose_from_vector
from movo.geometry.least_squares import LeastSquaresSolver
from movo.vo.fusion import fuse_gated_convolutions

__all__ = ["LeastSquaresMethod", "NetworkMethod", "load_checkpoint"]


def _require(batch: Mapping[str, Any], keys: tuple[str, ...], what: str) -> None:
    missing = [key for key in keys if key not in batch]
    if missing:
        raise KeyError(f"{what} needs the pair keys {list(keys)}; missing {missing}")


class LeastSquaresMethod(LeastSquaresSolver):
    """Robust least squares on the pairs' flow and depth: :class:`movo.geometry.LeastSquaresSolver`.

    **Convention:** pixels are those of ``valid``; with ``sample_stride="auto"`` the solver uses every
    s-th row and column (``movo.geometry.least_squares.auto_stride`` of the pair size). Without
    ``initial`` the solve starts at the identity. The settings and their defaults are the solver's, the
    same as the network baseline's (:class:`movo.nn.LeastSquaresPose`).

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

    def solve(
        self,
        batch: Mapping[str, Any],
        initial: torch.Tensor | None = None,
        prior: torch.Tensor | None = None,
        information: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """``T_rel`` (B, 4, 4) float64 of a batch, optionally from ``initial`` and with a pose prior."""
        _require(batch, ("flow", "depth", "camera_matrix"), "least squares")
        return self.solve_tensors(
            batch["flow"],
            batch["depth"],
            batch["camera_matrix"],
            batch.get("valid"),
            initial,
            prior,
            information,
        )

    def __call__(self, batch: Mapping[str, Any]) -> torch.Tensor:
        return self.solve(batch)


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
