"""The sample schema of movo's frame-pair datasets, its validation and resizing: see :mod:`movo.sample`.

The schema lives in :mod:`movo.sample`, which both :mod:`movo.data` and :mod:`movo.nn` import; this module
keeps the names at the path the readers have always used.
"""

from movo import sample as _schema
from movo.sample import *  # noqa: F403 (exactly the names of movo.sample.__all__)

__all__ = list(_schema.__all__)
