"""The synthetic scene generator: procedural rooms and streets rendered with exact depth, flow and poses.

One module per stage, each depending only on the ones before it: the layouts (:mod:`.scene`) and camera
paths (:mod:`.trajectories`) of a sequence (:mod:`.sequences`), the textures (:mod:`.textures`), the ray
caster (:mod:`.raycast`) and shading (:mod:`.shading`) behind the renderer (:mod:`.render`, with
``RENDER_VERSION``), the exact flow of a pair (:mod:`.exact_flow`), the sensor model (:mod:`.sensor`), the
dataset (:mod:`.dataset`, :class:`SyntheticDataset`) and its KITTI-layout writer (:mod:`.kitti_writer`).
The public names are importable from :mod:`movo.data`. See docs/data_synthetic.md.
"""

from movo._lazy import lazy_exports

#: public name -> the module defining it, imported on first use (as :mod:`movo.data`'s).
_EXPORTS: dict[str, str] = {
    **dict.fromkeys(["KITTI_PAPER_INTRINSICS", "SyntheticDataset"], "movo.data.synthetic.dataset"),
    **dict.fromkeys(["RENDER_VERSION"], "movo.data.synthetic.render"),
    **dict.fromkeys(["write_kitti"], "movo.data.synthetic.kitti_writer"),
}

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS, globals())

__all__ = sorted(_EXPORTS)
