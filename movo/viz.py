"""Figures of the scene motion decomposition: a pair's flow, depth and its seven motion maps side by side.

Drawn with matplotlib's object API on an Agg canvas (no pyplot state; the user's backend is left as it is)
and written atomically. The geometry comes from :func:`movo.geometry.motion_maps`; this module only draws.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from movo._atomic import atomic_path
from movo.geometry.motion_maps import MOTION_MAP_CHANNELS, motion_maps

__all__ = ["motion_maps_figure", "plot_motion_maps", "plot_sample"]

#: the DoF each of the seven maps measures (movo's channel order), and the DoFs' units.
_MAP_DOF = (0, 1, 2, 2, 3, 4, 5)
_DOF_NAMES = ("t_x", "t_y", "t_z", "r_x", "r_y", "r_z")
_UNITS = ("m", "m", "m", "rad", "rad", "rad")
#: percentile of |map| over the valid pixels that sets a map's colour limit (the degenerate t_z maps have
#: a few huge values near the principal point's row and column; the limit shows the bulk of the pixels).
_PERCENTILE = 98.0
#: the smallest colour limit (m or rad): a map that is 0 up to rounding (1e-16) shows white, not noise.
_MIN_LIMIT = 1e-6


def _numpy(value: Any, name: str, ndim: int) -> np.ndarray:
    array = np.asarray(value.detach().cpu() if hasattr(value, "detach") else value, dtype=np.float64)
    while array.ndim > ndim and array.shape[0] == 1:
        array = array[0]
    if array.ndim != ndim:
        raise ValueError(
            f"{name} must have {ndim} dimensions (optionally a batch of 1), got shape {array.shape}"
        )
    return array


def _symmetric_limit(values: np.ndarray, truth: float | None) -> float:
    """A colour limit L for the range [-L, L]: the bulk of |values|, and at least |truth|."""
    finite = np.abs(values[np.isfinite(values)])
    limit = float(np.percentile(finite, _PERCENTILE)) if finite.size else 0.0
    if truth is not None:
        limit = max(limit, abs(truth) * 1.25)
    return max(limit, _MIN_LIMIT)


def motion_maps_figure(
    flow: Any,
    depth: Any,
    maps: Any,
    valid: Any = None,
    motion: Sequence[float] | None = None,
    title: str = "",
) -> Any:
    """A 3 x 3 figure: the flow, the depth and the seven motion maps, each with its colour bar.

    **Convention:** maps use a diverging colour map centred at zero (colour limits ``-L, L``, ``L`` the
    98th percentile of ``|map|`` over the valid pixels, at least 1.25 |true DoF| and 1e-6), so a map that
    reads its DoF exactly is one flat colour at the DoF's value, which its colour bar marks. Pixels where
    ``valid`` is false are grey. Each map's title names it and, with ``motion``, the true value of its
    DoF. The flow panel shows ``|flow|`` in pixels with arrows of the flow on a sparse grid; the depth panel
    is metres (0 = unknown, grey).

    Args:
        flow: (2, H, W) forward flow in pixels (a batch of one is accepted).
        depth: (1, H, W) metric depth.
        maps: (7, H, W) motion maps in movo's channel order.
        valid: (7, H, W) or (1, H, W) bool, the pixels to show; default all.
        motion: the true 6-DoF vector (t_x, t_y, t_z, r_x, r_y, r_z), for the titles.
        title: figure title.

    Returns:
        The :class:`matplotlib.figure.Figure` (9 image axes and 9 colour-bar axes).

    Example:
        >>> import torch
        >>> figure = motion_maps_figure(torch.zeros(2, 4, 6), torch.ones(1, 4, 6), torch.zeros(7, 4, 6))
        >>> len(figure.axes)
        18
    """
    # matplotlib is imported on first use: importing movo (and movo.viz) does not need it.
    from matplotlib import colormaps
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    flow = _numpy(flow, "flow", 3)
    depth = _numpy(depth, "depth", 3)
    maps = _numpy(maps, "maps", 3)
    if flow.shape[0] != 2 or depth.shape[0] != 1 or maps.shape[0] != 7:
        raise ValueError(
            f"expected flow (2, H, W), depth (1, H, W), maps (7, H, W); got {flow.shape}, {depth.shape}, "
            f"{maps.shape}"
        )
    height, width = maps.shape[1:]
    if flow.shape[1:] != (height, width) or depth.shape[1:] != (height, width):
        raise ValueError(f"flow {flow.shape}, depth {depth.shape} and maps {maps.shape} differ in size")
    valid = np.ones_like(maps, dtype=bool) if valid is None else _numpy(valid, "valid", 3).astype(bool)
    valid = np.broadcast_to(valid, maps.shape)
    if motion is not None and len(motion) != 6:
        raise ValueError(f"motion must be the 6-DoF vector, got {len(motion)} numbers")

    panel = (4.0, max(1.2, 4.0 * height / width))  # inches per panel, the image's aspect
    figure = Figure(figsize=(3 * panel[0] + 1.5, 3 * panel[1] + 1.4), layout="constrained")
    FigureCanvasAgg(figure)
    axes = figure.subplots(3, 3).ravel()
    diverging = colormaps["RdBu_r"].with_extremes(bad="0.75")

    magnitude = np.hypot(flow[0], flow[1])
    image = axes[0].imshow(magnitude, cmap="magma", interpolation="nearest")
    step = max(1, int(math.ceil(max(height, width) / 24)))
    v, u = np.mgrid[step // 2 : height : step, step // 2 : width : step]
    axes[0].quiver(u, v, flow[0][v, u], flow[1][v, u], color="c", angles="xy", scale_units="xy", scale=1)
    axes[0].set_title("flow |du, dv| (px), arrows to scale", fontsize=9)
    figure.colorbar(image, ax=axes[0], shrink=0.9)

    known = np.isfinite(depth[0]) & (depth[0] > 0)
    image = axes[1].imshow(
        np.where(known, depth[0], np.nan),
        cmap=colormaps["viridis"].with_extremes(bad="0.75"),
        interpolation="nearest",
    )
    axes[1].set_title("depth (m)", fontsize=9)
    figure.colorbar(image, ax=axes[1], shrink=0.9)

    for c, name in enumerate(MOTION_MAP_CHANNELS):
        axis = axes[2 + c]
        values = np.where(valid[c], maps[c], np.nan)
        dof = _MAP_DOF[c]
        truth = None if motion is None else float(motion[dof])
        limit = _symmetric_limit(values, truth)
        image = axis.imshow(values, cmap=diverging, vmin=-limit, vmax=limit, interpolation="nearest")
        label = f"map {name}"
        if truth is not None:
            label += f"   true {_DOF_NAMES[dof]} = {truth:+.4g} {_UNITS[dof]}"
        axis.set_title(label, fontsize=9)
        bar = figure.colorbar(image, ax=axis, shrink=0.9)
        if truth is not None:
            bar.ax.axhline(truth, color="k", linewidth=1.5)  # the true value on the colour bar
    for axis in axes:
        axis.set_xticks([])
        axis.set_yticks([])
    if title:
        figure.suptitle(title, fontsize=10)
    return figure


def plot_motion_maps(
    path: str | os.PathLike, flow: Any, depth: Any, maps: Any, valid: Any = None, *, dpi: int = 110, **options
) -> Path:
    """Write :func:`motion_maps_figure` as a PNG (or the format of the suffix), atomically.

    ``flow``, ``depth``, ``maps``, ``valid`` and the keyword ``options`` (``motion``, ``title``) are
    :func:`motion_maps_figure`'s; ``dpi`` the resolution. Returns the path.
    """
    figure = motion_maps_figure(flow, depth, maps, valid, **options)
    path = Path(path)
    with atomic_path(path, suffix=path.suffix or ".png") as temporary:
        figure.savefig(temporary, dpi=dpi, format=(path.suffix[1:] or "png"))
    return path


def plot_sample(
    path: str | os.PathLike, sample: Mapping[str, Any], title: str | None = None, dpi: int = 110
) -> Path:
    """The figure of one frame pair of any movo dataset (the sample schema of docs/conventions.md).

    The motion maps are computed from the sample's ``flow``, ``depth`` and ``camera_matrix``
    (:func:`movo.geometry.motion_maps`); pixels outside the sample's ``valid`` mask or the maps' own
    validity mask are grey. With ground truth (``pose``) the titles carry the true DoF values.

    Args:
        path: the PNG written.
        sample: a sample dict with ``flow`` (2, H, W), ``depth`` (1, H, W), ``camera_matrix`` (3, 3) and
            optionally ``valid``, ``pose``, ``sequence``, ``frame``.
        title: figure title; default ``"<sequence> frame <frame>"``.

    Returns:
        The path written.
    """
    missing = [key for key in ("flow", "depth", "camera_matrix") if key not in sample]
    if missing:
        raise KeyError(f"plot_sample needs the sample keys {missing} (e.g. a dataset with a flow estimator)")
    flow = torch.as_tensor(sample["flow"], dtype=torch.float64)[None]
    depth = torch.as_tensor(sample["depth"], dtype=torch.float64)[None]
    camera_matrix = torch.as_tensor(sample["camera_matrix"], dtype=torch.float64)[None]
    maps, mask = motion_maps(flow, depth, camera_matrix, return_mask=True)
    if "valid" in sample:
        mask = mask & torch.as_tensor(sample["valid"], dtype=torch.bool)[None]
    pose = sample.get("pose")
    motion = None if pose is None else [float(v) for v in torch.as_tensor(pose).flatten()]
    if title is None:
        title = f"{sample.get('sequence', '')} frame {int(sample['frame'])}" if "frame" in sample else ""
    return plot_motion_maps(path, flow[0], depth[0], maps[0], mask[0], motion=motion, title=title, dpi=dpi)
