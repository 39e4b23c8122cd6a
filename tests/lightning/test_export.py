"""``movo export``: the ONNX graph (onnxruntime) and TorchScript match the PyTorch task to 1e-4."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from movo.lightning import VisualOdometryTask
from movo.lightning.cli import lightning_main
from movo.lightning.export import example_inputs, export_task
from movo.lightning.export_cli import main

TINY = (32, 64)


def _onnx_pose(path, feed: dict[str, torch.Tensor]) -> np.ndarray:
    import onnxruntime

    session = onnxruntime.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    names = [i.name for i in session.get_inputs()]
    return session.run(["pose"], {name: feed[name].numpy() for name in names})[0]


def test_export_of_a_trained_checkpoint_matches_pytorch(make_config, tmp_path):
    pytest.importorskip("onnxruntime")
    config = make_config(trainer={"max_steps": 1, "limit_val_batches": 0})
    lightning_main(["fit", "--config", str(config)])
    (checkpoint,) = tmp_path.rglob("*.ckpt")
    out = tmp_path / "export"
    report = main([str(checkpoint), "-o", str(out)])
    assert set(report["files"]) == {"onnx", "torchscript"}
    meta = json.loads((out / "model.json").read_text())
    assert meta["inputs"] == {"flow": [-1, 2, *TINY], "depth": [-1, 1, *TINY], "camera_matrix": [-1, 3, 3]}

    # Independently of the exporter's own check: a real batch of the validation data, through the task
    # as training runs it (dict batch, representation, network), against onnxruntime and TorchScript.
    task = VisualOdometryTask.load_from_checkpoint(
        str(checkpoint), map_location="cpu", weights_only=False
    ).eval()
    cli = lightning_main(["validate", "--config", str(config)])
    batch = next(iter(cli.datamodule.val_dataloader()))
    with torch.no_grad():
        expected = task(batch).numpy()
    feed = {k: batch[k] for k in ("flow", "depth", "camera_matrix")}
    np.testing.assert_allclose(_onnx_pose(out / "model.onnx", feed), expected, atol=1e-4, rtol=0)
    scripted = torch.jit.load(str(out / "model.torchscript.pt"))
    with torch.no_grad():
        actual = scripted(feed["flow"], feed["depth"], feed["camera_matrix"]).numpy()
    np.testing.assert_allclose(actual, expected, atol=1e-4, rtol=0)


@pytest.mark.parametrize(
    ("network", "input"), [("gated", "motion_maps_4"), ("3dflow", "flow_depth_flow"), ("rtn", "rgbd")]
)
def test_export_other_inputs(tmp_path, network, input):
    pytest.importorskip("onnxruntime")
    torch.manual_seed(0)
    task = VisualOdometryTask(network=network, input=input, input_size=TINY).eval()
    report = export_task(task, tmp_path, formats=["onnx"])
    names = list(report["inputs"])
    inputs = dict(zip(names, example_inputs(names, TINY, batch_size=3, seed=5), strict=True))
    with torch.no_grad():
        expected = task(inputs).numpy()
    np.testing.assert_allclose(_onnx_pose(tmp_path / "model.onnx", inputs), expected, atol=1e-4, rtol=0)


def test_convention_export_refuses_what_it_cannot_export(tmp_path):
    task = VisualOdometryTask(network="least_squares", input="flow", input_size=TINY)
    with pytest.raises(ValueError, match="least_squares"):
        export_task(task, tmp_path)
    task = VisualOdometryTask(network="gated", input="flow", input_size=TINY)
    with pytest.raises(ValueError, match="--format"):
        export_task(task, tmp_path, formats=["tflite"])
    with pytest.raises(FileNotFoundError, match="checkpoint"):
        main([str(tmp_path / "missing.ckpt")])
