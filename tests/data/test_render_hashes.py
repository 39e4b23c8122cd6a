"""The rendered pixels are pinned: sha256 of the samples of a small table of synthetic datasets.

Experiment tables record :data:`movo.data.RENDER_VERSION` with their data, so that numbers measured on
differently rendered data are never mixed. These hashes hold the renderer to it: a change of the renderer
(or of the sensor model, the flow, the poses) that changes one bit of a sample fails here, and must bump
``RENDER_VERSION`` and regenerate the hashes (``python tests/data/test_render_hashes.py`` prints them).

The hashes are bit-exact, hence specific to the floating-point kernels they were made with: torch's
version and the CPU's vector instruction set (vectorized ``log2`` / ``exp2`` / ``rsqrt`` round
differently on another one). Elsewhere the test skips and says why; regenerate the hashes there with the
unchanged renderer to use it. The eager cases run with ``MOVO_COMPILE=0``; the compiled case runs in a
fresh process (the rounding of a ``torch.compile`` graph depends on the shapes a kernel met before: static
at first, dynamic once a shape has changed).
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

import movo.data
from movo.data import SyntheticDataset

KEYS = ("image", "image_next", "depth", "depth_next", "flow", "valid", "T_rel", "camera_matrix")

#: name -> SyntheticDataset arguments and the (frame, frame_next) pairs hashed (sequence "00" unless
#: named): small sizes (eager kernels), indoor and outdoor, moving objects, depth noise and holes,
#: brightness, a second sequence, a stride of 2
CASES: dict[str, dict] = {
    "indoor": {
        "args": {"scene": "indoor", "image_size": (24, 40), "sequence_length": 4},
        "pairs": [(0, 1), (2, 3)],
    },
    "outdoor": {
        "args": {"scene": "outdoor", "image_size": (24, 80), "sequence_length": 4},
        "pairs": [(0, 1), (2, 3)],
    },
    "indoor_sensor": {
        "args": {
            "scene": "indoor",
            "image_size": (30, 48),
            "sequence_length": 30,
            "seed": 5,
            "moving_objects": 2,
            "depth_noise": 0.02,
            "depth_holes": 0.1,
            "brightness": 0.2,
        },
        "pairs": [(0, 1), (20, 22)],
    },
    "outdoor_moving": {
        "args": {
            "scene": "outdoor",
            "image_size": (32, 96),
            "sequence_length": 12,
            "num_sequences": 2,
            "seed": 2,
            "moving_objects": 3,
            "stride": 2,
        },
        "pairs": [(0, 2), (9, 11), ("01", 4, 6)],
    },
}

#: the case that runs the fused kernels compiled (sizes above movo._compile.MIN_NUMEL)
COMPILED_CASE = {
    "args": {
        "scene": "outdoor",
        "image_size": (96, 320),
        "sequence_length": 3,
        "seed": 1,
        "moving_objects": 1,
    },
    "pairs": [(0, 1), (1, 2)],
}

# Produced by the renderer of RENDER_VERSION 1 (commit 45a4010), torch 2.13.0 on an AVX2 CPU. Any change
# of these hashes must bump movo.data.RENDER_VERSION (and the version asserted below).
HASHED_RENDER_VERSION = 1
HASHED_WITH = {"torch": "2.13.0+cpu", "cpu_capability": "AVX2"}
EXPECTED: dict[str, dict[str, str]] = {
    "indoor": {
        "image": "45ea168770096590de77e0032f8ccb3455bba229fa53ccc0f1502e0a48ba99e2",
        "image_next": "84afde40b89393939edb8af6f87e37c5e74ed0330468e8669faf130d1dd2f683",
        "depth": "2bee23abcbcf2071b29760f6df55090b1f124a6a8d919a0444f9d5b2d1fc91f4",
        "depth_next": "9d54af0c2a46b6d738fb4671850d347467e4825e1e2a420b08e07bf3ce5af58e",
        "flow": "70be28333c0ea94998db2d758b2ca13550fda7f6b5df14798d4bb6164d1649db",
        "valid": "50026e5b705249e4f3799809547692a18688d6ce318f14e4e170a9c65d0b8e3d",
        "T_rel": "c85c3f2d20d5e08d6d447428d47d587ba057990beffcb17a866bf80ec0888f6b",
        "camera_matrix": "f60388ab1d44b2cef4a22cede6fa727bfbcf3907e319539a812a31d3d92849b7",
    },
    "outdoor": {
        "image": "a1583751babfc1c7bc831623d1fbaac3f1ed7350f1242e4927b2800ef0b537f5",
        "image_next": "fbd9c389a6769911d01d9cd1a829875cf54435350bac55876af22ecbb4d3ac19",
        "depth": "633300d3010c19efef8779e6b524d8f7baf653eadde87d00f7bee151f025423a",
        "depth_next": "f2feb8cc13f28b9190a462c90bdd08c9326e904f8e73ea5b52cca0c900459879",
        "flow": "a79bfacebd2fcab9e43d99ab10de93aaa095cdbf012a85878b3045dc7b9cf992",
        "valid": "da4cc1a9e730b7d882c1275d164d871e87d3980e5f11da73fb344180357216d4",
        "T_rel": "d9dcf830a942fbda7f953f2147eb830d16daff464edbb57f895db43b214c82b4",
        "camera_matrix": "85785e08df83468d4dd568cab45640bd7089c3f887e84a3f71494cb3b00dbba3",
    },
    "indoor_sensor": {
        "image": "307ba4c000ced28c1027c9fb12378b3d2238d239849aa41a959fed2c3c5ac63e",
        "image_next": "87a39ca33cf460bd58674669c526f180b9faf20aaed7c3d29486a4a5ad26f64b",
        "depth": "e349b9fdfd3e5ebb3a438eaa5d32956dd1988f945389b0e3ea12304cb4c703a9",
        "depth_next": "44ae3ab6eee75008e5413eab2317f2621f5a327f0326b2101acb932514f470f5",
        "flow": "e151ece6a15cc77c70e6374bb6261763ca8ef3e2a22dc88abd15f6c8dfea8432",
        "valid": "17733457e59181b7fcce25da1ee0c5a238b0480922989567be536cdf1dee4fbe",
        "T_rel": "28533e442d1be53a2c1d14cb51a9dd06b5aa0c7ed9c187bae2970e8641c264e1",
        "camera_matrix": "c572ac726e45bd934497d55372f11ff4858fbd635b67a7f7da66e7b1e2ef7387",
    },
    "outdoor_moving": {
        "image": "8d9891f7622bb5ad2ef7c2569a05ece7695f666511c5b691ab678f569f1bfa19",
        "image_next": "3c74620c4a68bc2044a549af9f70a36b542e3bc08da02b9b999d66418f63aa3d",
        "depth": "29427eaa74b94f49936d1096155f758811550fc93847ebbd2eba26901486798a",
        "depth_next": "c2460f4900ffac6cb4ed9e92d7fc601640bcbfcbd7eb8ba90cafe5b4295fb69a",
        "flow": "e9b795e062861caec153230c251a5f509cfa16137b3e597d492c8e02049b3b50",
        "valid": "cd0934955e6d88c073f2aaf09f0b50637465a63abf2c7819da98d89cfeeedfbc",
        "T_rel": "2852ab718b47fc655a00b8a64799e88893c176ebd52d2b06dee48b9a5ef43eb8",
        "camera_matrix": "9ee4c56af8c827aac8384b63440c6c7980f199e0d2a1636cee51bcd27737f028",
    },
}
EXPECTED_COMPILED: dict[str, str] = {
    "image": "59459b5766617ed31f1343477f6defa24b5df85335e4e26b36955147e5188b05",
    "image_next": "3e22f0a88098cc25c98119d0549b41edcabe41560822249e74db23d657fe43d7",
    "depth": "16c2b6a5d9b23f38e3d78e432b372236c2c0af96c8067b78fabd109aab19d696",
    "depth_next": "addd5b07fec9d9c92fb60736a25ac0893ef0fe94b2c30bf378b07cc9684abe6a",
    "flow": "11b90af6008f3609a47b47b8b321e58b377d0c8daef09a6f2af8d79d34237b15",
    "valid": "b8e54c413219381a55cd2ec7bb9ab5a7f59ceecba4f41ed43c33b08df76202d0",
    "T_rel": "ebe41eb45669c80f16dc4a27ac2d3224da58ac2444557cf390923af2ef296a51",
    "camera_matrix": "5d8d4ebb468f0de7d4f4abec89f5ab73e74ea838758e4a566badb93d31f9a44c",
}


def sample_hashes(args: dict, pairs: list) -> dict[str, str]:
    """sha256 per key of the samples of ``pairs`` (the bytes of every pair's tensor, in order)."""
    dataset = SyntheticDataset(**args)
    digests = {key: hashlib.sha256() for key in KEYS}
    for pair in pairs:
        sequence, frame, frame_next = pair if len(pair) == 3 else ("00", *pair)
        sample = dataset.make_sample(sequence, frame, frame_next)
        for key in KEYS:
            digests[key].update(sample[key].contiguous().numpy().tobytes())
    return {key: digest.hexdigest() for key, digest in digests.items()}


def _environment_matches() -> str | None:
    here = {"torch": torch.__version__, "cpu_capability": torch.backends.cpu.get_cpu_capability()}
    if here != HASHED_WITH:
        return f"the hashes were made with {HASHED_WITH}, this is {here}: bit-exact hashes do not carry over"
    return None


def test_render_version_is_the_hashed_one():
    # a change of pixels regenerates the hashes below and must bump RENDER_VERSION with them
    assert movo.data.RENDER_VERSION == HASHED_RENDER_VERSION


@pytest.mark.parametrize("name", list(CASES))
def test_rendered_samples_are_bit_identical(name, monkeypatch):
    reason = _environment_matches()
    if reason:
        pytest.skip(reason)
    monkeypatch.setenv("MOVO_COMPILE", "0")
    assert sample_hashes(**CASES[name]) == EXPECTED[name]


def test_compiled_rendered_samples_are_bit_identical(tmp_path):
    reason = _environment_matches()
    if reason:
        pytest.skip(reason)
    result = _run_compiled_case(tmp_path / "hashes.json")
    if result.get("compile_failed"):
        pytest.skip(f"torch.compile does not work here: {result['compile_failed']}")
    assert result["hashes"] == EXPECTED_COMPILED


def _run_compiled_case(output: Path) -> dict:
    """The compiled case in a fresh process (see the module's docstring), with MOVO_COMPILE=1."""
    env = {**os.environ, "MOVO_COMPILE": "1", "PYTHONPATH": str(Path(__file__).resolve().parents[2])}
    subprocess.run(
        [sys.executable, str(Path(__file__).resolve()), "--compiled", str(output)], env=env, check=True
    )
    return json.loads(output.read_text())


def _compiled_main(output: str) -> None:
    from movo import _compile

    hashes = sample_hashes(**COMPILED_CASE)
    failed = _compile._state["failed"]
    Path(output).write_text(
        json.dumps({"hashes": hashes, "compile_failed": None if failed is None else repr(failed)})
    )


if __name__ == "__main__":
    if sys.argv[1:2] == ["--compiled"]:
        _compiled_main(sys.argv[2])
    else:  # print the hashes of the current renderer (to regenerate EXPECTED after a version bump)
        os.environ["MOVO_COMPILE"] = "0"
        print(json.dumps({name: sample_hashes(**case) for name, case in CASES.items()}, indent=4))
        import tempfile

        with tempfile.TemporaryDirectory() as folder:
            print(json.dumps(_run_compiled_case(Path(folder) / "hashes.json"), indent=4))
