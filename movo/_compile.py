"""Fused elementwise kernels for the CPU data pipeline: ``torch.compile`` when it works, eager otherwise.

The synthetic renderer spends most of its time in chains of elementwise ops over 10^4-10^5 values (a slab
test per ray and box, texture coordinates per pixel). Run eagerly, every op is one pass over memory;
``torch.compile`` (inductor) fuses a chain into one C++ loop, which runs 2-4x faster on one core. That
needs a C++ compiler at run time; the first call of a kernel in a process compiles it (seconds; torch
caches the result on disk, so later processes take well under a second per kernel).

Small calls run eagerly: a kernel compiles only when it computes at least ``MIN_NUMEL`` values per
output (16384: two views of 90x160 and up, one view of 96x320), since at smaller sizes the first compilation
costs more than a short job saves (a quickstart at 48x80 took 35-52 s compiled against 30 s eager). Set
the environment variable ``MOVO_COMPILE=0`` to run every kernel eagerly. Without a working compiler
the first failing compilation emits one warning and every kernel falls back to eager execution. Both
paths compute the same values up to float rounding (a few units in the last place).
"""

from __future__ import annotations

import functools
import os
import warnings
from collections.abc import Callable
from typing import Any, TypeVar

import torch

__all__ = ["fused", "compile_enabled"]

F = TypeVar("F", bound=Callable[..., Any])

_state = {"failed": None}  # the exception that disabled compilation, once one did
MIN_NUMEL = 1 << 14  # smaller calls run eagerly (see the module's docstring)


def compile_enabled() -> bool:
    """Whether :func:`fused` kernels run compiled: ``MOVO_COMPILE`` is not ``0`` / ``false`` / ``off`` /
    ``no``, and no compilation has failed in this process."""
    setting = os.environ.get("MOVO_COMPILE", "1").strip().lower()
    return setting not in ("0", "false", "off", "no") and _state["failed"] is None


def fused(function: F | None = None, *, work: Callable[..., int] | None = None) -> Any:
    """Decorate a pure tensor function to run through ``torch.compile`` (one graph).

    Use as ``@fused``, or as ``@fused(work=f)`` with ``f(*args)`` the number of values the kernel
    computes per output (default: the size of its largest tensor argument), which decides whether a call
    is large enough to compile (``MIN_NUMEL``).

    The function must be traceable in one graph: tensors in, tensors out, Python numbers only as
    constants of the computation (each new value compiles anew: pass varying numbers as tensors).
    Shapes start static and become dynamic where a second call changes them (torch's automatic dynamic
    shapes): a kernel called at one image size keeps the cheaper guards of static shapes (about 30 us
    per call instead of 70). The compiled version is built at the first call; if building or
    running it fails for a reason of the toolchain, a warning names the reason, compilation is switched
    off for the process and the call runs eagerly (an error of the function itself then surfaces from
    the eager call, as it would without compilation). A kernel that has met more shapes than torch keeps
    graphs for runs the further shapes eagerly, without a warning.
    """
    if function is None:
        return functools.partial(fused, work=work)
    compiled: list[Callable[..., Any]] = []

    @functools.wraps(function)
    def call(*args: Any, **kwargs: Any) -> Any:
        if not compile_enabled() or torch.compiler.is_compiling():
            return function(*args, **kwargs)
        size = (
            work(*args, **kwargs)
            if work is not None
            else max((a.numel() for a in args if isinstance(a, torch.Tensor)), default=0)
        )
        if size < MIN_NUMEL:
            return function(*args, **kwargs)
        if not compiled:
            compiled.append(torch.compile(function, fullgraph=True, options={"compile_threads": 1}))
        try:
            return compiled[0](*args, **kwargs)
        except torch._dynamo.exc.FailOnRecompileLimitHit:
            # this kernel has met more shapes than torch keeps graphs for (``recompile_limit``, e.g. many
            # image sizes in one process): the shapes it has graphs for stay compiled, this one runs eagerly
            return function(*args, **kwargs)
        except Exception as error:  # noqa: BLE001 - any failure of the toolchain: fall back, once, loudly
            _state["failed"] = error
            warnings.warn(
                f"movo: torch.compile of {function.__qualname__} failed ({type(error).__name__}: "
                f"{str(error).strip().splitlines()[0] if str(error).strip() else ''}); the data pipeline "
                "runs eagerly (slower, same results). Set MOVO_COMPILE=0 to skip compilation.",
                RuntimeWarning,
                stacklevel=2,
            )
            return function(*args, **kwargs)

    return call  # type: ignore[return-value]
