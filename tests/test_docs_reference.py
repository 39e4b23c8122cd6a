"""The API reference's coverage check (docs/_ext/movo_reference.py, docs/check_reference.py): every name of
every public package's ``__all__`` has documentation, and the checker finds a name without one or one
missing from a built page. The site itself is built by CI (``.ci/run``), not here."""

from __future__ import annotations

import importlib
import sys
import textwrap
from pathlib import Path

import pytest

pytest.importorskip("sphinx", reason="the docs extra (pip install -e '.[docs]')")

DOCS = Path(__file__).resolve().parent.parent / "docs"
sys.path.insert(0, str(DOCS / "_ext"))
sys.path.insert(0, str(DOCS))
movo_reference = importlib.import_module("movo_reference")
check_reference = importlib.import_module("check_reference")


@pytest.mark.parametrize("package", movo_reference.PACKAGES)
def test_every_public_name_has_documentation(package):
    names = movo_reference.public_names(package)
    undocumented = [n for n in names if movo_reference.documentation(package, n) is None]
    assert undocumented == []


@pytest.fixture
def toy_package(tmp_path, monkeypatch):
    root = tmp_path / "toy_reference_pkg"
    root.mkdir()
    (root / "__init__.py").write_text(
        "from toy_reference_pkg.things import Base, Child, LIMIT, SIZE, helper, bare\n"
        "__all__ = ['Base', 'Child', 'LIMIT', 'SIZE', 'helper', 'bare']\n"
    )
    (root / "things.py").write_text(
        textwrap.dedent(
            '''
            class Base:
                """A documented class."""

            class Child(Base):
                pass

            #: the documented constant.
            LIMIT = 3
            SIZE = 4

            def helper():
                """A documented function."""

            def bare():
                pass
            '''
        )
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    yield "toy_reference_pkg"
    for name in [m for m in sys.modules if m.startswith("toy_reference_pkg")]:
        del sys.modules[name]


def test_documentation_is_own_docstring_or_comment(toy_package):
    doc = {n: movo_reference.documentation(toy_package, n) for n in movo_reference.public_names(toy_package)}
    # Child inherits Base's docstring at runtime (inspect.getdoc), which must not count as its own.
    assert doc == {
        "Base": "A documented class.",
        "Child": None,
        "LIMIT": "the documented constant.",
        "SIZE": None,
        "helper": "A documented function.",
        "bare": None,
    }
    lines, undocumented = movo_reference.package_lines(toy_package)
    assert undocumented == [f"{toy_package}.{n}" for n in ("Child", "SIZE", "bare")]
    assert ".. autoclass:: toy_reference_pkg.Base" in lines and ".. py:data:: LIMIT" in lines


def test_check_reports_a_name_missing_from_the_built_page(tmp_path):
    site = tmp_path / "html"
    (site / "reference").mkdir(parents=True)
    for package in movo_reference.PACKAGES:
        ids = [f'id="{package}.{n}"' for n in movo_reference.public_names(package)]
        if package == "movo.geometry":
            ids.remove('id="movo.geometry.motion_maps"')
        (site / "reference" / f"{package.split('.', 1)[1]}.html").write_text("\n".join(ids))
    assert check_reference.missing(site) == [
        f"movo.geometry.motion_maps: no entry in {site / 'reference' / 'geometry.html'}"
    ]
    (site / "reference" / "vo.html").unlink()
    problems = check_reference.missing(site)
    assert problems[1] == f"{site / 'reference' / 'vo.html'}: no reference page for movo.vo"
    assert len(problems) == 2 + len(movo_reference.public_names("movo.vo"))
