"""The ``movo-package`` directive: the reference page of a public package, one entry per name of its
``__all__``, from the docstrings.

``.. movo-package:: movo.data`` renders the package's docstring, then every name of ``movo.data.__all__``
under its public path (``movo.data.FrameFolder``), whichever module defines it: pages name packages, not
the modules inside them, so moving a class between modules changes nothing here. A constant's
documentation is its ``#:`` comment in the module that defines it. A public name without documentation
is a build warning (an error under ``-W``), never an entry silently left out.

:func:`public_names` and :func:`documentation` are also used by ``docs/check_reference.py`` and the
tests, to check the built pages against ``__all__``.
"""

from __future__ import annotations

import importlib
import inspect
import pkgutil
import re
from types import ModuleType
from typing import Any

#: the packages that have a reference page, in the order of the navigation.
PACKAGES = (
    "movo.geometry",
    "movo.nn",
    "movo.metrics",
    "movo.data",
    "movo.lightning",
    "movo.vo",
    "movo.models",
)


def public_names(package: str) -> list[str]:
    """The names of ``package.__all__``, in that order."""
    return list(importlib.import_module(package).__all__)


def _submodules(package: ModuleType) -> list[ModuleType]:
    modules = [package]
    for info in pkgutil.walk_packages(package.__path__, prefix=package.__name__ + "."):
        if info.name.rsplit(".", 1)[-1].startswith("__"):
            continue
        try:
            modules.append(importlib.import_module(info.name))
        except ImportError:  # a module that needs an optional extra documents no public name
            continue
    return modules


def _comment_documentation(package: ModuleType, name: str, value: Any) -> str | None:
    """The ``#:`` comment above ``name = ...`` in the module of ``package`` that defines ``value``."""
    from sphinx.pycode import ModuleAnalyzer

    for module in _submodules(package):
        if vars(module).get(name, _MISSING) is not value:
            continue
        try:
            comments = ModuleAnalyzer.for_module(module.__name__).find_attr_docs()
        except Exception:  # no source (compiled module): no comment to find
            continue
        lines = comments.get(("", name))
        if lines and "".join(lines).strip():
            return "\n".join(lines).strip()
    return None


_MISSING = object()


def kind(value: Any) -> str:
    """``"exception"``, ``"class"``, ``"function"`` or ``"data"``: how a public name is documented."""
    if inspect.isclass(value):
        return "exception" if issubclass(value, BaseException) else "class"
    if inspect.isroutine(value):
        return "function"
    return "data"


def documentation(package: str, name: str) -> str | None:
    """The documentation of ``package.name``: its own docstring (not one inherited from a base class), or
    for a constant its ``#:`` comment; ``None`` when it has none."""
    module = importlib.import_module(package)
    value = getattr(module, name)
    what = kind(value)
    if what in ("class", "exception"):
        text = vars(value).get("__doc__")
    elif what == "function":
        text = getattr(value, "__doc__", None)
    else:
        text = _comment_documentation(module, name, value)
    return text if isinstance(text, str) and text.strip() else None


def _is_public(value: Any) -> bool:
    """Whether ``value`` is one of the names of the documented packages' ``__all__``."""
    for package in PACKAGES:
        module = importlib.import_module(package)
        if any(getattr(module, name) is value for name in module.__all__):
            return True
    return False


def _value_line(value: Any) -> str | None:
    text = repr(value)
    return text if len(text) <= 100 and "\n" not in text else None


def package_lines(package: str) -> tuple[list[str], list[str]]:
    """The reStructuredText of a package's reference page, and the public names without documentation."""
    module = importlib.import_module(package)
    lines = [f".. automodule:: {package}", "   :no-members:", ""]
    undocumented = []
    for name in public_names(package):
        value = getattr(module, name)
        full = f"{package}.{name}"
        what = kind(value)
        text = documentation(package, name)
        if text is None:
            undocumented.append(full)
            continue
        if what == "data":
            lines.append(f".. py:data:: {name}")  # in the automodule's package, so: {full}
            shown = _value_line(value)
            lines.append(f"   :value: {shown}" if shown is not None else f"   :type: {type(value).__name__}")
            lines.append("")
            lines += ["   " + line if line else "" for line in text.splitlines()]
        elif what == "function":
            lines.append(f".. autofunction:: {full}")
        else:
            lines += [f".. auto{what}:: {full}", "   :members:", "   :show-inheritance:"]
        lines.append("")
    return lines, undocumented


def setup(app: Any) -> dict[str, Any]:
    from docutils import nodes
    from docutils.statemachine import StringList
    from sphinx.util import logging
    from sphinx.util.docutils import SphinxDirective

    logger = logging.getLogger(__name__)

    class PackageReference(SphinxDirective):
        required_arguments = 1

        def run(self) -> list[Any]:
            package = self.arguments[0]
            lines, undocumented = package_lines(package)
            for full in undocumented:
                logger.warning(
                    f"{full} is in {package}.__all__ but has no docstring (no #: comment for a constant)",
                    location=self.get_location(),
                )
            container = nodes.Element()
            self.state.nested_parse(StringList(lines, source=f"<movo-package {package}>"), 0, container)
            return container.children

    def public_bases(app: Any, name: str, obj: Any, options: Any, bases: list[type]) -> None:
        # A public class's private base (``_ClassicalFlow``) has no entry to link to: show the nearest
        # public (or non-movo) classes instead.
        def expand(base: type) -> list[type]:
            if base.__module__.startswith("movo") and not _is_public(base):
                return [b for parent in base.__bases__ for b in expand(parent)]
            return [base]

        bases[:] = list(dict.fromkeys(b for base in list(bases) for b in expand(base)))

    def dataclass_signature(app, what, name, obj, options, signature, return_annotation):
        # A dataclass field with a default factory shows as ``= <factory>``, which is not Python: Sphinx
        # then splits the signature at every comma, ``tuple[float, ...]`` included.
        if signature and "<factory>" in signature:
            return re.sub(r"=\s*<factory>", "= ...", signature), return_annotation
        return None

    app.add_directive("movo-package", PackageReference)
    app.connect("autodoc-process-signature", dataclass_signature)
    app.connect("autodoc-process-bases", public_bases)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
