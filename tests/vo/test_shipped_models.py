"""Shipped models by name: movo.models, build_method / movo.odometry(checkpoint="NAME"), ``movo odometry
--checkpoint NAME``, and each shipped model's pose on synthetic pairs."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import torch

import movo
import movo.models
from movo.data import SyntheticDataset
from movo.geometry import pose_to_vector
from movo.models import model_names, resolve_checkpoint, shipped_prior
from movo.vo import HybridMethod, NetworkMethod, PriorCalibration, build_method
from movo.vo.cli import main

from .test_cli import _run


@pytest.fixture
def models_dir(tmp_path, monkeypatch, tiny_checkpoint):
    """A models folder holding one model, ``tiny`` (the untrained test network), and its prior."""
    folder = tmp_path / "models"
    folder.mkdir()
    shutil.copy(tiny_checkpoint, folder / "tiny.ckpt")
    PriorCalibration(sigma=[0.02] * 6, weight=1e-6, source={"image_size": [48, 64]}).save(
        folder / "tiny.prior.json"
    )
    (folder / "lonely.ckpt").write_bytes(b"a checkpoint without its prior is not a shipped model")
    monkeypatch.setattr(movo.models, "MODELS_DIR", folder)
    return folder


def test_names_resolve_to_their_files(models_dir, tiny_checkpoint):
    assert model_names() == ["tiny"]
    assert resolve_checkpoint("tiny") == models_dir / "tiny.ckpt"
    assert resolve_checkpoint(tiny_checkpoint) == tiny_checkpoint  # a path stays a path
    assert shipped_prior("tiny") == models_dir / "tiny.prior.json"
    with pytest.raises(
        FileNotFoundError, match=r"nope is neither a file nor a shipped model \(shipped: tiny\)"
    ):
        resolve_checkpoint("nope")
    with pytest.raises(ValueError, match="'lonely' is not a shipped model"):
        shipped_prior("lonely")


def test_build_method_takes_a_name_and_the_hybrid_its_prior(models_dir):
    network = build_method("checkpoint", checkpoint="tiny")
    assert isinstance(network, NetworkMethod) and network.config()["checkpoint"] == str(
        models_dir / "tiny.ckpt"
    )
    hybrid = build_method("hybrid", checkpoint="tiny")  # no prior: the shipped one
    assert isinstance(hybrid, HybridMethod)
    assert hybrid.config()["prior_weight"] == pytest.approx(1e-6)
    ds = SyntheticDataset("indoor", sequence_length=3, image_size=(24, 80))
    trajectory = movo.odometry(ds, "checkpoint", checkpoint="tiny", flow=None)
    assert trajectory.poses.shape == (3, 4, 4)


def test_command_line_takes_a_name(models_dir, tum_seq, tmp_path, capsys):
    out = tmp_path / "hybrid"
    args = ["--dataset", "tum", "--root", tum_seq, "--checkpoint", "tiny", "--image-size", "48", "64"]
    assert _run(*args, "--method", "hybrid", "--out", out) == 0
    protocol = json.loads((out / "protocol.json").read_text())
    assert protocol["checkpoint"] == str(models_dir / "tiny.ckpt")
    assert protocol["prior"] == str(models_dir / "tiny.prior.json") and len(protocol["prior_sha256"]) == 64
    nope = ["--dataset", "tum", "--root", str(tum_seq), "--method", "checkpoint", "--checkpoint", "nope"]
    assert main([*nope, "--out", str(tmp_path / "nope")]) == 2
    assert (
        "--checkpoint: checkpoint not found: nope is neither a file nor a shipped model"
        in capsys.readouterr().err
    )


@pytest.mark.parametrize("name", model_names())
def test_each_shipped_model_tracks_synthetic_pairs(name):
    # the model's own kind of data (the scene its prior was calibrated on), seeds no table uses. Its card
    # (docs/transfer.md): the rotation is what it measures well (0.23 deg per pair on its synthetic test
    # split), the translation of small hand-held steps barely (13 mm per pair)
    method = build_method("checkpoint", checkpoint=name)
    scene = json.loads(shipped_prior(name).read_text())["source"]["scene"]
    errors, motions = [], []
    for seed in (97000, 97001):
        ds = SyntheticDataset(scene, sequence_length=25, image_size=tuple(method.image_size), seed=seed)
        trajectory = movo.odometry(ds, method, flow="dis")
        truth = ds.trajectory(ds.sequences[0])
        T_rel = np.linalg.inv(trajectory.poses[:-1]) @ trajectory.poses[1:]
        T_true = np.linalg.inv(truth[:-1]) @ truth[1:]
        errors.append(pose_to_vector(torch.from_numpy(np.linalg.inv(T_true) @ T_rel)))
        motions.append(pose_to_vector(torch.from_numpy(T_true)))
    error, motion = torch.cat(errors), torch.cat(motions)
    rotation = error[:, 3:].norm(dim=1).mean() / motion[:, 3:].norm(dim=1).mean()
    translation = error[:, :3].norm(dim=1).mean() / motion[:, :3].norm(dim=1).mean()
    # measured for handheld_gated_flow: 0.13 and 0.77 of standing still's error
    assert rotation < 0.35 and translation < 1.0
