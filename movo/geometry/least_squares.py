"""The least-squares pose method: :func:`~movo.geometry.solve_pose` with movo's one set of settings.

Both uses of the classical solver go through :class:`LeastSquaresSolver`: the network baseline
(:class:`movo.nn.LeastSquaresPose`, ``network: least_squares`` of the training and experiment configs) and
``movo odometry --method least_squares`` (:class:`movo.vo.LeastSquaresMethod`, which the hybrid refines
with). One pair per solve, in float64, on every s-th row and column of the pixels (``"auto"``: the
smallest s that keeps at most :data:`DEFAULT_MAX_PIXELS` pixels).
"""

from __future__ import annotations

import math
from typing import Any

import torch

from movo.geometry.pose_solver import solve_pose

__all__ = ["DEFAULT_MAX_PIXELS", "LeastSquaresSolver", "auto_stride"]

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


class LeastSquaresSolver:
    """Robust least squares (:func:`movo.geometry.solve_pose`) pair by pair, with one set of defaults.

    **Convention:** flow, depth and K in the conventions of docs/conventions.md; pixels are those of
    ``valid``; with ``sample_stride="auto"`` the solver uses every s-th row and column (``auto_stride``
    of the pair size). Without ``initial`` the solve starts at the identity. The result is ``T_rel``
    (B, 4, 4) in float64 (the solver works in float64 anyway, and a float64 rotation stays orthonormal to
    1e-16).

    Args:
        iterations: Gauss-Newton iterations at most.
        huber_delta: Huber threshold in pixels (``None``: plain least squares).
        tolerance: stop when every update component is below it (rad, m).
        sample_stride: pixel stride, or ``"auto"`` (at most ``max_pixels`` pixels).
        max_pixels: the budget of ``"auto"``.

    Example:
        >>> K = torch.tensor([[[50.0, 0, 16], [0, 50, 12], [0, 0, 1]]])
        >>> solver = LeastSquaresSolver()
        >>> T = solver.solve_tensors(torch.zeros(1, 2, 24, 32), torch.full((1, 1, 24, 32), 3.0), K)
        >>> T.shape, T.dtype, bool((T - torch.eye(4, dtype=T.dtype)).abs().max() < 1e-9)
        (torch.Size([1, 4, 4]), torch.float64, True)
    """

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

    def solve_tensors(
        self,
        flow: torch.Tensor,
        depth: torch.Tensor,
        camera_matrix: torch.Tensor,
        valid: torch.Tensor | None = None,
        initial: torch.Tensor | None = None,
        prior: torch.Tensor | None = None,
        information: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """``T_rel`` (B, 4, 4) float64 of (B, 2, H, W) flow, (B, 1, H, W) depth and (B, 3, 3) K."""
        # One pair per solve: a batched solve iterates until its slowest pair converges and its larger
        # working set is slower per pair on a CPU; a pair's result then does not depend on its batch.
        flow, depth, camera_matrix = flow.double(), depth.double(), camera_matrix.double()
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

    def config(self) -> dict[str, Any]:
        """The settings, JSON-able (recorded in a run's protocol)."""
        return {
            "solver": "movo.geometry.solve_pose",
            "iterations": self.iterations,
            "huber_delta": self.huber_delta,
            "tolerance": self.tolerance,
            "sample_stride": self.sample_stride,
            "max_pixels": self.max_pixels,
        }
