"""Trained pose networks that ship with movo, by name: weights and the hybrid's prior, inside the package.

A shipped model is a pair of files in this folder: ``NAME.ckpt``, a Lightning checkpoint of a
:class:`~movo.lightning.VisualOdometryTask` with its weights (float16) and hyperparameters only
(:func:`pack_checkpoint`), and ``NAME.prior.json``, the prior of the hybrid method calibrated for it on
synthetic validation data (``python -m movo.vo.calibrate``). Nothing is ever downloaded. Each model's
card (training data, size, seeds, its numbers on real frames) is in docs/transfer.md.

``movo odometry --method checkpoint|hybrid --checkpoint NAME`` and ``movo.odometry(..., checkpoint="NAME")``
take a shipped name wherever they take a checkpoint path; ``hybrid`` with a shipped name and no prior uses
the shipped prior.

Example:
    >>> from movo.models import model_names, resolve_checkpoint
    >>> names = model_names()  # the shipped models, sorted
    >>> all(resolve_checkpoint(name).is_file() for name in names)
    True
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = [
    "MODELS_DIR",
    "model_names",
    "pack_checkpoint",
    "resolve_checkpoint",
    "resolve_model",
    "shipped_name",
    "shipped_prior",
]

#: the entries of a Lightning checkpoint that loading a task for inference needs; the rest (optimiser and
#: scheduler states, loops, callbacks) only resumes training.
_INFERENCE_KEYS = (
    "state_dict",
    "hyper_parameters",
    "hparams_name",
    "pytorch-lightning_version",
    "epoch",
    "global_step",
)

#: the folder of the shipped models' files.
MODELS_DIR = Path(__file__).resolve().parent


def model_names() -> list[str]:
    """The names of the shipped models (a ``NAME.ckpt`` with its ``NAME.prior.json``), sorted."""
    return sorted(
        path.stem for path in MODELS_DIR.glob("*.ckpt") if path.with_suffix(".prior.json").is_file()
    )


def shipped_name(checkpoint: str | os.PathLike) -> str | None:
    """``checkpoint``'s shipped name: the name itself, or the path of a shipped file; else ``None``."""
    text = os.fspath(checkpoint)
    if text in model_names():
        return text
    path = Path(text)
    if path.is_file() and path.resolve().parent == MODELS_DIR and path.stem in model_names():
        return path.stem
    return None


def resolve_checkpoint(checkpoint: str | os.PathLike) -> Path:
    """The checkpoint file of ``checkpoint``: an existing path as it is, or a shipped model's name.

    Raises:
        FileNotFoundError: neither a file nor a shipped name; the message lists the shipped names.
    """
    path = Path(checkpoint)
    if path.is_file():
        return path
    name = os.fspath(checkpoint)
    if name in model_names():
        return MODELS_DIR / f"{name}.ckpt"
    shipped = ", ".join(model_names()) or "none"
    raise FileNotFoundError(
        f"checkpoint not found: {checkpoint} is neither a file nor a shipped model (shipped: {shipped}); "
        "movo never downloads checkpoints"
    )


def resolve_model(checkpoint: str | os.PathLike) -> tuple[Path, Path | None]:
    """The checkpoint file of ``checkpoint`` (:func:`resolve_checkpoint`) and the hybrid's default prior
    for it: a shipped model's own prior, ``None`` for any other file.

    Raises:
        FileNotFoundError: as :func:`resolve_checkpoint`.
    """
    name = shipped_name(checkpoint)
    return resolve_checkpoint(checkpoint), None if name is None else shipped_prior(name)


def pack_checkpoint(checkpoint: str | os.PathLike, out: str | os.PathLike, half: bool = True) -> Path:
    """Write the inference part of a training checkpoint: the weights (in float16 with ``half``, which
    halves the file; they load back into the float32 network) and the hyperparameters, without the
    optimiser's state (which is twice to three times the weights).

    Raises:
        FileNotFoundError: ``checkpoint`` does not exist.
        ValueError: it is not a Lightning checkpoint.

    Example:
        >>> import tempfile, torch
        >>> from lightning.pytorch import Trainer
        >>> from movo.lightning import VisualOdometryTask
        >>> from movo.vo import load_checkpoint
        >>> folder = Path(tempfile.mkdtemp())
        >>> task = VisualOdometryTask(network="gated", input="flow", input_size=(24, 32))
        >>> trainer = Trainer(logger=False, enable_checkpointing=False, enable_progress_bar=False)
        >>> trainer.strategy.connect(task); trainer.save_checkpoint(folder / "full.ckpt")
        >>> packed = load_checkpoint(pack_checkpoint(folder / "full.ckpt", folder / "packed.ckpt"))
        >>> weight = packed.network.head.rotation[0].weight
        >>> weight.dtype, bool(torch.allclose(weight, task.network.head.rotation[0].weight, atol=1e-3))
        (torch.float32, True)
    """
    import torch  # here: naming the shipped models needs no torch

    path = Path(checkpoint)
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint not found: {path}")
    document = torch.load(path, map_location="cpu", weights_only=False)
    if not isinstance(document, dict) or "state_dict" not in document or "hyper_parameters" not in document:
        raise ValueError(f"{path}: not a Lightning checkpoint with weights and hyperparameters")
    packed = {key: document[key] for key in _INFERENCE_KEYS if key in document}
    if half:
        packed["state_dict"] = {
            key: value.half() if value.is_floating_point() else value
            for key, value in document["state_dict"].items()
        }
    out = Path(out)
    torch.save(packed, out)
    return out


def shipped_prior(name: str) -> Path:
    """The prior calibration file of the shipped model ``name``.

    Raises:
        ValueError: ``name`` is not a shipped model.
    """
    if name not in model_names():
        raise ValueError(f"{name!r} is not a shipped model (shipped: {', '.join(model_names()) or 'none'})")
    return MODELS_DIR / f"{name}.prior.json"
