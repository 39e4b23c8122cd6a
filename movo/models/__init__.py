"""Trained pose networks that ship with movo, by name: weights and the hybrid's prior, inside the package.

A shipped model is a pair of files in this folder: ``NAME.ckpt``, a Lightning checkpoint of a
:class:`~movo.lightning.VisualOdometryTask` with its weights and hyperparameters only (no optimiser
state), and ``NAME.prior.json``, the prior of the hybrid method calibrated for it on synthetic validation
data (:mod:`movo.vo.calibrate`). Nothing is ever downloaded. Each model's card (training data, size, seeds,
its numbers on real frames) is in docs/models.md.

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

__all__ = ["MODELS_DIR", "model_names", "resolve_checkpoint", "shipped_name", "shipped_prior"]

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


def shipped_prior(name: str) -> Path:
    """The prior calibration file of the shipped model ``name``.

    Raises:
        ValueError: ``name`` is not a shipped model.
    """
    if name not in model_names():
        raise ValueError(f"{name!r} is not a shipped model (shipped: {', '.join(model_names()) or 'none'})")
    return MODELS_DIR / f"{name}.prior.json"
