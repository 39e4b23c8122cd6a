"""The examples in the docstrings of movo.geometry run and print what they say."""

from __future__ import annotations

import pytest

from movo.testing import assert_docstring_examples

MODULES = ["_checks", "camera", "flow", "least_squares", "motion_maps", "pose"]


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name):
    assert_docstring_examples(f"movo.geometry.{name}")
