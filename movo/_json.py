"""JSON of movo's result files: JSON has no NaN or infinity, so they are written as ``null``."""

from __future__ import annotations

import math
from typing import Any


def json_safe(value: Any) -> Any:
    """``value`` with every non-finite float replaced by ``None``, through dicts, lists and tuples.

    Example:
        >>> json_safe({"ate": float("nan"), "rpe": [1.0, float("inf")]})
        {'ate': None, 'rpe': [1.0, None]}
    """
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_safe(v) for v in value]
    return value
