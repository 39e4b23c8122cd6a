"""Helpers of the training tests: tiny YAML configs written under ``tmp_path``."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
import yaml

#: The tiny image size of the CLI tests: the paper's network reduces it 16x to 2 x 4 features.
TINY = (32, 64)


def tiny_config(
    root: Path,
    network: str = "gated",
    input: str = "motion_maps",
    model: dict[str, Any] | None = None,
    data: dict[str, Any] | None = None,
    trainer: dict[str, Any] | None = None,
    data_class: str = "movo.lightning.SyntheticDataModule",
    **top: Any,
) -> Path:
    """Write a config of a tiny synthetic run to ``root/config.yaml`` and return its path."""
    synthetic = {"train_sequences": 1, "val_sequences": 1, "test_sequences": 1, "sequence_length": 5}
    config = {
        "seed_everything": 0,
        "model": {
            "class_path": "movo.lightning.VisualOdometryTask",
            "init_args": {"network": network, "input": input, **(model or {})},
        },
        "data": {
            "class_path": data_class,
            "init_args": {
                "image_size": list(TINY),
                "batch_size": 2,
                **(synthetic if data_class.endswith("SyntheticDataModule") else {}),
                **(data or {}),
            },
        },
        "trainer": {
            "default_root_dir": str(root),
            "accelerator": "cpu",
            "devices": 1,
            "enable_progress_bar": False,
            "enable_model_summary": False,
            "logger": {
                "class_path": "lightning.pytorch.loggers.CSVLogger",
                "init_args": {"save_dir": str(root)},
            },
            **(trainer or {}),
        },
        **top,
    }
    path = root / "config.yaml"
    path.write_text(yaml.safe_dump(config, sort_keys=False))
    return path


@pytest.fixture
def make_config(tmp_path):
    """``make_config(name=None, **kw)`` writes a tiny config under ``tmp_path`` (or ``tmp_path/name``)."""

    def make(name: str | None = None, **kwargs: Any) -> Path:
        root = tmp_path if name is None else tmp_path / name
        root.mkdir(parents=True, exist_ok=True)
        return tiny_config(root, **kwargs)

    return make
