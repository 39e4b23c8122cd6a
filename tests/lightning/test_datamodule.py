"""RealDataModule: one reader (``open_reader``) builds every split, with the module's options and frames."""

from __future__ import annotations

import pytest
import torch

from movo.lightning import RealDataModule, SyntheticDataModule
from movo.lightning.datamodule_base import DataConfigError


class _Reader(torch.utils.data.Dataset):
    """A stand-in reader that records its arguments; sequences of 10 frames."""

    def __init__(self, root, sequences, stride=1, step=1, **kwargs) -> None:
        self.root, self.sequences, self.stride, self.step, self.kwargs = root, sequences, stride, step, kwargs
        self.pairs = [(s, t, t + stride) for s in sequences for t in range(0, 10 - stride, step)]

    def num_frames(self, sequence) -> int:
        return 10

    def __len__(self) -> int:
        return len(self.pairs)

    def __getitem__(self, index: int) -> dict:
        sequence, t, _ = self.pairs[index]
        return {"sequence": sequence, "frame": t}


class _LayoutDataModule(RealDataModule):
    dataset_name = "test"

    def __init__(self, root=None, *, colour: bool = True, **kwargs) -> None:
        super().__init__(root=root, **kwargs)
        self._set_reader_options(colour=colour)

    def open_reader(self, options):
        return _Reader(**options, depth=self.depth)


def test_every_split_is_the_reader_with_the_module_options(tmp_path):
    dm = _LayoutDataModule(
        root=tmp_path,
        train_sequences=[0, "b"],
        test_sequences=["c"],
        image_size=(8, 16),
        stride=2,
        train_step=1,
        frames={"test": [2, 6]},
        dataset_kwargs={"extra": 1},
        colour=False,
    )
    dm.setup(None)
    train = dm.dataset("train")
    assert isinstance(train, _Reader) and train.root == tmp_path
    assert train.sequences == ["00", "b"]  # integers are KITTI's two-digit names
    assert (train.stride, train.step) == (2, 1)
    assert train.kwargs == {"extra": 1, "colour": False, "image_size": (8, 16), "depth": "auto"}
    # evaluation splits step by the stride; the frames range keeps pairs with 2 <= t and t + 2 <= 6
    test = dm.dataset("test")
    assert test.step == 2 and [(t, t_next) for _, t, t_next in test.pairs] == [(2, 4), (4, 6)]
    assert [test[i]["frame"] for i in range(len(test))] == [2, 4]
    assert dm.dataset("predict").sequences == ["c"]  # predict defaults to the test sequences
    with pytest.raises(ValueError, match="has no 'val' split"):
        dm.dataset("val")


def test_convention_bad_real_data_module_arguments_are_named(tmp_path):
    with pytest.raises(ValueError, match=r"data\.dataset_kwargs sets \['colour'\].*use data\.colour instead"):
        _LayoutDataModule(root=tmp_path, dataset_kwargs={"colour": True})
    with pytest.raises(ValueError, match=r"data\.dataset_kwargs sets \['depth'\].*use data\.depth instead"):
        _LayoutDataModule(root=tmp_path, dataset_kwargs={"depth": "files"})
    with pytest.raises(ValueError, match=r"data\.flow: the test layout holds no flow files"):
        _LayoutDataModule(root=tmp_path, flow="files")
    with pytest.raises(FileNotFoundError, match=r"data\.root: the test folder .*nowhere"):
        _LayoutDataModule(root=tmp_path / "nowhere")
    with pytest.raises(ValueError, match=r"data\.frames: no pair of the train split lies in frames 8-9"):
        dm = _LayoutDataModule(root=tmp_path, train_sequences=["a"], stride=2, frames={"train": [8, 9]})
        dm.setup("fit")


def test_exception_a_frames_range_beyond_a_sequence_is_refused(tmp_path):
    # adapt_tum.yaml's train range on a 10-frame sequence: refused, not cut to 0-9
    dm = _LayoutDataModule(root=tmp_path, train_sequences=["a"], frames={"train": [0, 149]})
    with pytest.raises(
        DataConfigError,
        match=r"data \(train split\): data\.frames\.train \[0, 149\] reaches beyond sequence a, "
        r"which has 10 frames \(0-9\)",
    ):
        dm.setup("fit")
    _LayoutDataModule(root=tmp_path, train_sequences=["a"], frames={"train": [0, 9]}).setup("fit")  # the last


@pytest.mark.parametrize("size", [(0, 4), (32,), "32x64", (32.5, 64)])
def test_convention_bad_image_size_is_named(size):
    with pytest.raises(ValueError, match=r"data\.image_size must be \(H, W\) with ints >= 1"):
        SyntheticDataModule(image_size=size)


@pytest.mark.parametrize("module, depth", [("TumDataModule", "stereo"), ("DiscomanDataModule", "sensor")])
def test_convention_one_depth_vocabulary(tmp_path, module, depth):
    import movo.lightning as lightning

    extra = {"camera_matrix": [[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1]]} if module == "DiscomanDataModule" else {}
    with pytest.raises(ValueError, match=r"data\.depth must be one of 'auto', 'files', null for the"):
        getattr(lightning, module)(root=tmp_path, depth=depth, **extra)
    assert getattr(lightning, module)(root=tmp_path, depth="files", **extra).depth == "files"
