"""Names that moved keep working from their old place, with a DeprecationWarning naming the new one."""

import pytest

import movo._deprecated
import movo.geometry
import movo.nn
import movo.nn.losses
import movo.nn.representations
import movo.sample
from movo.testing import assert_docstring_examples


@pytest.mark.parametrize(
    ("module", "name", "new"),
    [
        (movo.nn, "resize_batch", movo.sample.resize_sample),
        (movo.nn, "depth_flow", movo.geometry.depth_flow),
        (movo.nn, "disparity_from_depth", movo.geometry.disparity_from_depth),
        (movo.nn, "normalize_per_sample", movo.nn.representations.normalize_per_sample),
        (movo.nn, "pose_loss_terms", movo.nn.losses.pose_loss_terms),
        (movo.nn.representations, "resize_batch", movo.sample.resize_sample),
    ],
)
def test_old_attribute_warns_and_is_the_new_object(module, name, new):
    with pytest.warns(
        DeprecationWarning, match=rf"{module.__name__}\.{name} is deprecated: use .*{new.__name__}"
    ):
        assert getattr(module, name) is new
    assert name not in module.__all__


def test_unknown_names_still_raise_attribute_error():
    with pytest.raises(AttributeError, match="movo.nn' has no attribute 'resize_batches'"):
        movo.nn.resize_batches  # noqa: B018


def test_docstring_examples():
    assert_docstring_examples(movo._deprecated, optionflags=0)
