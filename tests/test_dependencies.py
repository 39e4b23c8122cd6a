"""pyproject.toml declares what movo imports, and movo imports what pyproject.toml declares."""

from __future__ import annotations

import ast
import re
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: import name -> distribution name, where they differ.
DISTRIBUTION = {
    "PIL": "pillow",
    "rerun": "rerun-sdk",
    "cv2": "opencv-python-headless",
    "skimage": "scikit-image",
    "yaml": "pyyaml",
}
#: runtime dependencies that movo needs without importing them itself, and why.
USED_INDIRECTLY = {
    "jsonargparse": "LightningCLI parses the command line with it (Lightning declares it only as an extra)",
}


def _normalize(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def _requirement_name(requirement: str) -> str:
    return _normalize(re.match(r"[A-Za-z0-9._-]+", requirement).group(0))


def _third_party_imports() -> dict[str, list[str]]:
    """Top-level third-party module -> the files of movo/ that import it (absolute imports only)."""
    found: dict[str, list[str]] = {}
    for path in sorted((ROOT / "movo").rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0:
                names = [node.module]
            else:
                continue
            for name in names:
                top = name.split(".")[0]
                if top != "movo" and top not in sys.stdlib_module_names:
                    found.setdefault(top, []).append(str(path.relative_to(ROOT)))
    return found


def _project() -> dict:
    return tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]


def test_every_import_is_declared():
    project = _project()
    declared = {_requirement_name(r) for r in project["dependencies"]}
    for extra in project["optional-dependencies"].values():
        declared |= {_requirement_name(r) for r in extra}
    imports = _third_party_imports()
    assert {"torch", "yaml", "lightning"} <= set(imports)  # the walk sees the package's imports
    missing = {
        module: files
        for module, files in imports.items()
        if _normalize(DISTRIBUTION.get(module, module)) not in declared
    }
    assert not missing, f"imported by movo but not declared in pyproject.toml: {missing}"


def test_every_runtime_dependency_is_imported():
    imported = {_normalize(DISTRIBUTION.get(module, module)) for module in _third_party_imports()}
    unused = [
        requirement
        for requirement in _project()["dependencies"]
        if _requirement_name(requirement) not in imported | set(USED_INDIRECTLY)
    ]
    assert not unused, f"declared in pyproject.toml but never imported by movo: {unused}"
