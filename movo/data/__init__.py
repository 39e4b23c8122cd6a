"""Data of movo: frame-pair datasets in the sample schema, flow and depth front ends, caches.

Readers of real datasets (KITTI odometry, TUM RGB-D, DISCOMAN) and of a user's own frame folders
(:class:`FrameFolder`), with or without ground truth, the synthetic scene generator, the flow
estimators and depth sources that fill ``flow``/``depth``, and the ``movo prepare`` cache. See
docs/data.md.
"""

from movo._lazy import lazy_exports

#: public name -> the module defining it; imported on first use (PEP 562), so that ``movo prepare --help``
#: and the modules that need one reader do not import every reader, OpenCV and torch.
_EXPORTS: dict[str, str] = {
    **dict.fromkeys(["FramePairDataset", "MissingGroundTruthError"], "movo.data.base"),
    **dict.fromkeys(["FLOW_ESTIMATORS"], "movo.data.flow_estimators"),
    **dict.fromkeys(["CachedDataset", "open_cache"], "movo.data.cache"),
    **dict.fromkeys(["Discoman"], "movo.data.discoman"),
    **dict.fromkeys(["FrameFolder"], "movo.data.folder"),
    **dict.fromkeys(["DATASETS", "DEPTHS", "SOURCE_DEPTHS", "sequence_source"], "movo.data.factory"),
    **dict.fromkeys(
        ["DepthSource", "StereoSGBMDepth", "TorchDepth", "build_depth_source"], "movo.data.depth_sources"
    ),
    **dict.fromkeys(
        [
            "FlowEstimator",
            "OpenCVDISFlow",
            "OpenCVFarnebackFlow",
            "SkimageILKFlow",
            "SkimageTVL1Flow",
            "TorchFlow",
            "build_flow_estimator",
        ],
        "movo.data.flow_estimators",
    ),
    **dict.fromkeys(["KITTI_TRAIN_SEQUENCES", "KITTI_VAL_SEQUENCES", "KittiOdometry"], "movo.data.kitti"),
    **dict.fromkeys(["EVERY_SECOND_FRAME", "make_pairs", "sequence_name"], "movo.data.pairs"),
    **dict.fromkeys(["RENDER_VERSION"], "movo.data.synthetic.render"),
    **dict.fromkeys(["validate_sample"], "movo.sample"),
    **dict.fromkeys(["SynthesizedPairs"], "movo.data.synthesized"),
    **dict.fromkeys(["KITTI_PAPER_INTRINSICS", "SyntheticDataset"], "movo.data.synthetic.dataset"),
    **dict.fromkeys(["write_kitti"], "movo.data.synthetic.kitti_writer"),
    **dict.fromkeys(["TUM_CAMERAS", "TumRgbd", "UnknownCameraError"], "movo.data.tum"),
}

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS, globals())

__all__ = sorted(_EXPORTS)
