"""Atomic file writes shared by every layer of movo (no dependencies beyond the standard library).

A file is written under a temporary name in its own folder, flushed, then renamed over the target
(``os.replace``), so an interrupted run never leaves a truncated file and never damages the previous one.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any


def atomic_write(path: str | os.PathLike, write: Callable[[Any], None], mode: str = "wb") -> Path:
    """Write a file through ``write(file_object)`` under a temporary name, then rename it to ``path``.

    The temporary file lives in the target folder (a rename across file systems would not be atomic) and
    is removed when ``write`` raises.

    Args:
        path: the final file name; its folder is created when missing.
        write: called with the open temporary file.
        mode: ``"wb"`` or ``"w"``.

    Returns:
        ``path`` as a :class:`~pathlib.Path`.

    Example:
        >>> import tempfile, pathlib
        >>> p = pathlib.Path(tempfile.mkdtemp()) / "a.txt"
        >>> _ = atomic_write(p, lambda f: f.write("hi"), mode="w")
        >>> p.read_text()
        'hi'
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, mode) as handle:
            write(handle)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise
    return path


def write_text_atomic(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` to ``path`` atomically (see :func:`atomic_write`)."""
    return atomic_write(path, lambda handle: handle.write(text), mode="w")


@contextmanager
def atomic_path(path: str | os.PathLike, suffix: str | None = None) -> Iterator[Path]:
    """A temporary file name next to ``path``, renamed to ``path`` when the ``with`` block succeeds.

    For writers that take a file name rather than a file object (``torch.save``, ``savefig``,
    ``torch.onnx.export``). The name keeps ``path``'s suffix (or ``suffix``), so writers that pick a
    format from it still do; the temporary file is removed when the block raises.

    Example:
        >>> import tempfile, pathlib
        >>> p = pathlib.Path(tempfile.mkdtemp()) / "b.txt"
        >>> with atomic_path(p) as tmp:
        ...     _ = tmp.write_text("ok")
        >>> p.read_text(), sorted(x.name for x in p.parent.iterdir())
        ('ok', ['b.txt'])
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(
        prefix=f".{path.stem}.", suffix=path.suffix if suffix is None else suffix, dir=path.parent
    )
    os.close(fd)
    try:
        yield Path(tmp)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)
