"""Experiment tables: the shipped YAMLs are complete and build, bad entries are named, runs expand right."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
import yaml

from movo.experiments import build_task, load_table
from movo.experiments.spec import parse_override
from tests.helpers import PAPER_MODELS

TABLES = sorted((Path(__file__).resolve().parents[2] / "examples" / "experiments").glob("*.yaml"))
#: tables of synthetic data made for real cameras, not paper protocols
TRANSFER = sorted(
    (Path(__file__).resolve().parents[2] / "examples" / "experiments" / "transfer").glob("*.yaml")
)
PAPER_CONFIGURATIONS = {*PAPER_MODELS, ("least_squares", None)}


def test_convention_one_table_per_benchmark():
    assert [p.stem for p in TABLES] == ["indoor", "indoor_hard", "outdoor", "outdoor_hard"]


@pytest.mark.parametrize("path", TABLES, ids=lambda p: p.stem)
def test_convention_table_protocol(path):
    table = load_table(path)
    bench = table.benchmark
    indoor = table.name.startswith("indoor")
    # DISCOMAN protocol: every second frame, 90x160, Huber; KITTI protocol: 96x320, MAE.
    assert bench["image_size"] == ([90, 160] if indoor else [96, 320])
    assert (bench["stride"], bench["step"]) == ((2, 2) if indoor else (1, 1))
    assert table.protocol["loss"] == ("huber" if indoor else "mae")
    expected_metrics = (
        ["ate", "rpe_t", "rpe_r"] if indoor else ["t_rel", "r_rel", "t_rel_rmse", "r_rel_rmse", "ate"]
    )
    assert table.protocol["metrics"] == expected_metrics
    assert table.protocol["rotation_weight"] == 50.0
    # Inputs from a real estimator and noisy depth; the hard variant is harder on every axis.
    assert bench["flow"]["estimator"] == "dis"
    assert bench["depth_noise"] > 0 and bench["depth_holes"] > 0
    if table.name.endswith("_hard"):
        easy = load_table(path.with_name(path.name.replace("_hard", "")))
        assert bench["moving_objects"] > 0 and easy.benchmark["moving_objects"] == 0
        assert bench["depth_holes"] > easy.benchmark["depth_holes"]
        assert bench["depth_noise"] > easy.benchmark["depth_noise"]
    # Fixed, distinct sequence seeds per split.
    seeds = [bench["splits"][s]["seed"] for s in ("train", "val", "test")]
    assert len(set(seeds)) == 3
    assert {(c.network, c.input) for c in table.configurations} == PAPER_CONFIGURATIONS
    assert len(table.training["seeds"]) >= 3


@pytest.mark.parametrize("path", TABLES + TRANSFER, ids=lambda p: p.stem)
@pytest.mark.parametrize("profile", [None, "smoke"])
def test_every_configuration_builds(path, profile):
    table = load_table(path, profile=profile)
    runs = table.runs()
    trained = [c for c in table.configurations if c.trainable]
    seeds = len(table.training["seeds"])
    assert len(runs) == len(trained) * seeds + 1  # the least-squares solver runs once (deterministic)
    for run in runs[::seeds] if seeds > 1 else runs:
        task = build_task(run)
        assert task.is_trainable == run.configuration.trainable


@pytest.mark.parametrize("path", TABLES + TRANSFER, ids=lambda p: p.stem)
def test_every_configuration_runs_forward_at_smoke_size(path):
    table = load_table(path, profile="smoke")
    height, width = table.benchmark["image_size"]
    generator = torch.Generator().manual_seed(0)
    K = torch.tensor(
        [[[0.55 * width, 0.0, (width - 1) / 2], [0.0, 0.55 * width, (height - 1) / 2], [0, 0, 1]]]
    )
    batch = {
        "image": torch.rand(2, 3, height, width, generator=generator),
        "image_next": torch.rand(2, 3, height, width, generator=generator),
        "depth": 1 + torch.rand(2, 1, height, width, generator=generator),
        "depth_next": 1 + torch.rand(2, 1, height, width, generator=generator),
        "flow": torch.randn(2, 2, height, width, generator=generator),
        "valid": torch.ones(2, 1, height, width, dtype=torch.bool),
        "camera_matrix": K.expand(2, 3, 3).clone(),
    }
    for configuration in table.configurations:
        run = next(r for r in table.runs() if r.configuration is configuration)
        pose = build_task(run)(batch)
        assert pose.shape == (2, 6) and torch.isfinite(pose).all(), configuration.name


def test_transfer_tables_are_the_cameras_kinds():
    assert [p.stem for p in TRANSFER] == ["handheld"]
    table = load_table(TRANSFER[0], profile="ship")
    bench = table.benchmark
    assert bench["scene"] == "handheld" and (bench["stride"], bench["step"]) == (1, 1)  # every frame
    assert bench["image_size"][1] * 3 == bench["image_size"][0] * 4  # a Kinect's 4:3
    assert bench["flow"]["estimator"] == "dis" and bench["motion_blur"] > 0 and bench["white_balance"] > 0
    assert {c.name for c in table.configurations} == {"gated_flow", "gated_motion_maps", "least_squares"}


@pytest.mark.parametrize("path", TABLES, ids=lambda p: p.stem)
def test_profiles_scale_the_data_not_the_protocol(path):
    full = load_table(path)
    names = yaml.safe_load(path.read_text())["profiles"]
    assert "smoke" in names and "preliminary" in names
    for name in names:
        # A profile scales the data and the schedule; the protocol itself is not changed.
        table = load_table(path, profile=name)
        assert table.protocol == full.protocol, name
        assert table.benchmark["stride"] == full.benchmark["stride"], name
        assert table.benchmark["flow"] == full.benchmark["flow"], name
        assert table.configurations == full.configurations, name
        # 'medium' is the CPU-sized run at the protocol's input size (docs/RESULTS.md).
        if name == "medium":
            assert table.benchmark["image_size"] == full.benchmark["image_size"]
            assert len(table.training["seeds"]) >= 3


def test_smoke_profile_scales_down():
    table = load_table(TABLES[0], profile="smoke")
    full = load_table(TABLES[0])
    assert table.training["seeds"] == [0] and table.training["max_steps"] <= 2
    assert table.benchmark["image_size"][0] * table.benchmark["image_size"][1] < 90 * 160 / 10
    assert table.default_out().name == f"{full.name}_smoke"


def test_overrides_and_only():
    table = load_table(TABLES[0], overrides=["training.max_epochs=7", "training.seeds=[3, 4]"])
    assert table.training["max_epochs"] == 7
    ids = [r.run_id for r in table.runs(["gated_*"])]
    gated = [c.name for c in table.configurations if c.network == "gated"]
    assert len(gated) >= 4 and all(name.startswith("gated_") for name in gated)
    assert ids == [f"{name}/seed{s}" for name in gated for s in (3, 4)]
    assert [r.run_id for r in table.runs(["gated_flow/seed4", "least_squares"])] == [
        "gated_flow/seed4",
        "least_squares/seed3",
    ]
    with pytest.raises(ValueError, match="no run"):
        table.runs(["nope"])
    assert parse_override("a.b.c=[1, 2]") == {"a": {"b": {"c": [1, 2]}}}
    with pytest.raises(ValueError, match="KEY.PATH=VALUE"):
        parse_override("training.max_epochs")


def _write(tmp_path, text):
    path = tmp_path / "t.yaml"
    path.write_text(text)
    return path


BASE = """
name: t
benchmark:
  splits:
    train: {seed: 1, num_sequences: 1}
    val: {seed: 2, num_sequences: 1}
    test: {seed: 3, num_sequences: 1}
configurations:
  - {name: a, network: gated, input: flow}
"""


@pytest.mark.parametrize(
    ("change", "key"),
    [
        ("benchmark.scene=forest", "benchmark.scene"),
        ("benchmark.motion_blur=2", "benchmark.motion_blur"),
        ("benchmark.white_balance=-1", "benchmark.white_balance"),
        ("benchmark.image_size=[4, 4]", "benchmark.image_size"),
        ("benchmark.splits.val.seed=1", "benchmark.splits.val.seed"),
        ("benchmark.flow.estimator=magic", "benchmark.flow"),
        ("protocol.loss=l7", "protocol.loss"),
        ("protocol.metrics=[ate, speed]", "protocol.metrics"),
        ("training.seeds=[0, 0]", "training.seeds"),
        ("training.max_epochs=0", "training.max_epochs"),
        ("training.colour=red", "training"),
        ("configurations=[{name: a, network: resnet, input: flow}]", "configurations[0].network"),
        ("configurations=[{name: a, network: gated, input: pixels}]", "configurations[0].input"),
        (
            "configurations=[{name: a, network: gated, input: flow}, {name: a, network: plain, input: flow}]",
            "configurations[1].name",
        ),
    ],
)
def test_bad_entries_name_file_and_key(tmp_path, change, key):
    path = _write(tmp_path, BASE)
    load_table(path)  # the base is valid
    with pytest.raises(ValueError) as info:
        load_table(path, overrides=[change])
    assert str(path) in str(info.value) and key in str(info.value)


def test_missing_file_and_unknown_profile(tmp_path):
    with pytest.raises(FileNotFoundError, match="nothere.yaml"):
        load_table(tmp_path / "nothere.yaml")
    with pytest.raises(ValueError, match="no profile 'huge'"):
        load_table(_write(tmp_path, BASE), profile="huge")


def test_sensor_options_reach_the_scenes_only_where_set():
    from movo.experiments.data import _dataset_options

    plain = load_table(TABLES[0], profile="smoke").benchmark
    assert not {"white_balance", "motion_blur"} & set(_dataset_options(plain, "train"))  # caches as before
    handheld = load_table(TRANSFER[0], profile="smoke").benchmark
    options = _dataset_options(handheld, "test")
    assert (options["scene"], options["motion_blur"], options["white_balance"]) == ("handheld", 0.5, 0.02)
