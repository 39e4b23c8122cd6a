"""Names that moved: the old attribute keeps working, with a ``DeprecationWarning`` naming the new place.

A module ends its body with ``__getattr__ = moved_names(__name__, {"old": "new.module:new_name"})``; Python
calls that ``__getattr__`` (PEP 562) only for names the module does not define, so nothing else changes.
"""

from __future__ import annotations

import importlib
import warnings
from collections.abc import Callable, Mapping
from typing import Any


def moved_names(module: str, moved: Mapping[str, str]) -> Callable[[str], Any]:
    """The module-level ``__getattr__`` of ``module`` for the names in ``moved``.

    Args:
        module: the module's ``__name__``, for the messages.
        moved: old name -> ``"new.module:new_name"``.

    Example:
        >>> getattr_ = moved_names("pkg", {"root": "math:sqrt"})
        >>> with warnings.catch_warnings(record=True) as caught:
        ...     warnings.simplefilter("always")
        ...     getattr_("root")(9.0), str(caught[0].message)
        (3.0, 'pkg.root is deprecated: use math.sqrt')
    """

    def __getattr__(name: str) -> Any:
        if name not in moved:
            raise AttributeError(f"module {module!r} has no attribute {name!r}")
        target, _, new_name = moved[name].partition(":")
        message = f"{module}.{name} is deprecated: use {target}.{new_name}"
        warnings.warn(message, DeprecationWarning, stacklevel=2)
        return getattr(importlib.import_module(target), new_name)

    return __getattr__
