"""Lazy public names of a package (PEP 562): each is imported from its module on first use.

The packages whose modules pull in Lightning or torch expose their names this way, so that ``import
movo`` and the ``--help`` of the command line stay light.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from typing import Any


def lazy_exports(
    package: str, exports: Mapping[str, str], namespace: dict[str, Any]
) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """The module-level ``__getattr__`` and ``__dir__`` of ``package``.

    Args:
        package: the package's name, for the error message.
        exports: public name -> the module that defines it; a subpackage ``package.name`` maps to itself
            (``{"geometry": "movo.geometry"}`` makes ``movo.geometry`` the subpackage).
        namespace: the package's ``globals()``; a name is stored there once imported.

    Returns:
        ``__getattr__`` (whose attribute ``exports`` is the table, for tools that read the import graph:
        ``from package import name`` runs the module that defines ``name``) and ``__dir__``.

    Example:
        >>> namespace = {}
        >>> getattr_, dir_ = lazy_exports("pkg", {"sqrt": "math"}, namespace)
        >>> getattr_("sqrt")(4.0), "sqrt" in namespace
        (2.0, True)
    """

    def __getattr__(name: str) -> Any:
        if name not in exports:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        module = importlib.import_module(exports[name])
        value = module if module.__name__ == f"{package}.{name}" else getattr(module, name)
        namespace[name] = value
        return value

    def __dir__() -> list[str]:
        return sorted({*namespace, *exports})

    __getattr__.exports = dict(exports)  # type: ignore[attr-defined]  # for tools that read the import graph

    return __getattr__, __dir__
