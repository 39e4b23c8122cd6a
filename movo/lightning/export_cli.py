"""The ``movo export`` command line (:mod:`movo.lightning.export` does the work).

Kept apart from the export code, which imports torch at module level, so that ``movo export --help``
answers without importing torch: the export module is imported once the arguments are parsed.
"""

from __future__ import annotations

import argparse
from collections.abc import Mapping, Sequence
from typing import Any

__all__ = ["main"]


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="movo export",
        description="Export a trained movo network with its input representation to ONNX and TorchScript, "
        "checked against PyTorch (and onnxruntime).",
    )
    parser.add_argument("checkpoint", help="a Lightning checkpoint written by 'movo fit'")
    parser.add_argument("-o", "--output-dir", default="export", help="folder of the exported files")
    parser.add_argument(
        "--format",
        nargs="+",
        default=["onnx", "torchscript"],
        choices=["onnx", "torchscript"],
        dest="formats",
    )
    parser.add_argument("--opset", type=int, default=17, help="ONNX opset version")
    parser.add_argument("--tolerance", type=float, default=1e-4, help="max abs difference to PyTorch")
    parser.add_argument("--no-check", action="store_true", help="skip the parity check")
    return parser


def main(argv: Sequence[str] | None = None) -> Mapping[str, Any]:
    """``movo export CHECKPOINT [-o DIR] [--format onnx torchscript] [--opset 17] [--tolerance 1e-4]``.

    Returns:
        The report of :func:`export_task` (also written to ``DIR/model.json``).
    """
    args = _parser().parse_args(None if argv is None else list(argv))
    from movo.lightning.export import export_task, load_task  # here, not on top: --help imports no torch

    task = load_task(args.checkpoint)
    report = export_task(task, args.output_dir, args.formats, args.opset, args.tolerance, not args.no_check)
    for fmt, path in report["files"].items():
        error = report["max_abs_error"].get(fmt)
        check = "" if error is None else f" (max abs difference to PyTorch {error:.2e})"
        print(f"{fmt}: {path}{check}")
    return report
