"""Pose losses: per-DoF MAE, Huber or MSE with separate translation and rotation weights."""

from __future__ import annotations

import math

import torch
from torch import nn

__all__ = ["LOSS_KINDS", "PoseLoss", "pose_loss", "pose_loss_terms"]

#: Loss kinds accepted by :class:`PoseLoss`.
LOSS_KINDS: tuple[str, ...] = ("mae", "huber", "mse")


def _check(pred: torch.Tensor, target: torch.Tensor) -> None:
    if not isinstance(pred, torch.Tensor) or not isinstance(target, torch.Tensor):
        raise TypeError("pred and target must be tensors")
    if pred.ndim != 2 or pred.shape[-1] != 6:
        raise ValueError(f"pred must have shape (B, 6), got {tuple(pred.shape)}")
    if target.shape != pred.shape:
        raise ValueError(f"target must have the shape of pred {tuple(pred.shape)}, got {tuple(target.shape)}")


def _check_options(kind: str, delta: float, **weights: float) -> None:
    """``ValueError`` naming the option: ``kind`` unknown, ``delta`` or a weight not a finite number >= 0."""
    if kind not in LOSS_KINDS:
        raise ValueError(f"kind must be one of {LOSS_KINDS}, got {kind!r}")
    for name, value in {"delta": delta, **weights}.items():
        if not isinstance(value, int | float) or not math.isfinite(value) or value < 0:
            raise ValueError(f"{name} must be a finite non-negative number, got {value!r}")
    if kind == "huber" and delta <= 0:
        raise ValueError(f"delta must be positive for the Huber loss, got {delta!r}")


def pose_loss_terms(
    pred: torch.Tensor, target: torch.Tensor, kind: str = "mae", delta: float = 1.0
) -> torch.Tensor:
    r"""Unweighted per-DoF loss terms: the batch mean of the elementwise loss of each DoF.

    With :math:`e = \hat{y} - y`: ``mae`` :math:`|e|`, ``mse`` :math:`e^2`, ``huber``
    :math:`\tfrac12 e^2` for :math:`|e| \le \delta`, else :math:`\delta(|e| - \tfrac12\delta)`
    (PyTorch's ``huber_loss``, which is ``delta`` times ``smooth_l1_loss``).

    Args:
        pred: predicted 6-DoF vectors, (B, 6).
        target: ground-truth 6-DoF vectors, (B, 6).
        kind: "mae", "huber" or "mse".
        delta: the Huber threshold (only for ``kind="huber"``).

    Returns:
        (6,) terms in the 6-DoF order (t_x, t_y, t_z, r_x, r_y, r_z).

    Example:
        >>> pose_loss_terms(torch.ones(1, 6), torch.zeros(1, 6), "mse")
        tensor([1., 1., 1., 1., 1., 1.])
    """
    _check(pred, target)
    if kind not in LOSS_KINDS:
        raise ValueError(f"kind must be one of {LOSS_KINDS}, got {kind!r}")
    error = pred - target.to(pred.dtype)
    if kind == "mae":
        elementwise = error.abs()
    elif kind == "mse":
        elementwise = error.square()
    else:
        elementwise = nn.functional.huber_loss(pred, target.to(pred.dtype), reduction="none", delta=delta)
    return elementwise.mean(dim=0)


def pose_loss(
    pred: torch.Tensor,
    target: torch.Tensor,
    kind: str = "mae",
    delta: float = 1.0,
    rotation_weight: float = 50.0,
    translation_weight: float = 1.0,
) -> torch.Tensor:
    r"""Weighted sum of the per-DoF terms of ``pose_loss_terms``.

    .. math::

        L = w_t \sum_{i \in \{t_x, t_y, t_z\}} \ell_i + w_r \sum_{i \in \{r_x, r_y, r_z\}} \ell_i

    Args:
        pred: (B, 6) predictions.
        target: (B, 6) ground truth.
        kind: "mae", "huber" or "mse".
        delta: the Huber threshold.
        rotation_weight: :math:`w_r` (50 in the paper).
        translation_weight: :math:`w_t` (1 in the paper).

    Returns:
        A scalar tensor.
    """
    terms = pose_loss_terms(pred, target, kind, delta)
    return translation_weight * terms[:3].sum() + rotation_weight * terms[3:].sum()


class PoseLoss(nn.Module):
    """The paper's pose loss: per-DoF MAE (KITTI) or Huber (DISCOMAN), rotation weighted 50, translation 1.

    **Convention:** each DoF's term is the batch mean of its elementwise loss; the loss is the weighted sum
    of the six terms (not their mean), so with the defaults an error of 0.01 rad in one rotation angle
    costs as much as 0.5 m in one translation component.

    Args:
        kind: "mae", "huber" or "mse".
        delta: Huber threshold (in the units of each DoF: metres or radians).
        rotation_weight: weight of each rotation term.
        translation_weight: weight of each translation term.

    Example:
        >>> loss = PoseLoss("mae")
        >>> loss(torch.tensor([[1.0, 0, 0, 0.1, 0, 0]]), torch.zeros(1, 6))
        tensor(6.)
    """

    def __init__(
        self,
        kind: str = "mae",
        delta: float = 1.0,
        rotation_weight: float = 50.0,
        translation_weight: float = 1.0,
    ) -> None:
        super().__init__()
        _check_options(kind, delta, rotation_weight=rotation_weight, translation_weight=translation_weight)
        self.kind = kind
        self.delta = float(delta)
        self.rotation_weight = float(rotation_weight)
        self.translation_weight = float(translation_weight)

    def terms(self, pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        """Unweighted per-DoF terms, (6,), in the 6-DoF order (for logging)."""
        return pose_loss_terms(pred, target, self.kind, self.delta)

    def forward(self, pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        return pose_loss(pred, target, self.kind, self.delta, self.rotation_weight, self.translation_weight)

    def extra_repr(self) -> str:
        return (
            f"kind={self.kind!r}, delta={self.delta}, rotation_weight={self.rotation_weight}, "
            f"translation_weight={self.translation_weight}"
        )
