"""No import circle between movo's modules: every import counts, inside functions and ``TYPE_CHECKING`` too.

The graph is read from the source (``ast``), not from ``sys.modules``: a deferred import inside a function
or a ``TYPE_CHECKING`` block still says that one module depends on the other, and two modules that depend
on each other are one idea split in two (or a shortcut that runs back up the layers). A name imported
from a package that exports it lazily (``movo._lazy.lazy_exports``: ``from movo.data import X``) is an
edge to the module that defines it, since that is what the import runs.
"""

from __future__ import annotations

import ast
import importlib
from pathlib import Path

import pytest

import movo

ROOT = Path(movo.__file__).resolve().parent


def module_files(root: Path, package: str) -> dict[str, Path]:
    """Dotted name -> file of every module below ``root`` (a package's name for its ``__init__.py``)."""
    modules = {}
    for path in sorted(root.rglob("*.py")):
        parts = [package, *path.relative_to(root).with_suffix("").parts]
        if parts[-1] == "__init__":
            parts = parts[:-1]
        modules[".".join(parts)] = path
    return modules


def _lazy_table(package: str) -> dict[str, str]:
    """``name -> module`` of a package that exports names lazily, else empty."""
    try:
        module = importlib.import_module(package)
    except ImportError:
        return {}
    return dict(getattr(getattr(module, "__getattr__", None), "exports", {}))


def imported_modules(name: str, path: Path, modules: dict[str, Path], lazy=_lazy_table) -> set[str]:
    """The modules of ``modules`` that module ``name`` imports anywhere in its source."""
    is_package = path.name == "__init__.py"
    found: set[str] = set()

    def resolve(dotted: str) -> str | None:
        # the longest prefix of ``dotted`` that is one of the modules (``a.b.c`` -> ``a.b`` if c is a name)
        parts = dotted.split(".")
        for end in range(len(parts), 0, -1):
            candidate = ".".join(parts[:end])
            if candidate in modules:
                return candidate
        return None

    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            for alias in node.names:
                target = resolve(alias.name)
                if target:
                    found.add(target)
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative: from the package of this module, level - 1 further up
                base = name.split(".") if is_package else name.split(".")[:-1]
                base = base[: len(base) - (node.level - 1)]
                source = ".".join(base + ([node.module] if node.module else []))
            else:
                source = node.module or ""
            for alias in node.names:
                submodule = f"{source}.{alias.name}"
                if submodule in modules:
                    found.add(submodule)
                    continue
                defining = lazy(source).get(alias.name) if source in modules else None
                target = resolve(defining) if defining else resolve(source)
                if target:
                    found.add(target)
    found.discard(name)
    return found


def import_graph(root: Path = ROOT, package: str = "movo", lazy=_lazy_table) -> dict[str, set[str]]:
    """Module -> the modules it imports, over every module of ``package``."""
    modules = module_files(root, package)
    return {name: imported_modules(name, path, modules, lazy) for name, path in modules.items()}


def import_cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan), each sorted, largest first."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    components: list[list[str]] = []

    def visit(node: str) -> None:
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for target in sorted(graph.get(node, ())):
            if target not in index:
                visit(target)
                low[node] = min(low[node], low[target])
            elif target in on_stack:
                low[node] = min(low[node], index[target])
        if low[node] == index[node]:
            component = []
            while True:
                member = stack.pop()
                on_stack.discard(member)
                component.append(member)
                if member == node:
                    break
            if len(component) > 1:
                components.append(sorted(component))

    for node in sorted(graph):
        if node not in index:
            visit(node)
    return sorted(components, key=lambda c: (-len(c), c))


def test_movo_has_no_import_cycle():
    graph = import_graph()
    assert len(graph) == len(list(ROOT.rglob("*.py")))  # every module was read
    assert "movo.geometry.camera" in graph["movo.sample"]  # and its imports found
    assert not import_cycles(graph), import_cycles(graph)


def _write(root: Path, files: dict[str, str]) -> None:
    for relative, text in files.items():
        path = root / relative
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)


@pytest.mark.parametrize(
    ("files", "cycle"),
    [
        # a deferred import inside a function is an edge
        ({"a.py": "import pkg.b\n", "b.py": "def f():\n    from pkg import a\n"}, ["pkg.a", "pkg.b"]),
        # so is one that only type checkers see; relative imports resolve against the package
        (
            {
                "a.py": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from .sub.c import C\n",
                "sub/__init__.py": "",
                "sub/c.py": "from ..a import thing\n",
            },
            ["pkg.a", "pkg.sub.c"],
        ),
        # a lazily exported name is an edge to the module defining it
        ({"__init__.py": "", "a.py": "from pkg import B\n", "b.py": "import pkg.a\n"}, ["pkg.a", "pkg.b"]),
    ],
)
def test_the_analysis_finds_cycles_of_every_kind(tmp_path, files, cycle):
    _write(tmp_path, files)
    graph = import_graph(tmp_path, "pkg", lazy=lambda package: {"B": "pkg.b"} if package == "pkg" else {})
    assert import_cycles(graph) == [cycle]


def test_a_chain_is_no_cycle(tmp_path):
    _write(tmp_path, {"a.py": "import pkg.b\n", "b.py": "from pkg import c\n", "c.py": "import os\n"})
    graph = import_graph(tmp_path, "pkg", lazy=lambda package: {})
    assert graph == {"pkg.a": {"pkg.b"}, "pkg.b": {"pkg.c"}, "pkg.c": set()}
    assert import_cycles(graph) == []
