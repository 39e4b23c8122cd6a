"""Flow and depth front ends, under their former name.

The flow estimators live in :mod:`movo.data.flow_estimators`, the depth sources in
:mod:`movo.data.depth_sources`; ``movo.data.frontends.X`` keeps working for every public name of both.
"""

from __future__ import annotations

from movo.data import depth_sources, flow_estimators
from movo.data.depth_sources import *  # noqa: F403
from movo.data.flow_estimators import *  # noqa: F403

__all__ = [*flow_estimators.__all__, *depth_sources.__all__]
