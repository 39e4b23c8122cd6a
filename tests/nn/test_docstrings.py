"""The examples in the docstrings of movo.nn and the pose solver run and print what they show."""

import doctest
import importlib

import pytest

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
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.NORMALIZE_WHITESPACE)
    assert result.failed == 0
    assert result.attempted > 0
