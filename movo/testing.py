"""Test helpers for movo and for code built on it (in the spirit of Kornia's ``BaseTester``).

``assert_close`` picks tolerances from the dtype; ``gradcheck`` runs :func:`torch.autograd.gradcheck` in
float64; ``test_data_root`` finds the real test data named by ``MOVO_TEST_DATA``;
``assert_docstring_examples`` runs a module's docstring examples.
"""

from __future__ import annotations

import doctest
import importlib
import os
from collections.abc import Callable, Sequence
from pathlib import Path
from types import ModuleType
from typing import Any

import torch

#: (rtol, atol) by dtype: float64 tight, float32 at single precision, the 16-bit types loose.
TOLERANCES: dict[torch.dtype, tuple[float, float]] = {
    torch.float64: (1e-9, 1e-9),
    torch.float32: (1e-4, 1e-5),
    torch.float16: (1e-2, 1e-2),
    torch.bfloat16: (2e-2, 2e-2),
}


def assert_close(
    actual: torch.Tensor,
    expected: torch.Tensor,
    rtol: float | None = None,
    atol: float | None = None,
    **kwargs: Any,
) -> None:
    """``torch.testing.assert_close`` with tolerances chosen from the dtype of ``actual``.

    Args:
        actual: the tensor under test.
        expected: the reference; cast to ``actual``'s dtype and device when it differs.
        rtol: relative tolerance; by default from :data:`TOLERANCES`.
        atol: absolute tolerance; by default from :data:`TOLERANCES`.
        **kwargs: passed on to :func:`torch.testing.assert_close`.
    """
    if isinstance(expected, torch.Tensor) and isinstance(actual, torch.Tensor):
        expected = expected.to(device=actual.device, dtype=actual.dtype)
    if rtol is None or atol is None:
        dtype = actual.dtype if isinstance(actual, torch.Tensor) else torch.float64
        default_rtol, default_atol = TOLERANCES.get(dtype, (1e-5, 1e-8))
        rtol = default_rtol if rtol is None else rtol
        atol = default_atol if atol is None else atol
    torch.testing.assert_close(actual, expected, rtol=rtol, atol=atol, **kwargs)


def gradcheck(
    func: Callable[..., Any],
    inputs: Sequence[torch.Tensor] | torch.Tensor,
    *,
    eps: float = 1e-6,
    atol: float = 1e-6,
    rtol: float = 1e-3,
    **kwargs: Any,
) -> bool:
    """:func:`torch.autograd.gradcheck` in float64: floating inputs are cast and require grad.

    Args:
        func: the function under test.
        inputs: one tensor or a sequence of tensors; non-floating tensors pass through unchanged.
        eps: finite-difference step.
        atol: absolute tolerance of the Jacobian comparison.
        rtol: relative tolerance of the Jacobian comparison.
        **kwargs: passed on to :func:`torch.autograd.gradcheck`.

    Returns:
        ``True`` when the analytic and numerical Jacobians agree (otherwise ``gradcheck`` raises).
    """
    if isinstance(inputs, torch.Tensor):
        inputs = (inputs,)
    prepared = tuple(
        t.detach().to(torch.float64).requires_grad_(True)
        if isinstance(t, torch.Tensor) and t.is_floating_point()
        else t
        for t in inputs
    )
    return torch.autograd.gradcheck(func, prepared, eps=eps, atol=atol, rtol=rtol, **kwargs)


def test_data_root() -> Path | None:
    """The folder named by ``MOVO_TEST_DATA`` (the real test data excerpts), or ``None`` if unset.

    Raises:
        FileNotFoundError: when the variable is set but names no folder.
    """
    value = os.environ.get("MOVO_TEST_DATA")
    if not value:
        return None
    root = Path(value)
    if not root.is_dir():
        raise FileNotFoundError(f"MOVO_TEST_DATA={value!r} is not a folder")
    return root


test_data_root.__test__ = False  # not a pytest test, despite its name


def assert_docstring_examples(
    module: str | ModuleType, *, minimum: int = 1, optionflags: int = doctest.NORMALIZE_WHITESPACE
) -> doctest.TestResults:
    """Run the docstring examples of ``module`` (a module or its name); fail unless all of at least
    ``minimum`` hold.

    Args:
        module: the module, or its dotted name (imported).
        minimum: how many examples must have run (0 accepts a module without any).
        optionflags: :mod:`doctest` option flags; whitespace-insensitive by default.

    Returns:
        doctest's ``(failed, attempted)``.

    Raises:
        AssertionError: an example failed, or fewer than ``minimum`` ran (raised, not ``assert``-ed, so
            that ``python -O`` keeps the check).

    Example:
        >>> assert_docstring_examples("movo._lazy").failed
        0
    """
    if isinstance(module, str):
        module = importlib.import_module(module)
    result = doctest.testmod(module, optionflags=optionflags)
    if result.failed:
        raise AssertionError(
            f"{result.failed} of {result.attempted} docstring examples of {module.__name__} failed"
        )
    if result.attempted < minimum:
        raise AssertionError(
            f"{module.__name__}: {result.attempted} docstring examples ran, expected {minimum}+"
        )
    return result
