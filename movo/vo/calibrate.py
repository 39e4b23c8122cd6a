"""``python -m movo.vo.calibrate``: choose the hybrid's prior for a checkpoint on synthetic validation data.

Example::

    python -m movo.vo.calibrate --checkpoint best.ckpt --scene indoor --image-size 240 320 --out prior.json

Renders validation sequences with :class:`movo.data.SyntheticDataset` (seeds that no table trains or
tests on; depth noise and holes as the tables'), estimates their flow with ``--flow`` at the solver's
``--image-size``, and runs :func:`movo.vo.hybrid.calibrate_prior`: ``sigma`` is the network's RMS error
per DoF, ``weight`` the prior weight of :data:`~movo.vo.hybrid.DEFAULT_WEIGHTS` with the smallest mean
normalised error. The real frames a result is reported on are never used.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from movo._digest import sha256_file
from movo.data import build_flow_estimator
from movo.data.factory import sequence_source
from movo.vo.hybrid import PriorCalibration, calibrate_prior
from movo.vo.methods import NetworkMethod, load_checkpoint

__all__ = ["calibrate_checkpoint", "main"]

#: seed of the validation scenes: the tables' splits use 11000-13999 (indoor) and 31000-33999 (outdoor).
VALIDATION_SEED = 90_000


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m movo.vo.calibrate", description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", required=True, type=Path, help="trained VisualOdometryTask")
    parser.add_argument("--scene", choices=("indoor", "handheld", "outdoor"), default="indoor")
    parser.add_argument(
        "--image-size",
        nargs=2,
        type=int,
        required=True,
        metavar=("H", "W"),
        help="the size the hybrid's solver will run at",
    )
    parser.add_argument("--flow", choices=("dis", "tvl1", "ilk", "farneback"), default="dis")
    parser.add_argument("--sequences", type=int, default=4, help="validation sequences")
    parser.add_argument("--sequence-length", type=int, default=17, help="frames per sequence")
    parser.add_argument("--seed", type=int, default=VALIDATION_SEED)
    parser.add_argument("--depth-noise", type=float, default=0.0025, help="as the indoor table")
    parser.add_argument("--depth-holes", type=float, default=0.02, help="as the indoor table")
    parser.add_argument("--out", required=True, type=Path, help="the calibration JSON written")
    return parser


def calibrate_checkpoint(
    checkpoint: str | Path,
    image_size: Sequence[int],
    scene: str = "indoor",
    *,
    flow: str = "dis",
    sequences: int = 4,
    sequence_length: int = 17,
    seed: int = VALIDATION_SEED,
    depth_noise: float = 0.0025,
    depth_holes: float = 0.02,
) -> PriorCalibration:
    """The hybrid's prior for ``checkpoint`` at the solver's ``image_size``, chosen on synthetic validation
    sequences of ``scene`` (see the module docstring); its ``source`` records how, and the checkpoint's
    SHA-256 (:func:`~movo.vo.hybrid.check_prior_checkpoint`).

    Raises:
        FileNotFoundError, ValueError: ``checkpoint`` is missing or not a checkpoint.
    """
    checkpoint = Path(checkpoint)
    network = NetworkMethod(load_checkpoint(checkpoint), checkpoint)
    options = {
        "scene": scene,
        "num_sequences": sequences,
        "sequence_length": sequence_length,
        "seed": seed,
        "image_size": [int(s) for s in image_size],
        "depth_noise": depth_noise,
        "depth_holes": depth_holes,
    }
    dataset = sequence_source("synthetic", options, depth="files")
    source = {
        "dataset": "movo.data.SyntheticDataset",
        **options,
        "flow": flow,
        "checkpoint": str(checkpoint.resolve()),
        "checkpoint_sha256": sha256_file(checkpoint),
    }
    return calibrate_prior(network, dataset, build_flow_estimator(flow), source=source)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the calibration; returns 0, or 2 on a user error."""
    args = _parser().parse_args(list(sys.argv[1:] if argv is None else argv))
    try:
        calibration = calibrate_checkpoint(
            args.checkpoint,
            args.image_size,
            args.scene,
            flow=args.flow,
            sequences=args.sequences,
            sequence_length=args.sequence_length,
            seed=args.seed,
            depth_noise=args.depth_noise,
            depth_holes=args.depth_holes,
        )
    except (FileNotFoundError, ValueError) as error:
        print(f"movo.vo.calibrate: error: {error}", file=sys.stderr)
        return 2
    calibration.save(args.out)
    print(f"sigma (t m, r rad): {[f'{s:.3g}' for s in calibration.sigma]}")
    for weight, score in calibration.scores.items():
        print(f"  weight {weight:>6}: mean |error| / sigma = {score:.4f}")
    print(f"chosen weight {calibration.weight:g} on {calibration.num_pairs} pairs; wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
