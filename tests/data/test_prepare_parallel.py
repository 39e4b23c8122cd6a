"""``movo prepare --workers / --shard / --merge / --dataset folder``: the same cache, byte for byte, whatever
the processes and shards; shards write disjoint files; merge finds what is missing."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
import torch

from movo.data.cache import CacheLayout, open_cache
from movo.data.prepare import _cache_files, main, merge, parse_shard, prepare

cv2 = pytest.importorskip("cv2")

KITTI_01 = "real/kitti_odom_01_000000-000050"
SYNTHETIC = {"scene": "outdoor", "num_sequences": 2, "sequence_length": 4, "image_size": [48, 64]}


def _files(folder) -> dict[str, bytes]:
    """Every file of a cache folder (relative path -> bytes)."""
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def _synthetic(out, **kwargs):
    return prepare("synthetic", SYNTHETIC, out, flow="dis", depth="files", progress=False, **kwargs)


def test_each_file_has_one_owner():
    pairs = [("a", 0, 1), ("a", 1, 2), ("a", 0, 2), ("b", 0, 1), ("a", 2, 3)]
    # depth of a frame goes with the first pair that contains it; every pair owns its flow.
    assert _cache_files(pairs, True, True) == [
        (True, (0, 1)),
        (True, (2,)),
        (True, ()),
        (True, (0, 1)),
        (True, (3,)),
    ]
    assert _cache_files(pairs, False, True)[2] == (False, ())
    assert _cache_files(pairs, True, False) == [(True, ())] * 5


def test_parse_shard():
    assert parse_shard("1/1") == (1, 1) and parse_shard("3/4") == (3, 4)
    for bad in ("0/4", "5/4", "4", "a/b", "1/2/3", "-1/2"):
        with pytest.raises(ValueError, match="--shard"):
            parse_shard(bad)


def test_workers_give_the_cache_of_one_process(tmp_path):
    one, two = tmp_path / "one", tmp_path / "two"
    assert _synthetic(one)["computed"] == 6
    assert _synthetic(two, workers=2) == {"pairs": 6, "computed": 6, "skipped": 0, "shard": "1/1"}
    files = _files(one)
    assert len(files) == 1 + 6 + 8  # metadata, a flow per pair, a depth per frame
    assert _files(two) == files
    # Resumable as with one process: nothing left to do, and a deleted file is computed again.
    assert _synthetic(two, workers=2)["computed"] == 0
    (two / "01" / "flow" / "000001_000002.npy").unlink()
    assert _synthetic(two, workers=2)["computed"] == 1 and _files(two) == files


def test_shards_fill_disjoint_parts_of_the_same_cache(tmp_path, capsys):
    full = _files(_synthetic(tmp_path / "full") and tmp_path / "full")
    parts = [tmp_path / f"shard{k}" for k in (1, 2, 3)]
    results = [_synthetic(part, shard=(k, 3)) for k, part in enumerate(parts, 1)]
    assert [r["pairs"] for r in results] == [2, 2, 2] and [r["shard"] for r in results] == [
        "1/3",
        "2/3",
        "3/3",
    ]
    contents = [_files(part) for part in parts]
    data = [{k: v for k, v in c.items() if k != "metadata.json"} for c in contents]
    assert all(c["metadata.json"] == full["metadata.json"] for c in contents)
    assert not (
        data[0].keys() & data[1].keys() or data[0].keys() & data[2].keys() or data[1].keys() & data[2].keys()
    )
    assert {**data[0], **data[1], **data[2], "metadata.json": full["metadata.json"]} == full

    # merge: one shard alone is incomplete (the message counts and names missing files): shard 1 of 3 has
    # pairs 0 and 3, the first pairs of the two sequences, each with its flow and two depths: 6 of 14.
    with pytest.raises(ValueError, match=r"incomplete: 8 of 14 files missing \(00/flow/000001_000002.npy, "):
        merge(parts[0])
    with pytest.raises(SystemExit):
        main(["--merge", "--out", str(parts[0])])
    assert "incomplete" in capsys.readouterr().err
    # ... and complete once the other shards' files are copied in.
    for part in parts[1:]:
        shutil.copytree(part, parts[0], dirs_exist_ok=True)
    assert main(["--merge", "--out", str(parts[0])]) == {"pairs": 6, "flow_files": 6, "depth_files": 8}
    assert _files(parts[0]) == full
    assert "is complete: 6 pairs" in capsys.readouterr().out


def test_a_shard_leaves_the_other_shards_files_in_progress(tmp_path):
    out = tmp_path / "cache"
    _synthetic(out, shard=(1, 2))
    # shard 2 owns pair 1 of outdoor_000 (frames 1 -> 2, and the depth of frame 2); shard 1 owns pair 0.
    others = out / "00" / "flow" / ".000001_000002.npy.abcd1234.tmp"
    mine = out / "00" / "flow" / ".000000_000001.npy.abcd1234.tmp"
    for path in (others, mine):
        path.write_bytes(b"partial")
    _synthetic(out, shard=(1, 2))
    assert others.read_bytes() == b"partial" and not mine.exists()
    _synthetic(out, shard=(2, 2))
    assert not others.exists()
    assert merge(out)["pairs"] == 6


def test_prepare_command_line_of_workers_shards_and_merge(tmp_path, capsys):
    common = ["--dataset", "synthetic", "--out", str(tmp_path / "c"), "--quiet", "--depth", "files"]
    for bad, message in (
        (["--workers", "0"], "--workers must be at least 1"),
        (["--shard", "3/2"], "K must be between 1 and N"),
    ):
        with pytest.raises(SystemExit):
            main([*common, *bad])
        assert message in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["--merge", "--dataset", "synthetic", "--out", str(tmp_path / "c")])
    assert "drop --dataset" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["--out", str(tmp_path / "c")])
    assert "--dataset is required" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["--merge", "--out", str(tmp_path / "nothing")])
    assert "no metadata.json" in capsys.readouterr().err
    result = main(
        [*common, "--scene", "indoor", "--sequence-length", "3", "--image-size", "16", "24", "--shard", "2/2"]
    )
    assert result == {"pairs": 1, "computed": 1, "skipped": 0, "shard": "2/2"}
    assert "(shard 2/2): 1 pairs" in capsys.readouterr().out


def _kitti_folder(data_root, tmp_path):
    """The KITTI 01 excerpt as a stereo frame folder (left/, right/, calib.txt with the baseline)."""
    from movo.data import KittiOdometry

    source = data_root / KITTI_01
    kitti = KittiOdometry(source, "01", camera=0, depth=None)
    folder = tmp_path / "drive"
    folder.mkdir()
    (folder / "left").symlink_to(source / "image_0")
    (folder / "right").symlink_to(source / "image_1")
    K = kitti.native_camera_matrix("01")
    (folder / "calib.txt").write_text(
        " ".join(repr(float(v)) for v in (K[0, 0], K[1, 1], K[0, 2], K[1, 2]))
        + f"\nbaseline {float(kitti.baseline('01'))!r}\n"
    )
    return folder


def test_folder_dataset_with_workers_on_real_stereo_frames(data_root, tmp_path):
    # Real frames at full resolution: SGBM depth and DIS flow, whose OpenCV code is multi-threaded in one
    # process and single-threaded in each worker; the files must still be the same bytes.
    folder = _kitti_folder(data_root, tmp_path)
    args = ["--dataset", "folder", "--root", str(folder), "--depth", "stereo", "--step", "10", "--quiet"]
    one = main([*args, "--out", str(tmp_path / "one")])
    two = main([*args, "--out", str(tmp_path / "two"), "--workers", "2"])
    assert one == two == {"pairs": 5, "computed": 5, "skipped": 0, "shard": "1/1"}
    files = _files(tmp_path / "one")
    assert _files(tmp_path / "two") == files and len(files) == 1 + 5 + 10
    # Read back through the recorded dataset: the cached depth and flow are those of FrameFolder.
    from movo.data import FrameFolder, OpenCVDISFlow

    cached = open_cache(tmp_path / "two")
    reference = FrameFolder(folder, depth="stereo", step=10)[3]
    sample = cached[3]
    assert sample["depth"].shape == (1, 376, 1241)
    torch.testing.assert_close(sample["depth"], reference["depth"], rtol=0, atol=0)
    flow = OpenCVDISFlow()(reference["image"], reference["image_next"])
    np.testing.assert_array_equal(np.load(CacheLayout(tmp_path / "two").flow("drive", 30, 31)), flow.numpy())


def test_folder_dataset_with_depth_files(tmp_path):
    from .test_folder import _write_synthetic

    _, _, _, depths = _write_synthetic(tmp_path / "walk", frames=4)
    out = tmp_path / "cache"
    args = ["--dataset", "folder", "--root", str(tmp_path / "walk"), "--depth", "files", "--out", str(out)]
    assert main([*args, "--quiet"])["computed"] == 3
    cached = open_cache(out)
    assert cached.metadata["dataset"] == "folder" and cached.metadata["depth"] == {"source": "files"}
    for index in range(3):
        sample = cached[index]
        np.testing.assert_array_equal(sample["depth"][0].numpy(), depths[index])  # the folder's depth/ files
        np.testing.assert_array_equal(sample["depth_next"][0].numpy(), depths[index + 1])
    assert merge(out) == {"pairs": 3, "flow_files": 3, "depth_files": 4}


def test_a_damaged_file_stops_the_workers_with_its_name(tmp_path, capsys):
    from .test_folder import _write_synthetic

    _write_synthetic(tmp_path / "walk", frames=5)
    (tmp_path / "walk" / "depth" / "000003.npy").write_bytes(b"not an array")
    out = tmp_path / "cache"
    args = ["--dataset", "folder", "--root", str(tmp_path / "walk"), "--depth", "files", "--out", str(out)]
    with pytest.raises(SystemExit):
        main([*args, "--quiet", "--workers", "2"])
    assert "000003.npy" in capsys.readouterr().err
    assert not list(out.rglob("*.tmp"))  # what was written is complete; the rest is simply missing
    with pytest.raises(ValueError, match="incomplete"):
        merge(out)
