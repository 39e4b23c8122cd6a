"""movo.testing's docstring-example runner fails on a wrong example and on too few examples."""

import types

import pytest

from movo.testing import assert_docstring_examples


def _module(doc: str) -> types.ModuleType:
    module = types.ModuleType("example_module")
    module.__doc__ = doc
    return module


def test_passing_examples_are_counted():
    result = assert_docstring_examples(_module(">>> 1 + 1\n2\n>>> print('a  b')\na b\n"))
    assert (result.failed, result.attempted) == (0, 2)


def test_a_wrong_example_fails():
    with pytest.raises(AssertionError, match="1 of 1 docstring examples of example_module failed"):
        assert_docstring_examples(_module(">>> 1 + 1\n3\n"))


def test_whitespace_counts_without_the_default_flag():
    with pytest.raises(AssertionError, match="failed"):
        assert_docstring_examples(_module(">>> print('a  b')\na b\n"), optionflags=0)


def test_too_few_examples_fail_unless_none_are_required():
    with pytest.raises(AssertionError, match="0 docstring examples ran, expected 1"):
        assert_docstring_examples(_module("no examples"))
    assert assert_docstring_examples(_module("no examples"), minimum=0).attempted == 0
