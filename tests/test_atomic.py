"""movo._atomic: the path-based atomic writer keeps the old file when the writer fails."""

from __future__ import annotations

import doctest

import pytest

import movo._atomic
from movo._atomic import atomic_path


def test_atomic_path_keeps_previous_file_on_failure(tmp_path):
    target = tmp_path / "plot.png"
    target.write_text("previous")
    with pytest.raises(RuntimeError), atomic_path(target) as tmp:
        assert tmp.parent == tmp_path and tmp.suffix == ".png" and tmp != target
        tmp.write_text("half")
        raise RuntimeError("killed")
    assert target.read_text() == "previous"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["plot.png"]  # no temporary left


def test_atomic_path_replaces_on_success_with_given_suffix(tmp_path):
    target = tmp_path / "sub" / "data.pt"
    with atomic_path(target, suffix=".tmp") as tmp:
        assert tmp.suffix == ".tmp" and not target.exists()
        tmp.write_bytes(b"new")
    assert target.read_bytes() == b"new"
    assert sorted(p.name for p in target.parent.iterdir()) == ["data.pt"]


def test_docstring_examples():
    result = doctest.testmod(movo._atomic)
    assert result.failed == 0 and result.attempted >= 2
