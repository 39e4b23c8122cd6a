"""The examples in the docstrings of movo.experiments run and print what they show."""

import pytest

from movo.testing import assert_docstring_examples

MODULES = ["movo.experiments.data", "movo.experiments.runner", "movo.experiments.aggregate"]


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name):
    assert_docstring_examples(name)
