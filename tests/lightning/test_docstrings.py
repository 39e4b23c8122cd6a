"""The examples in the docstrings of movo.lightning run and print what they show."""

import pytest

from movo.testing import assert_docstring_examples

MODULES = [
    "movo.lightning.task",
    "movo.lightning.datamodule",
    "movo.lightning.datamodule_base",
    "movo.lightning.datamodule_synthetic",
    "movo.lightning.callbacks",
    "movo.lightning.cli",
]


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name):
    assert_docstring_examples(name)
