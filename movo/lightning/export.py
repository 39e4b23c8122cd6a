"""``movo export``: a trained network together with its input representation as ONNX and TorchScript.

The exported graph takes the raw tensors the representation reads (e.g. ``flow``, ``depth``,
``camera_matrix`` for motion maps) and returns the (B, 6) relative pose, so a deployment computes motion
maps inside the graph exactly as in training. Every export is checked against PyTorch on fresh inputs:
onnxruntime for ONNX, the reloaded module for TorchScript.
"""

from __future__ import annotations

import json
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import torch
from torch import nn

from movo._atomic import atomic_path, write_text_atomic
from movo.lightning.task import LEAST_SQUARES, VisualOdometryTask

__all__ = ["ExportedPoseModel", "example_inputs", "export_onnx", "export_torchscript"]

#: Batch keys a representation may read, in the order the exported graph takes them.
INPUT_ORDER: tuple[str, ...] = (
    "image",
    "image_next",
    "flow",
    "depth",
    "depth_next",
    "valid",
    "camera_matrix",
)


class ExportedPoseModel(nn.Module):
    """Representation + pose network as one module taking tensors in :data:`INPUT_ORDER` order.

    Args:
        representation: a movo input representation (reads a batch dict, has ``required_keys``).
        network: the pose network, (B, C, H, W) -> (B, 6).
        input_names: the batch keys, in the order ``forward`` takes them.
    """

    def __init__(self, representation: nn.Module, network: nn.Module, input_names: Sequence[str]) -> None:
        super().__init__()
        self.representation = representation
        self.network = network
        self.input_names = tuple(input_names)

    def forward(self, *inputs: torch.Tensor) -> torch.Tensor:
        batch = dict(zip(self.input_names, inputs, strict=True))
        return self.network(self.representation(batch))


def required_inputs(representation: nn.Module) -> tuple[str, ...]:
    """The batch keys ``representation`` reads, in :data:`INPUT_ORDER` order."""
    keys = set(getattr(representation, "required_keys", ()))
    if getattr(representation, "mask_invalid", False):
        keys.add("valid")
    unknown = keys - set(INPUT_ORDER)
    if unknown or not keys:
        raise ValueError(f"cannot export a representation reading {sorted(keys)}; supported: {INPUT_ORDER}")
    return tuple(k for k in INPUT_ORDER if k in keys)


def example_inputs(
    names: Sequence[str], input_size: Sequence[int], batch_size: int = 1, seed: int = 0
) -> tuple[torch.Tensor, ...]:
    """Plausible random inputs: flow of a few pixels, depth 1..10 m, a centred pinhole K, images in [0, 1]."""
    height, width = (int(s) for s in input_size)
    generator = torch.Generator().manual_seed(seed)
    focal = 0.9 * width
    camera_matrix = torch.tensor(
        [[focal, 0.0, (width - 1) / 2], [0.0, focal, (height - 1) / 2], [0.0, 0.0, 1.0]]
    )
    made = {
        "image": lambda: torch.rand(batch_size, 3, height, width, generator=generator),
        "image_next": lambda: torch.rand(batch_size, 3, height, width, generator=generator),
        "flow": lambda: 2.0 * torch.randn(batch_size, 2, height, width, generator=generator),
        "depth": lambda: 1.0 + 9.0 * torch.rand(batch_size, 1, height, width, generator=generator),
        "depth_next": lambda: 1.0 + 9.0 * torch.rand(batch_size, 1, height, width, generator=generator),
        "valid": lambda: torch.rand(batch_size, 1, height, width, generator=generator) > 0.1,
        "camera_matrix": lambda: camera_matrix.expand(batch_size, 3, 3).clone(),
    }
    return tuple(made[name]() for name in names)


def export_onnx(
    model: ExportedPoseModel,
    path: str | Path,
    inputs: tuple[torch.Tensor, ...],
    opset: int = 17,
) -> Path:
    """Export ``model`` to ONNX with a dynamic batch dimension (written atomically).

    Args:
        model: the module to export.
        path: the ``.onnx`` file.
        inputs: example inputs in ``model.input_names`` order.
        opset: ONNX opset (17 has every operator movo's representations use).

    Returns:
        The path written.
    """
    path = Path(path)
    axes = {name: {0: "batch"} for name in (*model.input_names, "pose")}
    with atomic_path(path, suffix=".tmp") as tmp:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            torch.onnx.export(
                model.eval(),
                tuple(inputs),
                str(tmp),
                input_names=list(model.input_names),
                output_names=["pose"],
                dynamic_axes=axes,
                opset_version=opset,
                dynamo=False,
            )
    return path


def export_torchscript(model: ExportedPoseModel, path: str | Path, inputs: tuple[torch.Tensor, ...]) -> Path:
    """Trace ``model`` to TorchScript and save it (written atomically)."""
    path = Path(path)
    with atomic_path(path, suffix=".tmp") as tmp, warnings.catch_warnings(), torch.no_grad():
        warnings.simplefilter("ignore")
        traced = torch.jit.trace(model.eval(), tuple(inputs), check_trace=False)
        torch.jit.save(traced, str(tmp))
    return path


def onnx_outputs(path: str | Path, names: Sequence[str], inputs: Sequence[torch.Tensor]) -> torch.Tensor:
    """The ONNX model's ``pose`` output under onnxruntime (CPU)."""
    import onnxruntime  # an optional dependency (the "onnx" extra), needed only by the ONNX check

    session = onnxruntime.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    feed = {name: tensor.numpy() for name, tensor in zip(names, inputs, strict=True)}
    return torch.from_numpy(session.run(["pose"], feed)[0])


def load_task(checkpoint: str | Path) -> VisualOdometryTask:
    """The ``VisualOdometryTask`` of a Lightning checkpoint, on CPU, in eval mode."""
    path = Path(checkpoint)
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint: no file {str(path)!r}")
    return VisualOdometryTask.load_from_checkpoint(str(path), map_location="cpu", weights_only=False).eval()


def export_task(
    task: VisualOdometryTask,
    output_dir: str | Path,
    formats: Sequence[str] = ("onnx", "torchscript"),
    opset: int = 17,
    tolerance: float = 1e-4,
    check: bool = True,
) -> dict[str, Any]:
    """Export a task's representation + network and check the exports against PyTorch.

    **Convention:** the graph's inputs are at the network's ``input_size`` (resize first); the output is
    the (B, 6) vector (t_x, t_y, t_z, r_x, r_y, r_z) of ``T_rel``. The check feeds a batch of 2 fresh random
    inputs (not the tracing example) and compares to ``tolerance`` (absolute, on every output).

    Args:
        task: a ``VisualOdometryTask``.
        output_dir: folder of ``model.onnx``, ``model.torchscript.pt`` and ``model.json``.
        formats: any of "onnx", "torchscript".
        opset: ONNX opset.
        tolerance: the largest accepted absolute difference to PyTorch.
        check: run the parity check.

    Returns:
        A report dict: files, input names and shapes, and the max absolute difference per format.

    Raises:
        ValueError: an unknown format, a model that cannot be exported, or a failed parity check.
    """
    unknown = [f for f in formats if f not in ("onnx", "torchscript")]
    if unknown or not formats:
        raise ValueError(f"--format: choose from 'onnx', 'torchscript', got {list(formats)}")
    if task.hparams.network == LEAST_SQUARES:
        raise ValueError("the least_squares model has no network to export (it is an iterative solver)")
    names = required_inputs(task.representation)
    model = ExportedPoseModel(task.representation, task.network, names).eval()
    size = tuple(task.input_size)
    example = example_inputs(names, size, batch_size=1, seed=0)
    fresh = example_inputs(names, size, batch_size=2, seed=1)
    with torch.no_grad():
        expected = model(*fresh)
    output_dir = Path(output_dir)
    report: dict[str, Any] = {
        "inputs": {n: [-1, *t.shape[1:]] for n, t in zip(names, example, strict=True)},
        "output": {"pose": [-1, 6], "order": ["t_x", "t_y", "t_z", "r_x", "r_y", "r_z"]},
        "network": task.hparams.network,
        "input": task.hparams.input,
        "input_size": list(size),
        "files": {},
        "max_abs_error": {},
    }
    if "onnx" in formats:
        path = export_onnx(model, output_dir / "model.onnx", example, opset=opset)
        report["files"]["onnx"] = str(path)
        if check:
            report["max_abs_error"]["onnx"] = float((onnx_outputs(path, names, fresh) - expected).abs().max())
    if "torchscript" in formats:
        path = export_torchscript(model, output_dir / "model.torchscript.pt", example)
        report["files"]["torchscript"] = str(path)
        if check:
            with torch.no_grad():
                actual = torch.jit.load(str(path))(*fresh)
            report["max_abs_error"]["torchscript"] = float((actual - expected).abs().max())
    meta = output_dir / "model.json"
    write_text_atomic(meta, json.dumps(report, indent=2))
    failed = {k: v for k, v in report["max_abs_error"].items() if not v <= tolerance}
    if failed:
        raise ValueError(f"parity check failed (tolerance {tolerance:g}): max abs error {failed}")
    return report
