"""The sample schema of movo's frame-pair datasets, its validation and resizing: see :mod:`movo.sample`.

The schema lives in :mod:`movo.sample`, which both :mod:`movo.data` and :mod:`movo.nn` import; this module
keeps the names at the path the readers have always used.
"""

from movo.sample import (
    OPTIONAL_KEYS,
    REQUIRED_KEYS,
    SAMPLE_SHAPES,
    SPATIAL_KEYS,
    check_batch,
    resize_depth,
    resize_flow,
    resize_image,
    resize_sample,
    validate_sample,
)

__all__ = [
    "OPTIONAL_KEYS",
    "REQUIRED_KEYS",
    "SAMPLE_SHAPES",
    "SPATIAL_KEYS",
    "check_batch",
    "resize_depth",
    "resize_flow",
    "resize_image",
    "resize_sample",
    "validate_sample",
]
