"""The examples in the docstrings of movo.data's readers, front ends and file I/O run and hold."""

from __future__ import annotations

import pytest

from movo.testing import assert_docstring_examples

MODULES = [
    "movo.data._opencv",
    "movo.data.base",
    "movo.data.calib",
    "movo.data.depth_sources",
    "movo.data.factory",
    "movo.data.flow_estimators",
    "movo.data.io",
    "movo.data.pairs",
    "movo.data.synthesized",
    "movo.data.tum",
]


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name):
    assert_docstring_examples(name)
