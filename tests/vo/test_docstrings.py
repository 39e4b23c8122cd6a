"""The examples in the docstrings of movo.vo run and print what they show; every public name is exported."""

import pytest

import movo.vo
from movo.testing import assert_docstring_examples

MODULES = ["movo.vo.frames", "movo.vo.methods", "movo.vo.hybrid", "movo.vo.pipeline", "movo.vo.fusion"]


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name):
    assert_docstring_examples(name)


def test_public_names_are_exported_and_documented():
    for name in movo.vo.__all__:
        value = getattr(movo.vo, name)
        assert value.__doc__ or isinstance(value, tuple), name
    assert movo.odometry is movo.vo.odometry
    with pytest.raises(AttributeError, match="no attribute"):
        movo.vo.nothing  # noqa: B018
