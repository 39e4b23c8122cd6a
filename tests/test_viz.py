"""movo.viz: the flow / depth / seven-map figure (panels, colour bars, titles, symmetric limits)."""

from __future__ import annotations

import matplotlib
import matplotlib.image
import numpy as np
import pytest
import torch

import movo.viz
from movo.demo import main as demo_main
from movo.geometry import MOTION_MAP_CHANNELS, motion_maps, pose_from_vector, rigid_flow
from movo.testing import assert_docstring_examples
from movo.viz import motion_maps_figure, plot_sample

MOTION = [0.05, -0.02, 0.9, 0.004, 0.02, -0.003]


def _pair(height=24, width=40):
    from movo.demo import synthetic_scene

    depth, camera_matrix = synthetic_scene(height, width)
    flow, valid = rigid_flow(
        depth, pose_from_vector(torch.tensor([MOTION], dtype=torch.float64)), camera_matrix
    )
    maps, mask = motion_maps(flow, depth, camera_matrix, return_mask=True)
    return flow[0], depth[0], maps[0], (mask & valid)[0]


def _images(figure):
    """(axes, image) of the image panels, in panel order (colour-bar axes hold no image)."""
    return [(axis, axis.images[0]) for axis in figure.axes if axis.images]


def test_figure_has_nine_panels_each_with_a_colour_bar():
    figure = motion_maps_figure(*_pair(), motion=MOTION)
    panels = _images(figure)
    assert len(panels) == 9
    colour_bars = [axis for axis in figure.axes if not axis.images]
    assert len(colour_bars) == 9 and len(figure.axes) == 18
    # every image has its own colour bar: the bars' colour maps are the panels' (by object)
    assert sorted(id(image.colorbar) for _, image in panels) == sorted(
        {id(image.colorbar) for _, image in panels}
    )
    assert all(image.colorbar is not None for _, image in panels)


def test_titles_carry_the_true_dof_values():
    figure = motion_maps_figure(*_pair(), motion=MOTION)
    titles = [axis.get_title() for axis, _ in _images(figure)]
    assert titles[0].startswith("flow") and titles[1].startswith("depth")
    expected = ["+0.05 m", "-0.02 m", "+0.9 m", "+0.9 m", "+0.004 rad", "+0.02 rad", "-0.003 rad"]
    for name, title, value in zip(MOTION_MAP_CHANNELS, titles[2:], expected):
        assert title.startswith(f"map {name}") and title.endswith(f"= {value}"), title


def test_map_colour_limits_are_symmetric_about_zero_and_use_a_diverging_map():
    flow, depth, maps, valid = _pair()
    figure = motion_maps_figure(flow, depth, maps, valid, motion=MOTION)
    for c, (_, image) in enumerate(_images(figure)[2:]):
        low, high = image.get_clim()
        assert low == -high and high > 0
        assert image.get_cmap().name.startswith("RdBu_r")
        # the limit covers the true value and the bulk of the valid pixels
        dof = (0, 1, 2, 2, 3, 4, 5)[c]
        assert high >= abs(MOTION[dof])
        inside = np.abs(maps[c][valid[c]].numpy()) <= high
        assert inside.mean() >= 0.97
    # invalid pixels are masked (shown grey), not drawn as values
    masked = np.ma.getmaskarray(np.ma.masked_invalid(_images(figure)[4][1].get_array()))
    np.testing.assert_array_equal(masked, ~valid[2].numpy())


def test_zero_map_is_white_not_rounding_noise():
    flow, depth, maps, valid = _pair()
    maps = maps.clone()
    maps[6] = 1e-16 * torch.randn_like(maps[6])
    (_, image) = _images(motion_maps_figure(flow, depth, maps, valid))[8]
    assert image.get_clim()[1] >= 1e-6


def test_figure_leaves_the_users_backend():
    previous = matplotlib.get_backend()
    matplotlib.use("svg")
    try:
        motion_maps_figure(*_pair())
        assert matplotlib.get_backend() == "svg"
    finally:
        matplotlib.use(previous)


def test_convention_bad_shapes_are_named():
    flow, depth, maps, valid = _pair()
    with pytest.raises(ValueError, match="maps"):
        motion_maps_figure(flow, depth, maps[:6])
    with pytest.raises(ValueError, match="differ in size"):
        motion_maps_figure(flow[:, :10], depth, maps)
    with pytest.raises(ValueError, match="6-DoF"):
        motion_maps_figure(flow, depth, maps, motion=[0.0] * 5)


def test_plot_sample_of_a_dataset_sample(tmp_path):
    from movo.data import SyntheticDataset

    sample = SyntheticDataset("indoor", sequence_length=3, image_size=(24, 32))[0]
    path = plot_sample(tmp_path / "sample.png", sample)
    image = matplotlib.image.imread(path)
    assert image.ndim == 3 and image.shape[0] > 200
    with pytest.raises(KeyError, match="flow"):
        plot_sample(tmp_path / "x.png", {k: v for k, v in sample.items() if k != "flow"})


def test_movo_demo_plot_writes_the_figure(tmp_path, capsys):
    path = tmp_path / "demo.png"
    assert demo_main(["0", "0", "1", "0", "0", "0", "--size", "24", "40", "--plot", str(path)]) == 0
    assert f"figure: {path}" in capsys.readouterr().out
    assert matplotlib.image.imread(path).shape[2] == 4
    assert sorted(p.name for p in tmp_path.iterdir()) == ["demo.png"]


def test_docstring_examples():
    assert_docstring_examples(movo.viz, optionflags=0)


def test_example_figure_of_a_real_tum_pair(data_root, tmp_path, monkeypatch):
    """examples/motion_maps_figure.py, which makes the README's figure, runs on the real TUM excerpt."""
    import importlib.util
    from pathlib import Path

    pytest.importorskip("cv2")
    monkeypatch.setenv("MOVO_TEST_DATA", str(data_root))
    script = Path(__file__).resolve().parents[1] / "examples" / "motion_maps_figure.py"
    spec = importlib.util.spec_from_file_location("motion_maps_figure", script)
    example = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(example)
    path = example.main(["--out", str(tmp_path / "tum.png"), "--image-size", "60", "80"])
    image = matplotlib.image.imread(path)
    assert image.ndim == 3 and image.shape[0] > 300
