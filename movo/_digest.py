"""SHA-256 digests of files and of values: what a run's protocol records to tell its inputs apart."""

from __future__ import annotations

import hashlib
import json
import os
from typing import Any

__all__ = ["sha256_file", "sha256_value"]


def sha256_file(path: str | os.PathLike) -> str:
    """SHA-256 (hex) of a file's bytes, read in blocks.

    Example:
        >>> import tempfile, pathlib
        >>> path = pathlib.Path(tempfile.mkdtemp()) / "empty"
        >>> _ = path.write_bytes(b"")
        >>> sha256_file(path)[:16]  # the digest of no bytes
        'e3b0c44298fc1c14'
    """
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def sha256_value(value: Any) -> str:
    """SHA-256 (hex) of a JSON-able value (keys sorted, floats as Python's shortest round-trip repr).

    Example:
        >>> sha256_value({"b": [1.5, "x"], "a": None}) == sha256_value({"a": None, "b": [1.5, "x"]})
        True
    """
    text = json.dumps(value, sort_keys=True, separators=(",", ":"), allow_nan=True)
    return hashlib.sha256(text.encode()).hexdigest()
