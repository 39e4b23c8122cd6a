"""The README's figure: flow, depth and the seven motion maps of one real TUM RGB-D frame pair.

Reads a TUM RGB-D sequence folder (default: the fr1/desk excerpt of the test data, found through
``MOVO_TEST_DATA``), estimates the flow with OpenCV's DIS, takes the Kinect depth and the motion-capture
ground truth (the titles' true DoF values), and draws the figure with :func:`movo.viz.plot_sample`::

    MOVO_TEST_DATA=/path/to/test-data python examples/motion_maps_figure.py --out docs/motion_maps_tum.png
"""

from __future__ import annotations

import argparse
import os
import warnings
from collections.abc import Sequence
from pathlib import Path

DEFAULT_SEQUENCE = "real/tum_rgbd/rgbd_dataset_freiburg1_desk_9frames"


def main(argv: Sequence[str] | None = None) -> Path:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", help=f"a TUM sequence folder (default $MOVO_TEST_DATA/{DEFAULT_SEQUENCE})")
    parser.add_argument("--frame", type=int, default=0, help="index of the pair (frame t of pair t, t+1)")
    parser.add_argument("--image-size", type=int, nargs=2, default=(240, 320), metavar=("H", "W"))
    parser.add_argument("--out", default="docs/motion_maps_tum.png", help="the PNG written")
    parser.add_argument("--dpi", type=int, default=80)
    args = parser.parse_args(argv)

    from movo.data import TumRgbd, build_flow_estimator
    from movo.viz import plot_sample

    if args.root is None:
        if "MOVO_TEST_DATA" not in os.environ:
            parser.error("give --root or set MOVO_TEST_DATA")
        args.root = Path(os.environ["MOVO_TEST_DATA"]) / DEFAULT_SEQUENCE
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the Kinect's depth lags the colour images by ~10 ms
        dataset = TumRgbd(
            args.root, camera="freiburg1", flow=build_flow_estimator("dis"), image_size=tuple(args.image_size)
        )
    sample = dataset[args.frame]
    title = f"TUM fr1/desk, frames {args.frame}-{args.frame + 1}: DIS flow, Kinect depth, motion-capture DoF"
    path = plot_sample(args.out, sample, title=title, dpi=args.dpi)
    print(f"wrote {path}")
    return path


if __name__ == "__main__":
    main()
