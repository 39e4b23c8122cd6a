import subprocess
import sys

import pytest

import movo

SUBPACKAGES = ["data", "experiments", "geometry", "lightning", "metrics", "models", "nn", "vo"]


@pytest.mark.parametrize("name", SUBPACKAGES)
def test_subpackages_are_attributes_of_movo(name):
    module = getattr(movo, name)
    assert module.__name__ == f"movo.{name}"
    assert name in dir(movo) and name in movo.__all__


def test_subpackages_are_imported_on_first_use():
    code = (
        "import sys, movo; before = 'movo.geometry' in sys.modules; movo.geometry; "
        "print(before, 'movo.geometry' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.split() == ["False", "True"]


def test_unknown_attribute_is_an_attribute_error():
    with pytest.raises(AttributeError, match="has no attribute 'geometri'"):
        movo.geometri  # noqa: B018
