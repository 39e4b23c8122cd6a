"""Pair sampling: which (frame t, frame t + stride) pairs a dataset yields, and the sequence names in them.

``stride`` is the gap inside a pair, ``step`` the distance between the first frames of successive
pairs. The paper's "every second frame" on DISCOMAN is ``stride=2, step=2``: the sequence is subsampled
by two and consecutive frames of the subsampled sequence are paired, (0, 2), (2, 4), ...; the
trajectory chained from those predictions covers every second frame.
"""

from __future__ import annotations

import numbers
import os
from collections.abc import Mapping

__all__ = ["EVERY_SECOND_FRAME", "Pair", "make_pairs", "sequence_name"]

#: (sequence, frame_t, frame_t_plus_stride)
Pair = tuple[str, int, int]

#: the paper's DISCOMAN sampling, as keyword arguments of :func:`make_pairs` and of every reader.
EVERY_SECOND_FRAME = {"stride": 2, "step": 2}


def make_pairs(num_frames: Mapping[str, int], stride: int = 1, step: int = 1) -> list[Pair]:
    """All pairs ``(sequence, t, t + stride)`` with ``t = 0, step, 2·step, ...`` inside each sequence.

    Args:
        num_frames: frames per sequence, in the order the pairs should come.
        stride: gap between the two frames of a pair (>= 1).
        step: gap between the first frames of successive pairs (>= 1).

    Returns:
        The pairs, sequence by sequence.

    Example:
        >>> make_pairs({"00": 5}, stride=2, step=2)
        [('00', 0, 2), ('00', 2, 4)]
        >>> make_pairs({"00": 4}, stride=1)
        [('00', 0, 1), ('00', 1, 2), ('00', 2, 3)]
    """
    for name, value in (("stride", stride), ("step", step)):
        if not isinstance(value, int) or isinstance(value, bool) or value < 1:
            raise ValueError(f"{name} must be a positive int, got {value!r}")
    pairs: list[Pair] = []
    for sequence, count in num_frames.items():
        if count < 0:
            raise ValueError(f"num_frames[{sequence!r}] must be >= 0, got {count}")
        pairs.extend((sequence, t, t + stride) for t in range(0, count - stride, step))
    return pairs


def sequence_name(name: str | int | os.PathLike) -> str:
    """A sequence name as the readers and data modules use it: a string, integers written the KITTI way.

    **Convention:** an integer ``n >= 0`` is ``f"{n:02d}"``, KITTI's two-digit name. YAML (and so every
    ``--data.*_sequences`` list on the command line) reads unquoted ``00`` ... ``07`` as the integers
    0 ... 7 and ``10`` ... ``21`` as integers too, while ``08`` and ``09`` stay strings (they are not octal
    numbers): ``"[00, 02, 08, 09]"`` arrives as ``[0, 2, "08", "09"]`` and means KITTI 00, 02, 08, 09.
    Names with more digits must be quoted in YAML (an unquoted ``000010`` is the octal number 8).
    Strings and paths are kept as they are.

    Raises:
        TypeError: for anything else (a float, a bool, ``None``).
        ValueError: for a negative integer.

    Example:
        >>> [sequence_name(n) for n in (0, 2, "08", 10)]
        ['00', '02', '08', '10']
    """
    if isinstance(name, bool) or not isinstance(name, (str, numbers.Integral, os.PathLike)):
        raise TypeError(f"a sequence name must be a string or an integer, got {name!r}")
    if isinstance(name, numbers.Integral):
        if name < 0:
            raise ValueError(f"a sequence number must be >= 0, got {name}")
        return f"{int(name):02d}"
    return os.fspath(name)
