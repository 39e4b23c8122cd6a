"""File I/O: atomic writes, images, depth PNGs, .npy and Middlebury .flo."""

from __future__ import annotations

import os

import numpy as np
import pytest
import torch

from movo.data.io import (
    atomic_write,
    check_image_sizes,
    image_to_tensor,
    read_depth_png,
    read_flo,
    read_image,
    read_image_size,
    read_json,
    read_npy,
    read_times,
    write_flo,
    write_json,
    write_npy,
)

cv2 = pytest.importorskip("cv2")


def test_atomic_write_leaves_nothing_on_failure(tmp_path):
    target = tmp_path / "out.npy"

    def boom(handle):
        handle.write(b"partial")
        raise RuntimeError("killed")

    with pytest.raises(RuntimeError):
        atomic_write(target, boom)
    assert list(tmp_path.iterdir()) == []  # neither the target nor a temporary file


def test_atomic_write_replaces_whole_file(tmp_path):
    target = tmp_path / "sub" / "a.npy"
    write_npy(target, np.arange(5))
    write_npy(target, torch.ones(2, 3))
    np.testing.assert_array_equal(read_npy(target), np.ones((2, 3), np.float32))
    assert sorted(os.listdir(target.parent)) == ["a.npy"]


def test_read_npy_errors_name_the_file(tmp_path):
    with pytest.raises(FileNotFoundError, match="nope.npy"):
        read_npy(tmp_path / "nope.npy")
    bad = tmp_path / "bad.npy"
    bad.write_bytes(b"not numpy")
    with pytest.raises(OSError, match="bad.npy"):
        read_npy(bad)


def test_json_roundtrip_and_line_of_error(tmp_path):
    write_json(tmp_path / "m.json", {"b": 1, "a": [1, 2]})
    assert read_json(tmp_path / "m.json") == {"a": [1, 2], "b": 1}
    (tmp_path / "bad.json").write_text('{\n"a": 1,\n}')
    with pytest.raises(ValueError, match=r"bad.json:3"):
        read_json(tmp_path / "bad.json")


def test_read_image_gray_is_repeated_and_rgb_order_kept(tmp_path):
    gray = np.arange(12, dtype=np.uint8).reshape(3, 4) * 20
    cv2.imwrite(str(tmp_path / "g.png"), gray)
    image = read_image(tmp_path / "g.png")
    assert image.shape == (3, 4, 3)
    assert all((image[..., c] == gray).all() for c in range(3))
    rgb = np.zeros((2, 2, 3), np.uint8)
    rgb[..., 0] = 200  # red
    cv2.imwrite(str(tmp_path / "c.png"), rgb[..., ::-1])  # OpenCV writes BGR
    assert read_image(tmp_path / "c.png")[0, 0].tolist() == [200, 0, 0]
    tensor = image_to_tensor(read_image(tmp_path / "c.png"))
    assert tensor.shape == (3, 2, 2) and tensor.dtype == torch.float32
    assert float(tensor[0, 0, 0]) == pytest.approx(200 / 255)


def test_read_image_errors_name_the_file(tmp_path):
    with pytest.raises(FileNotFoundError, match="missing.png"):
        read_image(tmp_path / "missing.png")
    (tmp_path / "corrupt.png").write_bytes(b"\x89PNG garbage")
    with pytest.raises(OSError, match="corrupt.png"):
        read_image(tmp_path / "corrupt.png")


def test_depth_png_scale(tmp_path):
    raw = np.array([[0, 5000], [12345, 65535]], np.uint16)
    cv2.imwrite(str(tmp_path / "d.png"), raw)
    depth = read_depth_png(tmp_path / "d.png", scale=5000.0)
    assert depth.dtype == np.float32
    np.testing.assert_allclose(depth, [[0.0, 1.0], [2.469, 13.107]], rtol=1e-6)


def test_depth_png_must_be_16_bit_single_channel(tmp_path):
    # An 8-bit PNG decodes fine but holds at most 255 / 5000 = 0.051 m: refused, naming the file.
    cv2.imwrite(str(tmp_path / "preview.png"), np.full((4, 5), 200, np.uint8))
    with pytest.raises(OSError, match=r"preview\.png: .*16-bit single-channel.*uint8.*0\.051 m"):
        read_depth_png(tmp_path / "preview.png", scale=5000.0)
    cv2.imwrite(str(tmp_path / "colour.png"), np.full((4, 5, 3), 1000, np.uint16))
    with pytest.raises(OSError, match=r"colour\.png: .*16-bit single-channel.*3 channels"):
        read_depth_png(tmp_path / "colour.png", scale=5000.0)


def test_read_image_size_reads_only_the_header(tmp_path):
    noise = np.random.default_rng(0).integers(0, 255, (70, 110, 3), dtype=np.uint8)
    cv2.imwrite(str(tmp_path / "a.png"), noise)
    data = (tmp_path / "a.png").read_bytes()
    (tmp_path / "cut.png").write_bytes(data[: len(data) // 2])  # half of the pixel data is missing
    assert read_image_size(tmp_path / "a.png") == (70, 110)
    assert read_image_size(tmp_path / "cut.png") == (70, 110)
    cv2.imwrite(str(tmp_path / "a.jpg"), noise[:50])
    assert read_image_size(tmp_path / "a.jpg") == (50, 110)  # other formats: Pillow's lazy open
    with pytest.raises(OSError, match="cut.png"):
        read_image(tmp_path / "cut.png")  # a full decode does see the truncation
    (tmp_path / "text.png").write_text("not an image")
    with pytest.raises(OSError, match="text.png"):
        read_image_size(tmp_path / "text.png")
    with pytest.raises(FileNotFoundError, match="none.png"):
        read_image_size(tmp_path / "none.png")


def test_check_image_sizes_names_the_odd_frame(tmp_path):
    paths = [tmp_path / f"{i:06d}.png" for i in range(4)]
    for i, path in enumerate(paths):
        cv2.imwrite(str(path), np.zeros((6, 8) if i != 2 else (6, 10), np.uint8))
    assert check_image_sizes(paths[:2]) == (6, 8)
    with pytest.raises(ValueError, match=r"000002\.png: frame of 10x6 pixels, but .*000000\.png is 8x6"):
        check_image_sizes(paths)


def test_read_times_and_its_errors_name_file_and_line(tmp_path):
    path = tmp_path / "times.txt"
    path.write_text("0.000000e+00\n\n1.036224e-01\n2.072448e-01\n")
    np.testing.assert_array_equal(read_times(path), [0.0, 0.1036224, 0.2072448])
    for text, message in (
        ("0.0\nabc\n", r"times\.txt:2: not a number: 'abc'"),
        ("0.0\n0.1 0.2\n", r"times\.txt:2: expected one timestamp per line, got 2"),
        ("0.0\nnan\n", r"times\.txt:2: non-finite"),
        ("0.0\n0.2\n0.1\n", r"times\.txt:3: timestamp 0\.1 does not follow 0\.2"),
    ):
        path.write_text(text)
        with pytest.raises(ValueError, match=message):
            read_times(path)
    with pytest.raises(FileNotFoundError, match="nowhere.txt"):
        read_times(tmp_path / "nowhere.txt")


def test_flo_roundtrip_with_unknown(tmp_path):
    flow = np.random.default_rng(0).normal(size=(2, 3, 5)).astype(np.float32)
    flow[:, 1, 2] = np.nan
    write_flo(tmp_path / "f.flo", flow)
    # Header by hand: magic, width, height.
    data = (tmp_path / "f.flo").read_bytes()
    assert np.frombuffer(data[:4], "<f4")[0] == np.float32(202021.25)
    assert np.frombuffer(data[4:12], "<i4").tolist() == [5, 3]
    back, valid = read_flo(tmp_path / "f.flo")
    assert valid.sum() == 14 and not valid[1, 2]
    np.testing.assert_array_equal(back[:, valid], flow[:, valid])


def test_read_flo_middlebury(data_root):
    flow, valid = read_flo(data_root / "real/middlebury_flow/other-gt-flow/RubberWhale/flow10.flo")
    assert flow.shape == (2, 388, 584)
    assert 0.5 < valid.mean() < 1.0  # RubberWhale has occluded (unknown) pixels
    assert np.isnan(flow[:, ~valid]).all()
    assert np.abs(flow[:, valid]).max() < 10  # "displacements up to a few pixels"


def test_read_flo_rejects_bad_files(tmp_path):
    (tmp_path / "bad.flo").write_bytes(np.array([1.0, 2, 2], "<f4").tobytes())
    with pytest.raises(OSError, match="magic"):
        read_flo(tmp_path / "bad.flo")
    with pytest.raises(ValueError, match="shape"):
        write_flo(tmp_path / "x.flo", np.zeros((3, 2, 2)))


def test_exception_a_damaged_image_is_one_line_naming_the_file(tmp_path):
    import warnings

    from movo.data.io import read_image

    path = tmp_path / "frame.png"
    path.write_bytes(b"not a png at all")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no warning around the error
        with pytest.raises(OSError) as error:
            read_image(path)
    message = str(error.value)
    assert message.startswith(f"cannot read image {path}: damaged, or not an image") and "\n" not in message
