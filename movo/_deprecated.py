"""Names a package no longer exports: still importable from it for a while, with a DeprecationWarning."""

from __future__ import annotations

import importlib
import warnings
from collections.abc import Callable, Mapping
from typing import Any


def deprecated_exports(
    package: str, moved: Mapping[str, str], fallback: Callable[[str], Any] | None = None
) -> Callable[[str], Any]:
    """The module-level ``__getattr__`` of ``package`` for the names it no longer exports.

    Args:
        package: the package's name, for the messages.
        moved: name -> the module it is to be imported from now.
        fallback: the ``__getattr__`` for every other name (e.g. :func:`movo._lazy.lazy_exports`'); default
            an ``AttributeError``.

    Example:
        >>> getattr_ = deprecated_exports("pkg", {"sqrt": "math"})
        >>> with warnings.catch_warnings(record=True) as caught:
        ...     warnings.simplefilter("always")
        ...     value = getattr_("sqrt")(4.0)
        >>> value, str(caught[0].message)
        (2.0, 'pkg.sqrt is internal and no longer exported; import it from math')
    """

    def __getattr__(name: str) -> Any:
        if name in moved:
            warnings.warn(
                f"{package}.{name} is internal and no longer exported; import it from {moved[name]}",
                DeprecationWarning,
                stacklevel=2,
            )
            return getattr(importlib.import_module(moved[name]), name)
        if fallback is not None:
            return fallback(name)
        raise AttributeError(f"module {package!r} has no attribute {name!r}")

    return __getattr__
