"""Names that moved or are no longer exported: the old attribute keeps working, with a DeprecationWarning.

A module or package ends its body with ``__getattr__ = deprecated_exports(__name__, {...})``; Python calls
that ``__getattr__`` (PEP 562) only for names the module does not define, so nothing else changes. A value
``"new.module"`` marks an internal name that is still importable from that module under the same name; a
value ``"new.module:new_name"`` marks a name that moved (or was renamed).
"""

from __future__ import annotations

import importlib
import warnings
from collections.abc import Callable, Mapping
from typing import Any

__all__ = ["deprecated_exports"]


def deprecated_exports(
    package: str, moved: Mapping[str, str], fallback: Callable[[str], Any] | None = None
) -> Callable[[str], Any]:
    """The module-level ``__getattr__`` of ``package`` for the names in ``moved``.

    Args:
        package: the module's or package's ``__name__``, for the messages.
        moved: old name -> ``"module"`` (an internal name, same name there) or ``"module:new_name"``.
        fallback: the ``__getattr__`` for every other name (e.g. :func:`movo._lazy.lazy_exports`'); default
            an ``AttributeError``.

    Example:
        >>> getattr_ = deprecated_exports("pkg", {"sqrt": "math", "root": "math:sqrt"})
        >>> with warnings.catch_warnings(record=True) as caught:
        ...     warnings.simplefilter("always")
        ...     values = getattr_("sqrt")(4.0), getattr_("root")(9.0)
        >>> values
        (2.0, 3.0)
        >>> [str(w.message) for w in caught]  # doctest: +NORMALIZE_WHITESPACE
        ['pkg.sqrt is internal and no longer exported; import it from math',
         'pkg.root is deprecated: use math.sqrt']
    """

    def __getattr__(name: str) -> Any:
        if name in moved:
            target, _, new_name = moved[name].partition(":")
            if new_name:
                message = f"{package}.{name} is deprecated: use {target}.{new_name}"
            else:
                message = f"{package}.{name} is internal and no longer exported; import it from {target}"
            warnings.warn(message, DeprecationWarning, stacklevel=2)
            return getattr(importlib.import_module(target), new_name or name)
        if fallback is not None:
            return fallback(name)
        raise AttributeError(f"module {package!r} has no attribute {name!r}")

    return __getattr__
