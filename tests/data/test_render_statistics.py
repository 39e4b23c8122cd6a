"""The rendered data held to reference statistics with tolerances: the renderer's check that runs everywhere.

:mod:`tests.data.test_render_hashes` pins every bit, but only on the torch version and CPU instruction set
the hashes were made with; elsewhere it skips. This test renders the same table of cases and compares
robust summaries of every sample with the figures in ``render_statistics.json``, with tolerances wide
enough for float rounding on another CPU (or a compiled kernel, a few units in the last place; a pixel on
an object's edge may fall on the other side) and narrow enough to catch a change of the renderer: per
channel the mean, the 10/50/90 % quantiles and the medians of a 3 x 3 grid of blocks (so that a flipped,
shifted or transposed image, a flow of the wrong sign or a rescaled depth differs), the valid fraction per
block, and the poses and camera matrices value by value.

The reference file was produced by the renderer of ``RENDER_VERSION`` 1 (commit 3c49275, torch 2.13.0,
AVX2) with ``python tests/data/test_render_statistics.py > tests/data/render_statistics.json``; a change
of the renderer that moves these figures must bump ``RENDER_VERSION`` and regenerate both this file and
the hashes.
"""

from __future__ import annotations

import json
import math
import os
import re
import sys
from pathlib import Path

import pytest
import torch

import movo.data
from movo.data import SyntheticDataset
from tests.data.test_render_hashes import CASES, COMPILED_CASE

REFERENCE = Path(__file__).with_name("render_statistics.json")
REFERENCE_RENDER_VERSION = 1
#: the compiled case's size, rendered eagerly here (statistics do not depend on the kernel's rounding)
ALL_CASES = {**CASES, "outdoor_large": COMPILED_CASE}

#: key -> (absolute, relative) tolerance of every figure of that key: images in [0, 1], depth in metres,
#: flow in pixels, valid as a fraction of a block's pixels, poses and intrinsics value by value
TOLERANCES: dict[str, tuple[float, float]] = {
    "image": (2e-3, 0.0),
    "image_next": (2e-3, 0.0),
    "depth": (1e-3, 1e-3),
    "depth_next": (1e-3, 1e-3),
    "flow": (1e-2, 1e-3),
    "valid": (0.03, 0.0),
    "T_rel": (1e-5, 0.0),
    "pose": (1e-5, 0.0),
    "camera_matrix": (1e-4, 1e-6),
}
#: the mean of a channel moves with the few pixels on an edge that flip: a looser relative tolerance
MEAN_RTOL = 1e-2


def _rounded(value):
    """``value`` with every float to 8 significant digits (far below every tolerance)."""
    if isinstance(value, dict):
        return {key: _rounded(item) for key, item in value.items()}
    if isinstance(value, list):
        return [_rounded(item) for item in value]
    return float(f"{value:.8g}")


def _grid_medians(channel: torch.Tensor, cells: int = 3) -> list[float]:
    """Medians of a ``cells`` x ``cells`` grid of blocks of a (H, W) channel, row by row."""
    rows = torch.linspace(0, channel.shape[0], cells + 1).round().long().tolist()
    cols = torch.linspace(0, channel.shape[1], cells + 1).round().long().tolist()
    return [
        channel[rows[i] : rows[i + 1], cols[j] : cols[j + 1]].median().item()
        for i in range(cells)
        for j in range(cells)
    ]


def summarize(sample: dict) -> dict[str, dict[str, list[float]]]:
    """Robust figures of one sample, key -> figure name -> values (see the module's docstring)."""
    figures: dict[str, dict[str, list[float]]] = {}
    for key in ("image", "image_next", "depth", "depth_next", "flow"):
        planes = sample[key].double()
        figures[key] = {
            "mean": planes.mean(dim=(1, 2)).tolist(),
            "quantiles": [
                value
                for plane in planes
                for value in torch.quantile(
                    plane.flatten(), torch.tensor([0.1, 0.5, 0.9], dtype=plane.dtype)
                ).tolist()
            ],
            "grid_medians": [value for plane in planes for value in _grid_medians(plane)],
        }
    valid = sample["valid"][0].double()
    rows = torch.linspace(0, valid.shape[0], 4).round().long().tolist()
    cols = torch.linspace(0, valid.shape[1], 4).round().long().tolist()
    figures["valid"] = {
        "fraction": [valid.mean().item()],
        "grid_fraction": [
            valid[rows[i] : rows[i + 1], cols[j] : cols[j + 1]].mean().item()
            for i in range(3)
            for j in range(3)
        ],
    }
    for key in ("T_rel", "pose", "camera_matrix"):
        figures[key] = {"values": sample[key].double().flatten().tolist()}
    return figures


def case_statistics(args: dict, pairs: list) -> list[dict]:
    """The figures of every pair of a case, in order."""
    dataset = SyntheticDataset(**args)
    statistics = []
    for pair in pairs:
        sequence, frame, frame_next = pair if len(pair) == 3 else ("00", *pair)
        statistics.append(summarize(dataset.make_sample(sequence, frame, frame_next)))
    return statistics


def mismatches(actual: list[dict], expected: list[dict]) -> list[str]:
    """Every figure of ``actual`` outside its tolerance around ``expected``: 'pair key figure[i]: a vs e'."""
    found = []
    for index, (pair_actual, pair_expected) in enumerate(zip(actual, expected, strict=True)):
        for key, named in pair_expected.items():
            absolute, relative = TOLERANCES[key]
            for figure, values in named.items():
                figure_relative = max(relative, MEAN_RTOL) if figure == "mean" else relative
                for i, (a, e) in enumerate(zip(pair_actual[key][figure], values, strict=True)):
                    if not math.isclose(a, e, abs_tol=absolute, rel_tol=figure_relative):
                        found.append(f"pair {index} {key} {figure}[{i}]: {a:.6g} vs {e:.6g}")
    return found


@pytest.fixture(scope="module")
def reference() -> dict:
    return json.loads(REFERENCE.read_text())


def test_reference_is_of_the_current_render_version(reference):
    assert reference["render_version"] == REFERENCE_RENDER_VERSION == movo.data.RENDER_VERSION
    assert set(reference["cases"]) == set(ALL_CASES)


@pytest.mark.parametrize("name", list(ALL_CASES))
def test_rendered_samples_match_the_reference_statistics(name, reference, monkeypatch):
    monkeypatch.setenv("MOVO_COMPILE", "0")
    found = mismatches(case_statistics(**ALL_CASES[name]), reference["cases"][name])
    assert not found, "\n".join(found[:20])


def test_the_comparison_catches_a_changed_renderer(reference):
    # what a wrong renderer would produce: the flow's sign, a mirrored image, a rescaled depth, a valid
    # mask that lost its holes, a transposed pose; each alone must be caught
    dataset = SyntheticDataset(**CASES["indoor_sensor"]["args"])
    sample = dataset.make_sample("00", 0, 1)
    expected = reference["cases"]["indoor_sensor"][:1]
    assert not mismatches([summarize(sample)], expected)
    changes = {
        "flow": lambda s: {**s, "flow": -s["flow"]},
        "image": lambda s: {**s, "image": s["image"].flip(-1)},
        "depth": lambda s: {**s, "depth": s["depth"] * 1.01},
        "valid": lambda s: {**s, "valid": torch.ones_like(s["valid"])},
        "T_rel": lambda s: {**s, "T_rel": s["T_rel"].transpose(0, 1).contiguous()},
    }
    for key, change in changes.items():
        found = mismatches([summarize(change(sample))], expected)
        assert any(f" {key} " in line for line in found), key


def test_eager_and_compiled_kernels_agree_within_the_tolerances(tmp_path):
    # the tolerances must hold across float rounding: the compiled kernels round differently from the
    # eager ones (a few units in the last place) and must still pass against the eager reference
    import subprocess

    env = {**os.environ, "MOVO_COMPILE": "1", "PYTHONPATH": str(Path(__file__).resolve().parents[2])}
    output = tmp_path / "statistics.json"
    subprocess.run(
        [sys.executable, str(Path(__file__).resolve()), "--compiled", str(output)], env=env, check=True
    )
    result = json.loads(output.read_text())
    if result["compile_failed"]:
        pytest.skip(f"torch.compile does not work here: {result['compile_failed']}")
    reference = json.loads(REFERENCE.read_text())["cases"]["outdoor_large"]
    found = mismatches(result["statistics"], reference)
    assert not found, "\n".join(found[:20])


if __name__ == "__main__":
    if sys.argv[1:2] == ["--compiled"]:
        from movo import _compile

        statistics = case_statistics(**COMPILED_CASE)
        failed = _compile._state["failed"]
        Path(sys.argv[2]).write_text(
            json.dumps({"statistics": statistics, "compile_failed": None if failed is None else repr(failed)})
        )
    else:  # print the reference of the current renderer (to regenerate render_statistics.json)
        os.environ["MOVO_COMPILE"] = "0"
        cases = {name: case_statistics(**case) for name, case in ALL_CASES.items()}
        text = json.dumps({"render_version": movo.data.RENDER_VERSION, "cases": _rounded(cases)}, indent=1)
        print(
            re.sub(r"\[[^\[\]{}]*\]", lambda match: " ".join(match.group().split()), text)
        )  # a list per line
