"""The examples in the docstrings of movo.metrics run and print what they claim."""

from __future__ import annotations

import doctest
import importlib

import pytest

MODULES = ["_se3", "alignment", "association", "errors", "kitti", "kitti_odom_eval", "trajectory",
           "evaluation", "plots", "sequence"]  # fmt: skip


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name):
    module = importlib.import_module(f"movo.metrics.{name}")
    result = doctest.testmod(module, optionflags=doctest.NORMALIZE_WHITESPACE)
    assert result.failed == 0
