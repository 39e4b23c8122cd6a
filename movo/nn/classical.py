"""The classical reference as a "model": relative pose from flow and depth by robust least squares."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import torch
from torch import nn

from movo.geometry import LeastSquaresSolver, pose_to_vector
from movo.sample import check_batch

__all__ = ["LeastSquaresPose"]


class LeastSquaresPose(nn.Module):
    """Parameter-free pose "model": the least-squares pose method on a batch's flow and depth.

    Needs no training; use it where a trained network would go in evaluation (same batch in, same (B, 6)
    6-DoF vector out), as a sanity bound for the learnt models: with exact flow and depth (synthetic data)
    it recovers the motion to numerical precision. The solve is :class:`movo.geometry.LeastSquaresSolver`
    with its settings and defaults, the same as ``movo odometry --method least_squares``.

    **Convention:** reads the batched sample-schema keys ``flow``, ``depth``, ``camera_matrix`` and, when
    present and ``use_valid`` is set, ``valid``; works at the batch's own resolution (no resizing; the
    solver samples every s-th pixel, see ``sample_stride``); returns (t_x, t_y, t_z, r_x, r_y, r_z) of
    ``T_rel`` in the dtype of ``flow``. It has no parameters, so an optimizer built for it has nothing to
    train.

    Args:
        use_valid: restrict the solve to ``batch["valid"]`` when the batch has it.
        **settings: the :class:`~movo.geometry.LeastSquaresSolver` settings (``iterations``,
            ``huber_delta``, ``tolerance``, ``sample_stride``, ``max_pixels``).

    Example:
        >>> K = torch.tensor([[[50.0, 0, 16], [0, 50, 12], [0, 0, 1]]])
        >>> batch = {"flow": torch.zeros(1, 2, 24, 32), "depth": torch.full((1, 1, 24, 32), 3.0),
        ...          "camera_matrix": K}
        >>> LeastSquaresPose()(batch).abs().max() < 1e-6
        tensor(True)
    """

    required_keys: tuple[str, ...] = ("flow", "depth", "camera_matrix")

    def __init__(self, use_valid: bool = True, **settings: Any) -> None:
        super().__init__()
        self.use_valid = bool(use_valid)
        self.solver = LeastSquaresSolver(**settings)

    def solve(self, batch: Mapping[str, torch.Tensor]) -> torch.Tensor:
        """The relative poses ``T_rel`` (B, 4, 4) of the batch, float64."""
        check_batch(batch, self.required_keys, "LeastSquaresPose")
        valid = batch.get("valid") if self.use_valid else None
        return self.solver.solve_tensors(batch["flow"], batch["depth"], batch["camera_matrix"], valid)

    def forward(self, batch: Mapping[str, torch.Tensor]) -> torch.Tensor:
        return pose_to_vector(self.solve(batch)).to(batch["flow"].dtype)

    def extra_repr(self) -> str:
        settings = ", ".join(f"{k}={v}" for k, v in self.solver.config().items() if k != "solver")
        return f"{settings}, use_valid={self.use_valid}"
