"""The examples in the docstrings of movo.lightning run and print what they show."""

import doctest
import importlib

import pytest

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
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.NORMALIZE_WHITESPACE)
    assert result.failed == 0
    assert result.attempted > 0
