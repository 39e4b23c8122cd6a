"""One ``lightning.pytorch.Trainer`` builder for movo's scripted runs: experiment runs and evaluations.

``movo fit`` / ``movo test`` build their Trainer from a config (:mod:`movo.lightning.cli`); the experiment
runner (:mod:`movo.experiments.runner`) and the real-frame evaluation (:mod:`movo.experiments.real`) build
theirs here, so that both run on the same settings.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Any

import lightning.pytorch as pl
from lightning.pytorch import Callback

__all__ = ["build_trainer"]


def build_trainer(
    root_dir: str | os.PathLike,
    callbacks: Sequence[Callback] = (),
    *,
    logger: Any = False,
    progress: bool = False,
    checkpointing: bool = False,
    max_epochs: int | None = None,
    max_steps: int | None = None,
    max_time: str | None = None,
    **trainer_kwargs: Any,
) -> pl.Trainer:
    """A Trainer on one device (the accelerator Lightning finds), quiet unless told otherwise.

    **Convention:** one device (``accelerator="auto"``, ``devices=1``), no model summary, no sanity-check
    validation (the runs validate every epoch anyway), a log line every step (small benchmarks have few
    steps per epoch); ``max_steps=None`` means no step limit (Lightning's ``-1``). Any other
    ``pl.Trainer`` argument is passed on and wins over these settings.

    Args:
        root_dir: ``default_root_dir`` (logs and checkpoints without an explicit folder).
        callbacks: the Trainer's callbacks.
        logger: a Lightning logger, or ``False`` for none.
        progress: show progress bars.
        checkpointing: Lightning's ``enable_checkpointing`` (needed with a ``ModelCheckpoint``).
        max_epochs: epoch limit (``None``: Lightning's default).
        max_steps: step limit (``None``: none).
        max_time: wall-time limit ``"DD:HH:MM:SS"`` or ``None``.
        **trainer_kwargs: more ``pl.Trainer`` arguments.

    Returns:
        The :class:`lightning.pytorch.Trainer`.

    Example:
        >>> import tempfile
        >>> trainer = build_trainer(tempfile.mkdtemp(), max_steps=None, accelerator="cpu")
        >>> trainer.max_steps, trainer.num_devices, trainer.logger is None
        (-1, 1, True)
    """
    options: dict[str, Any] = {
        "accelerator": "auto",
        "devices": 1,
        "default_root_dir": os.fspath(root_dir),
        "logger": logger,
        "callbacks": list(callbacks),
        "enable_progress_bar": progress,
        "enable_model_summary": False,
        "enable_checkpointing": checkpointing,
        "num_sanity_val_steps": 0,
        "log_every_n_steps": 1,
        "max_epochs": max_epochs,
        "max_steps": -1 if max_steps is None else max_steps,
        "max_time": max_time,
    }
    options.update(trainer_kwargs)
    return pl.Trainer(**options)
