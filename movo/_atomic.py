"""Atomic file writes shared by every layer of movo (no dependencies beyond the standard library).

A file is written under a temporary name in its own folder, flushed, then renamed over the target
(``os.replace``), so an interrupted run never leaves a truncated file and never damages the previous one.

The file gets the permissions a plain ``open(path, "w")`` would give it: ``0o666`` less the process's umask
for a new file, the previous file's mode when one is replaced (``tempfile.mkstemp`` alone would make every
file private, ``0o600``).
"""

from __future__ import annotations

import os
import secrets
import stat
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any


def _create_temporary(path: Path, suffix: str) -> tuple[int, str]:
    """Create and open a new, empty file next to ``path``, with the mode ``open(path, "w")`` would give.

    Returns:
        The open descriptor (write-only) and the file's name.
    """
    try:
        previous_mode = stat.S_IMODE(os.stat(path).st_mode)
    except FileNotFoundError:
        previous_mode = None
    while True:
        tmp = str(path.parent / f".{path.stem}.{secrets.token_hex(4)}{suffix}")
        try:
            # ``0o666`` through ``os.open``: the kernel applies the umask (and any default ACL), exactly as
            # for ``open()``; reading the umask with ``os.umask`` would change it for every other thread.
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0), 0o666)
        except FileExistsError:
            continue
        break
    if previous_mode is not None:
        os.chmod(tmp, previous_mode)
    return fd, tmp


def atomic_write(path: str | os.PathLike, write: Callable[[Any], None], mode: str = "wb") -> Path:
    """Write a file through ``write(file_object)`` under a temporary name, then rename it to ``path``.

    The temporary file lives in the target folder (a rename across file systems would not be atomic) and
    is removed when ``write`` raises. The file's mode is the one ``open(path, "w")`` would give it.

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
    fd, tmp = _create_temporary(path, suffix=f"{path.suffix}.tmp")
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
    format from it still do; the temporary file is removed when the block raises. The file's mode is the
    one ``open(path, "w")`` would give it, as long as the writer writes into the file rather than
    replacing it.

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
    fd, tmp = _create_temporary(path, suffix=path.suffix if suffix is None else suffix)
    os.close(fd)
    try:
        yield Path(tmp)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)
