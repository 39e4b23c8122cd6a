"""movo._atomic: the atomic writers keep the old file when the writer fails and give open()'s file mode."""

from __future__ import annotations

import os
import stat

import pytest

import movo._atomic
from movo._atomic import atomic_path, atomic_write, write_text_atomic
from movo.testing import assert_docstring_examples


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
    assert_docstring_examples(movo._atomic, minimum=2, optionflags=0)


@pytest.fixture
def umask_027():
    previous = os.umask(0o027)
    yield 0o027
    os.umask(previous)


def test_new_files_get_the_mode_open_would_give(tmp_path, umask_027):
    plain = tmp_path / "plain.txt"
    with open(plain, "w") as handle:
        handle.write("x")
    write_text_atomic(tmp_path / "a.txt", "x")
    atomic_write(tmp_path / "b.bin", lambda f: f.write(b"x"))
    with atomic_path(tmp_path / "c.png") as tmp:
        tmp.write_bytes(b"x")
    expected = 0o666 & ~umask_027
    assert stat.S_IMODE(plain.stat().st_mode) == expected == 0o640
    for name in ("a.txt", "b.bin", "c.png"):
        assert stat.S_IMODE((tmp_path / name).stat().st_mode) == expected, name


def test_replaced_file_keeps_its_mode(tmp_path, umask_027):
    target = tmp_path / "metrics.json"
    target.write_text("old")
    os.chmod(target, 0o604)
    write_text_atomic(target, "new")
    assert target.read_text() == "new"
    assert stat.S_IMODE(target.stat().st_mode) == 0o604
