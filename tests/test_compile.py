"""The fused kernels of the data pipeline: compiled and eager paths agree, and the fallback is safe."""

from __future__ import annotations

import warnings

import pytest
import torch

from movo import _compile
from movo._compile import compile_enabled, fused
from movo.data import SyntheticDataset


@pytest.fixture
def fresh_state(monkeypatch):
    monkeypatch.setitem(_compile._state, "failed", None)
    monkeypatch.setattr(_compile, "MIN_NUMEL", 0)  # compile whatever the size
    monkeypatch.delenv("MOVO_COMPILE", raising=False)


@pytest.fixture
def compile_calls(monkeypatch):
    """``torch.compile`` replaced by a stand-in that records its keyword arguments and compiles nothing."""
    calls = []

    def record(function, **kwargs):
        calls.append(kwargs)
        return function

    monkeypatch.setattr(torch, "compile", record)
    return calls


def test_small_calls_run_eagerly(fresh_state, compile_calls, monkeypatch):
    monkeypatch.setattr(_compile, "MIN_NUMEL", 100)

    @fused
    def kernel(a, b):
        return a + b

    kernel(torch.zeros(10, 9), torch.zeros(9))
    assert compile_calls == []
    kernel(torch.zeros(10, 10), torch.zeros(10))
    assert len(compile_calls) == 1


def test_fallback_warns_once_and_runs_eagerly(fresh_state, monkeypatch):
    def broken(function, **kwargs):
        def run(*args, **kw):
            raise RuntimeError("C++ compiler not found")

        return run

    monkeypatch.setattr(torch, "compile", broken)

    @fused
    def kernel(a):
        return a * 2

    with pytest.warns(RuntimeWarning, match="C\\+\\+ compiler not found"):
        out = kernel(torch.ones(3))
    assert torch.equal(out, torch.full((3,), 2.0))
    assert not compile_enabled()
    with warnings.catch_warnings():  # the second call neither warns nor tries again
        warnings.simplefilter("error")
        assert torch.equal(kernel(torch.ones(2)), torch.full((2,), 2.0))


def test_an_error_of_the_function_itself_surfaces_from_the_eager_call(fresh_state, monkeypatch):
    monkeypatch.setenv("MOVO_COMPILE", "0")

    @fused
    def kernel(a, b):
        return a + b

    with pytest.raises(RuntimeError, match="size of tensor"):
        kernel(torch.ones(3), torch.ones(4))


def test_environment_switch_skips_compilation(fresh_state, compile_calls, monkeypatch):
    @fused
    def kernel(a):
        return a + 1

    for value in ("0", "off", "False", "no"):
        monkeypatch.setenv("MOVO_COMPILE", value)
        assert not compile_enabled()
        kernel(torch.zeros(2))
    assert compile_calls == []
    monkeypatch.setenv("MOVO_COMPILE", "1")
    assert torch.equal(kernel(torch.zeros(2)), torch.ones(2))
    assert len(compile_calls) == 1 and compile_calls[0]["fullgraph"]


def _samples(scene: str, **kwargs) -> list[dict]:
    # a new dataset per call: rendered frames are cached per dataset
    ds = SyntheticDataset(scene, num_sequences=1, sequence_length=6, image_size=(48, 160), seed=3, **kwargs)
    return [ds.make_sample(ds.sequences[0], frame, frame + 1) for frame in (0, 3)]


@pytest.mark.parametrize(
    "scene, kwargs",
    [("outdoor", {}), ("indoor", {"moving_objects": 2, "depth_noise": 0.01, "brightness": 0.1})],
)
def test_compiled_samples_match_eager_samples(fresh_state, monkeypatch, scene, kwargs):
    monkeypatch.setenv("MOVO_COMPILE", "1")
    compiled = _samples(scene, **kwargs)
    if not compile_enabled():
        pytest.skip(f"torch.compile does not work here: {_compile._state['failed']}")
    monkeypatch.setenv("MOVO_COMPILE", "0")
    eager = _samples(scene, **kwargs)
    for a, b in zip(compiled, eager):
        found = b["depth"] > 0
        assert float(found.float().mean()) > 0.3
        # the same surfaces everywhere but on a rare pixel whose two nearest hits tie within rounding
        assert float(((a["depth"] > 0) != found).float().mean()) < 1e-3
        same = (a["depth"] - b["depth"]).abs() <= 1e-4 * b["depth"]
        assert float(same.float().mean()) > 0.999
        assert float((a["image"] - b["image"]).abs().amax(0)[same[0]].max()) < 1e-3
        assert float((a["flow"] - b["flow"]).abs().amax(0)[(a["valid"] & b["valid"])[0]].max()) < 1e-3
        assert float((a["valid"] != b["valid"]).float().mean()) < 2e-3
        torch.testing.assert_close(a["pose"], b["pose"], rtol=0, atol=0)


def test_more_shapes_than_the_recompile_limit_run_eagerly_without_disabling(fresh_state, monkeypatch):
    import torch._dynamo

    @fused
    def kernel(a, scale: float):
        return a * scale  # a new float compiles anew (a constant of the graph)

    # (torch's config module must be patched with its own context manager: monkeypatch's undo deletes)
    with torch._dynamo.config.patch(recompile_limit=1), warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        for scale in (2.0, 3.0, 4.0):
            assert torch.equal(kernel(torch.ones(4), scale), torch.full((4,), scale))
    if _compile._state["failed"] is not None:
        pytest.skip(f"torch.compile does not work here: {_compile._state['failed']}")
    assert compile_enabled()
