"""movo: learnable visual odometry with scene motion decomposition.

Sub-packages:

- :mod:`movo.geometry`: differentiable camera geometry, poses, rigid flow and motion maps.
- :mod:`movo.nn`: gated convolutions, the pose regressor, baselines, input representations and losses.
- :mod:`movo.metrics`: trajectory I/O and the KITTI / RPE / ATE metrics.
- :mod:`movo.data`: the synthetic scene generator, dataset readers, flow and depth front ends.
- :mod:`movo.lightning`: LightningModule, LightningDataModule, callbacks and the ``movo`` CLI.
- :mod:`movo.vo`: visual odometry of whole sequences (:func:`movo.odometry`, ``movo odometry``).
"""

from movo._lazy import lazy_exports

__version__ = "0.1.0"
_SUBPACKAGES = ("data", "experiments", "geometry", "lightning", "metrics", "models", "nn", "vo")
__all__ = ["__version__", "odometry", *_SUBPACKAGES]

# ``movo.odometry`` and the subpackages (``movo.geometry``, as Kornia exposes ``kornia.geometry``) are
# imported on first use, so that ``import movo`` stays light.
__getattr__, __dir__ = lazy_exports(
    __name__, {"odometry": "movo.vo.pipeline", **{name: f"movo.{name}" for name in _SUBPACKAGES}}, globals()
)
