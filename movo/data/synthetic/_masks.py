"""Float 0 / 1 masks for the CPU kernels of the synthetic generator (renderer and exact flow).

On CPU, making or reading a bool tensor (a comparison, ``.float()``, ``torch.where``, ``masked_fill``)
costs several float passes over the data; the kernels keep their masks as float 0 / 1 and select by
arithmetic instead. NaN compares false, as in a bool test.
"""

from __future__ import annotations

from collections.abc import Callable

import torch

__all__ = ["float_mask", "select"]


def float_mask(
    compare: Callable[..., torch.Tensor], tensor: torch.Tensor, other: torch.Tensor | float
) -> torch.Tensor:
    """``compare(tensor, other)`` (e.g. ``torch.gt``) as float 0 / 1, written into a new tensor.

    Example:
        >>> float_mask(torch.gt, torch.tensor([1.0, -1.0, float("nan")]), 0.0)
        tensor([1., 0., 0.])
    """
    return compare(tensor, other, out=torch.empty_like(tensor))


def select(mask: torch.Tensor, value: torch.Tensor, other: float) -> torch.Tensor:
    """``torch.where(mask, value, other)`` for a finite ``value`` and a float 0 / 1 ``mask``, by arithmetic.

    Example:
        >>> select(torch.tensor([1.0, 0.0]), torch.tensor([2.0, 3.0]), -1.0)
        tensor([ 2., -1.])
    """
    return value * mask + other * (1.0 - mask)
