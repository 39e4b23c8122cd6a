"""``movo prepare`` and the cached dataset: files, metadata, resume, settings check, read-back."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from movo.cli import main as movo_main
from movo.data import KittiOdometry, OpenCVDISFlow
from movo.data.cache import CachedDataset, CacheLayout, open_cache
from movo.data.io import read_json
from movo.data.prepare import main, prepare

cv2 = pytest.importorskip("cv2")


def _write_kitti(root, frames=4, h=32, w=48):
    seq = root / "sequences" / "00"
    (seq / "image_2").mkdir(parents=True)
    (seq / "depth_2").mkdir()
    rng = np.random.default_rng(1)
    base = cv2.GaussianBlur(rng.integers(0, 255, (h, w + 8, 3), dtype=np.uint8), (5, 5), 1.0)
    for i in range(frames):
        cv2.imwrite(str(seq / "image_2" / f"{i:06d}.png"), np.ascontiguousarray(base[:, i : i + w]))
        np.save(seq / "depth_2" / f"{i:06d}.npy", np.full((h, w), 4.0 + i, np.float32))
    P = "40 0 23.5 0 0 40 15.5 0 0 0 1 0"
    (seq / "calib.txt").write_text("".join(f"P{i}: {P}\n" for i in range(4)))
    (root / "poses").mkdir()
    poses = np.tile(np.eye(4)[:3].ravel(), (frames, 1))
    poses[:, 11] = np.arange(frames)
    np.savetxt(root / "poses" / "00.txt", poses)
    return root


def _args(root, out, *extra):
    return ["--dataset", "kitti", "--root", str(root), "--out", str(out), "--quiet", *extra]


def test_prepare_writes_flow_depth_and_metadata(tmp_path):
    root = _write_kitti(tmp_path / "kitti")
    out = tmp_path / "cache"
    result = main(_args(root, out, "--flow", "dis", "--flow-param", "preset=fast", "--depth", "files"))
    assert result == {"pairs": 3, "computed": 3, "skipped": 0, "shard": "1/1"}
    layout = CacheLayout(out)
    assert all(layout.flow("00", i, i + 1).is_file() for i in range(3))
    assert all(layout.depth("00", i).is_file() for i in range(4))
    assert not list(out.rglob("*.tmp"))
    meta = read_json(out / "metadata.json")
    assert meta["flow"] == {"name": "dis", "preset": "fast"} and meta["depth"] == {"source": "files"}
    assert meta["dataset"] == "kitti" and meta["dataset_options"]["root"] == str(root.resolve())
    # Read back: flow is what the estimator gives on the same images, depth is the sensor depth.
    cached = open_cache(out)
    assert isinstance(cached, CachedDataset) and len(cached) == 3 and cached.sequences == ["00"]
    sample = cached[1]
    reference = KittiOdometry(root, camera=2, depth="files")[1]
    torch.testing.assert_close(
        sample["flow"], OpenCVDISFlow("fast")(reference["image"], reference["image_next"])
    )
    torch.testing.assert_close(sample["depth"], reference["depth"])
    assert sample["valid"].all()
    np.testing.assert_allclose(cached.trajectory("00")[:, 2, 3], [0, 1, 2, 3])


def test_prepare_resumes_and_skips_finished_pairs(tmp_path):
    root = _write_kitti(tmp_path / "kitti")
    out = tmp_path / "cache"
    assert main(_args(root, out, "--depth", "files", "--limit", "2"))["computed"] == 2
    kept = CacheLayout(out).flow("00", 0, 1)
    stamp = kept.stat().st_mtime_ns
    assert main(_args(root, out, "--depth", "files")) == {
        "pairs": 3,
        "computed": 1,
        "skipped": 2,
        "shard": "1/1",
    }
    assert kept.stat().st_mtime_ns == stamp
    CacheLayout(out).flow("00", 1, 2).unlink()
    assert main(_args(root, out, "--depth", "files"))["computed"] == 1


def test_prepare_refuses_a_cache_made_with_other_settings(tmp_path, capsys):
    root = _write_kitti(tmp_path / "kitti")
    out = tmp_path / "cache"
    main(_args(root, out, "--depth", "files", "--limit", "1"))
    with pytest.raises(SystemExit):
        main(_args(root, out, "--depth", "files", "--flow", "farneback"))
    err = capsys.readouterr().err
    assert "other settings" in err and "flow" in err and "farneback" in err
    with pytest.raises(SystemExit):
        main(_args(root, out, "--depth", "files", "--image-size", "16", "24"))
    assert "dataset_options" in capsys.readouterr().err


def test_prepare_killed_run_leaves_only_complete_files(tmp_path, monkeypatch):
    root = _write_kitti(tmp_path / "kitti")
    out = tmp_path / "cache"
    calls = {"n": 0}
    original = OpenCVDISFlow.__call__

    def dying(self, image, image_next):
        calls["n"] += image.ndim == 3  # a single pair calls itself again batched
        if calls["n"] == 2:
            raise KeyboardInterrupt
        return original(self, image, image_next)

    monkeypatch.setattr(OpenCVDISFlow, "__call__", dying)
    with pytest.raises(KeyboardInterrupt):
        prepare("kitti", {"root": str(root)}, out, flow="dis", depth=None, progress=False)
    monkeypatch.setattr(OpenCVDISFlow, "__call__", original)
    assert sorted(p.name for p in (out / "00" / "flow").iterdir()) == ["000000_000001.npy"]
    assert prepare("kitti", {"root": str(root)}, out, flow="dis", depth=None, progress=False)["computed"] == 2


def test_cached_dataset_names_missing_pairs(tmp_path):
    root = _write_kitti(tmp_path / "kitti")
    out = tmp_path / "cache"
    main(_args(root, out, "--depth", "files", "--limit", "1"))
    cached = open_cache(out)
    with pytest.raises(FileNotFoundError, match="not in the cache"):
        cached[2]


def test_prepare_command_line_errors(tmp_path, capsys):
    with pytest.raises(SystemExit):
        main(["--dataset", "discoman", "--root", str(tmp_path), "--out", str(tmp_path / "c")])
    assert "--camera-matrix" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["--dataset", "kitti", "--root", str(tmp_path / "nowhere"), "--out", str(tmp_path / "c")])
    assert "nowhere" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["--dataset", "kitti", "--root", str(tmp_path), "--out", str(tmp_path / "c"), "--flow", "raft"])
    with pytest.raises(SystemExit):
        main(_args(_write_kitti(tmp_path / "k"), tmp_path / "c", "--flow", "none", "--depth", "none"))
    assert "nothing to prepare" in capsys.readouterr().err


def test_movo_prepare_through_the_cli_dispatcher(tmp_path):
    root = _write_kitti(tmp_path / "kitti", frames=2)
    result = movo_main(["prepare", *_args(root, tmp_path / "cache", "--depth", "none", "--flow", "ilk")])
    assert result == {"pairs": 1, "computed": 1, "skipped": 0, "shard": "1/1"}


def test_prepare_real_kitti_stereo(data_root, tmp_path):
    out = tmp_path / "cache"
    root = data_root / "real/kitti_odom_01_000000-000050"
    main(
        [
            "--dataset",
            "kitti",
            "--root",
            str(root),
            "--sequences",
            "01",
            "--camera",
            "0",
            "--out",
            str(out),
            "--image-size",
            "94",
            "310",
            "--limit",
            "2",
            "--quiet",
        ]
    )
    meta = read_json(out / "metadata.json")
    assert meta["depth"]["source"] == "stereo" and meta["depth"]["num_disparities"] == 32
    sample = open_cache(out)[1]
    assert sample["depth"].shape == (1, 94, 310) and 0.3 < float((sample["depth"] > 0).float().mean()) < 1.0
    assert float(sample["flow"][0][sample["valid"][0]].abs().median()) > 0.5  # driving: the scene flows


def test_prepare_synthetic_replaces_the_exact_flow(tmp_path):
    from movo.data.synthetic.dataset import SyntheticDataset

    out = tmp_path / "cache"
    args = ["--dataset", "synthetic", "--scene", "outdoor", "--num-sequences", "1", "--sequence-length", "2"]
    main([*args, "--image-size", "24", "80", "--seed", "3", "--out", str(out), "--quiet"])
    cached = open_cache(out)[0]
    exact = SyntheticDataset("outdoor", num_sequences=1, sequence_length=2, image_size=(24, 80), seed=3)[0]
    torch.testing.assert_close(
        cached["flow"][:, cached["valid"][0]],
        OpenCVDISFlow()(exact["image"], exact["image_next"])[:, cached["valid"][0]],
    )
    assert not (cached["valid"] & ~exact["valid"]).any()  # the occlusion mask is kept


def _prepare_tum(copy, out, *extra):
    return main(
        [
            "--dataset",
            "tum",
            "--root",
            str(copy),
            "--camera",
            "freiburg1",
            "--out",
            str(out),
            "--quiet",
            *extra,
        ]
    )


@pytest.mark.filterwarnings("ignore:.*left out:UserWarning")
def test_prepare_refuses_8_bit_depth_images(tum_desk_copy, tmp_path, capsys):
    # An 8-bit PNG in the depth folder would be cached as depths of at most 255 / 5000 = 0.051 m.
    first = sorted((tum_desk_copy / "depth").iterdir())[0]
    first.unlink()
    cv2.imwrite(str(first), np.full((480, 640), 255, np.uint8))
    out = tmp_path / "cache"
    with pytest.raises(SystemExit) as info:
        _prepare_tum(tum_desk_copy, out, "--flow", "none", "--depth", "files")
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert f"movo prepare: error: {first}: a depth image must be 16-bit single-channel" in err
    assert not list(out.rglob("*.npy"))  # nothing cached


@pytest.mark.filterwarnings("ignore:.*left out:UserWarning")
@pytest.mark.parametrize("damage", ["truncated depth", "3-channel depth", "truncated rgb"])
def test_prepare_names_a_damaged_file_without_a_traceback(tum_desk_copy, tmp_path, capsys, damage):
    folder = "rgb" if damage.endswith("rgb") else "depth"
    victim = sorted((tum_desk_copy / folder).iterdir())[1]
    data = victim.read_bytes()
    victim.unlink()
    if damage.startswith("truncated"):
        victim.write_bytes(data[: len(data) // 2])
    else:
        cv2.imwrite(str(victim), np.full((480, 640, 3), 5000, np.uint16))
    with pytest.raises(SystemExit) as info:
        _prepare_tum(tum_desk_copy, tmp_path / "cache", "--flow", "ilk", "--depth", "files")
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith("movo prepare: error: ") and str(victim) in err
    assert "Traceback" not in err


def test_prepare_removes_the_temporary_files_of_a_killed_run(tmp_path, capsys):
    root = _write_kitti(tmp_path / "kitti")
    out = tmp_path / "cache"
    main(_args(root, out, "--depth", "files", "--limit", "1"))
    # What a run killed by SIGKILL leaves: atomic_write's hidden names, with 8 random characters.
    stale = [
        out / ".metadata.json.k2j3h4g5.tmp",
        out / "00" / "flow" / ".000001_000002.npy.ab_d12z9.tmp",
        out / "00" / "depth" / ".000002.npy.0a1b2c3d.tmp",
    ]
    kept = [out / ".notes.tmp", out / "00" / "flow" / "mine.tmp", out / "00" / ".000001.npy.abcdefgh.tmp"]
    for path in stale + kept:
        path.write_bytes(b"partial")
    capsys.readouterr()
    assert main(_args(root, out, "--depth", "files")) == {
        "pairs": 3,
        "computed": 2,
        "skipped": 1,
        "shard": "1/1",
    }
    assert not any(path.exists() for path in stale)
    assert all(path.read_bytes() == b"partial" for path in kept)  # not movo's, or not where it writes
    assert "removed 3 unfinished temporary file(s)" in capsys.readouterr().err
    assert CacheLayout(out).remove_temporary_files() == []


def test_prepare_choices_are_the_estimators_and_datasets():
    # ``movo prepare --help`` lists the estimators and datasets without importing their modules (torch).
    from movo.data import factory, prepare
    from movo.data.flow_estimators import FLOW_ESTIMATORS

    assert sorted(prepare.FLOW_NAMES) == sorted(FLOW_ESTIMATORS)
    assert prepare.DATASETS == factory.DATASETS


def test_sequence_source_refuses_unknown_names_and_depths():
    from movo.data.factory import sequence_source

    with pytest.raises(ValueError, match="unknown dataset 'nyu'"):
        sequence_source("nyu", {})
    with pytest.raises(ValueError, match="the tum dataset has no stereo pair"):
        sequence_source("tum", {"root": "."}, depth="stereo")
    with pytest.raises(ValueError, match="depth must be one of"):
        sequence_source("kitti", {"root": "."}, depth="sensor")  # one vocabulary: KITTI's files are "files"
