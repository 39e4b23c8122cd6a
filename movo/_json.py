"""JSON of movo's result files: JSON has no NaN or infinity, so they are written as ``null``."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any


def json_safe(value: Any) -> Any:
    """``value`` with every non-finite float replaced by ``None``, through mappings, lists and tuples.

    **Convention:** mappings become dicts with string keys (``str(key)``, so ``1`` and ``"1"`` read back
    alike and ``sort_keys`` never compares an int with a string); tuples become lists, as they read back.

    Example:
        >>> json_safe({"ate": float("nan"), "rpe": [1.0, float("inf")], 3: (2.0,)})
        {'ate': None, 'rpe': [1.0, None], '3': [2.0]}
    """
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, Mapping):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_safe(v) for v in value]
    return value
