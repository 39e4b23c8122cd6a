"""The examples in the docstrings of movo.metrics run and print what they claim."""

from __future__ import annotations

import pytest

from movo.testing import assert_docstring_examples

MODULES = ["_se3", "alignment", "association", "errors", "kitti", "kitti_odom_eval", "trajectory",
           "evaluation", "plots", "sequence", "comparison"]  # fmt: skip


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name):
    assert_docstring_examples(f"movo.metrics.{name}", minimum=0)
