"""The examples in the docstrings of movo.geometry run and print what they say."""

from __future__ import annotations

import doctest
import importlib

import pytest

MODULES = ["_checks", "camera", "flow", "motion_maps", "pose"]


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name):
    module = importlib.import_module(f"movo.geometry.{name}")
    result = doctest.testmod(module, optionflags=doctest.NORMALIZE_WHITESPACE)
    assert result.attempted > 0 and result.failed == 0
