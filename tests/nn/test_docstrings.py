"""The examples in the docstrings of movo.nn and the pose solver run and print what they show."""

import pytest

from movo.testing import assert_docstring_examples

MODULES = [
    "movo.nn.gated",
    "movo.nn.regressor",
    "movo.nn.baselines",
    "movo.nn.representations",
    "movo.nn.losses",
    "movo.nn.registry",
    "movo.nn.classical",
    "movo.nn.photometric",
    "movo.geometry.pose_solver",
]


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name):
    assert_docstring_examples(name)
