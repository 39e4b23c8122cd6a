"""build_trainer: the one Trainer of the experiment runner and the real-frame evaluation."""

from __future__ import annotations

from lightning.pytorch.callbacks import Callback
from lightning.pytorch.loggers import CSVLogger

from movo.lightning import trainer as trainer_module
from movo.lightning.trainer import build_trainer
from movo.testing import assert_docstring_examples


def test_defaults_one_quiet_device_without_sanity_check(tmp_path):
    trainer = build_trainer(tmp_path, accelerator="cpu")
    assert trainer.num_devices == 1 and trainer.logger is None
    assert trainer.num_sanity_val_steps == 0 and trainer.log_every_n_steps == 1
    assert trainer.max_steps == -1 and trainer.progress_bar_callback is None
    assert trainer.checkpoint_callback is None and trainer.default_root_dir == str(tmp_path)


def test_settings_and_overrides_reach_the_trainer(tmp_path):
    marker = Callback()
    logger = CSVLogger(save_dir=tmp_path, name="logs")
    trainer = build_trainer(
        tmp_path,
        [marker],
        logger=logger,
        checkpointing=True,
        max_epochs=3,
        max_steps=7,
        accelerator="cpu",
        log_every_n_steps=5,  # any pl.Trainer argument wins over the builder's own
    )
    assert marker in trainer.callbacks and trainer.logger is logger
    assert trainer.max_epochs == 3 and trainer.max_steps == 7 and trainer.log_every_n_steps == 5
    assert trainer.checkpoint_callback is not None


def test_docstring_example():
    assert_docstring_examples(trainer_module, optionflags=0)
