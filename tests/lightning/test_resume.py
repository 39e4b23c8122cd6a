"""Resuming from a checkpoint continues training exactly: same step count, same weights and optimiser.

``--ckpt_path last`` resumes the newest run's last.ckpt in its version folder, or fails naming what to pass.
"""

from __future__ import annotations

import os
import re

import pytest
import torch

from movo.lightning.cli import lightning_main

#: two epochs of 2 batches each (3 training pairs of one sequence, batch size 2), validation after each.
TRAINER = {"limit_val_batches": 1, "num_sanity_val_steps": 0}


def test_resume_continues_like_an_uninterrupted_run(make_config, tmp_path):
    straight = make_config("straight", trainer={**TRAINER, "max_epochs": 2})
    reference = lightning_main(["fit", "--config", str(straight)])

    interrupted = make_config("interrupted", trainer={**TRAINER, "max_epochs": 1})
    first = lightning_main(["fit", "--config", str(interrupted)])
    (checkpoint,) = (tmp_path / "interrupted").rglob("*.ckpt")
    assert first.trainer.global_step == reference.trainer.global_step // 2
    resumed = lightning_main(
        ["fit", "--config", str(interrupted), "--trainer.max_epochs=2", f"--ckpt_path={checkpoint}"]
    )

    assert resumed.trainer.global_step == reference.trainer.global_step
    assert resumed.trainer.current_epoch == reference.trainer.current_epoch == 2
    expected = reference.model.state_dict()
    for name, value in resumed.model.state_dict().items():
        assert torch.equal(value, expected[name]), name
    (opt_resumed,), (opt_reference,) = resumed.trainer.optimizers, reference.trainer.optimizers
    state_resumed = opt_resumed.state_dict()["state"]
    state_reference = opt_reference.state_dict()["state"]
    assert state_resumed.keys() == state_reference.keys()
    for key in state_reference:
        for name, value in state_reference[key].items():
            assert torch.equal(torch.as_tensor(state_resumed[key][name]), torch.as_tensor(value)), (key, name)
    # the resumed run really trained: its weights differ from the checkpoint it started from
    start = torch.load(checkpoint, map_location="cpu", weights_only=False)["state_dict"]
    assert any(not torch.equal(start[k], v) for k, v in resumed.model.state_dict().items())


SAVE_LAST = [{"class_path": "lightning.pytorch.callbacks.ModelCheckpoint", "init_args": {"save_last": True}}]


def test_ckpt_path_last_resumes_the_newest_run_in_its_version_folder(make_config, tmp_path, capsys):
    straight = make_config("straight", trainer={**TRAINER, "max_epochs": 2})
    reference = lightning_main(["fit", "--config", str(straight)])
    config = make_config("run", trainer={**TRAINER, "max_epochs": 1, "callbacks": SAVE_LAST})
    logs = tmp_path / "run" / "lightning_logs"
    lightning_main(["fit", "--config", str(config)])
    lightning_main(["fit", "--config", str(config)])
    assert sorted(p.name for p in logs.iterdir()) == ["version_0", "version_1"]
    last = logs / "version_1" / "checkpoints" / "last.ckpt"
    # the older run's last.ckpt written later (e.g. copied back): the newest version still decides
    older = logs / "version_0" / "checkpoints" / "last.ckpt"
    os.utime(older, (last.stat().st_mtime + 10,) * 2)
    earlier_metrics = (logs / "version_1" / "metrics.csv").read_text()

    resumed = lightning_main(["fit", "--config", str(config), "--trainer.max_epochs=2", "--ckpt_path=last"])

    assert resumed.trainer.ckpt_path == str(last)
    assert resumed.trainer.log_dir == str(logs / "version_1")
    assert sorted(p.name for p in logs.iterdir()) == ["version_0", "version_1"]  # no new version folder
    assert (logs / "version_1" / "metrics-1.csv").read_text() == earlier_metrics
    assert str(last) in capsys.readouterr().err
    assert resumed.trainer.global_step == reference.trainer.global_step
    expected = reference.model.state_dict()
    for name, value in resumed.model.state_dict().items():
        assert torch.equal(value, expected[name]), name


def test_ckpt_path_last_without_a_last_checkpoint_names_the_one_to_pass(make_config, tmp_path):
    config = make_config(trainer={**TRAINER, "max_epochs": 1})  # default ModelCheckpoint: no last.ckpt
    lightning_main(["fit", "--config", str(config)])
    (checkpoint,) = (tmp_path / "lightning_logs" / "version_0" / "checkpoints").glob("*.ckpt")
    with pytest.raises(
        FileNotFoundError, match=rf"no version_N/checkpoints/last.ckpt.*{re.escape(str(checkpoint))}"
    ):
        lightning_main(["fit", "--config", str(config), "--trainer.max_epochs=2", "--ckpt_path=last"])
    assert sorted(p.name for p in (tmp_path / "lightning_logs").iterdir()) == ["version_0"]  # nothing started


def test_ckpt_path_last_of_a_new_run_is_an_error(make_config, tmp_path):
    config = make_config(trainer={**TRAINER, "max_epochs": 1, "callbacks": SAVE_LAST})
    with pytest.raises(FileNotFoundError, match="no checkpoint there at all"):
        lightning_main(["fit", "--config", str(config), "--ckpt_path=last"])
