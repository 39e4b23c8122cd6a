import numpy as np
import pytest

from movo.geometry._checks import check_image_size


@pytest.mark.parametrize(
    ("value", "expected"),
    [([90, 160], (90, 160)), ((np.int64(3), 4.0), (3, 4)), (np.array([2, 5]), (2, 5))],
)
def test_integral_pairs_are_accepted(value, expected):
    size = check_image_size(value)
    assert size == expected
    assert all(type(s) is int for s in size)


@pytest.mark.parametrize(
    "value", ["ab", (1,), (0, 3), (3, -1), (True, 3), (2.5, 3), None, (1, 2, 3), ("1", 2)]
)
def test_anything_else_is_refused_naming_the_argument(value):
    with pytest.raises(ValueError, match=r"input_size must be \(H, W\) with ints >= 1"):
        check_image_size(value, "input_size")


def test_minimum():
    assert check_image_size((2, 2), minimum=2) == (2, 2)
    with pytest.raises(ValueError, match=">= 2"):
        check_image_size((1, 2), minimum=2)
