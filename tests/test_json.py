"""movo._json.json_safe: the NaN -> null conversion every result file goes through."""

import json
import math
from types import MappingProxyType

from movo._json import json_safe


def test_non_finite_floats_become_null_at_any_depth():
    value = {"a": math.nan, "b": [1.0, math.inf, (-math.inf, 2.5)], "c": {"d": {"e": math.nan}}, "f": "nan"}
    assert json_safe(value) == {"a": None, "b": [1.0, None, [None, 2.5]], "c": {"d": {"e": None}}, "f": "nan"}
    json.dumps(json_safe(value), allow_nan=False)  # valid JSON


def test_keys_become_strings_so_mixed_keys_sort():
    safe = json_safe({2: 1.0, "1": math.nan, 10: {3: 0}})
    assert safe == {"2": 1.0, "1": None, "10": {"3": 0}}
    assert json.dumps(safe, sort_keys=True) == '{"1": null, "10": {"3": 0}, "2": 1.0}'


def test_any_mapping_is_converted_and_other_values_are_kept():
    assert json_safe(MappingProxyType({"x": math.nan})) == {"x": None}
    assert json_safe(3) == 3 and json_safe(None) is None and json_safe(True) is True
