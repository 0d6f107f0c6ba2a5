"""The one-pass indented JSON writer writes exactly what the standard library does."""

from __future__ import annotations

import json

import numpy as np
import pytest

from dbbcal.fileio import json_safe, json_text
from dbbcal.json_writer import indented_json

CASES = [
    {}, [], (), {"a": []}, {"a": {}}, 1, -0.0, 1.5, 5e-324, 1e300, "x\u00e9\n\"\\", None,
    True, np.float32(0.1), np.int64(-3), np.bool_(True), np.array(2.5), np.array([]),
    [True, 1, 1.0, float("nan"), float("inf"), np.float32(0.1), np.int64(3), np.bool_(False)],
    {1: 2, "1": 3, 2.5: [np.arange(3.0), np.array([[1, 2], [3, 4]]),
                         np.array([np.inf, -np.inf, np.nan, -0.0])]},
    {"z": {"y": [[], {}, [1, [2, [3.25]]]], "n": None}, "t": (1, 2, (3,))},
    np.array([True, False]), {"k": [1, True, "s", None]}, [np.arange(4), np.ones((2, 0))],
]


@pytest.mark.parametrize("indent", [0, 1, 2, 4])
@pytest.mark.parametrize("case", range(len(CASES)))
def test_the_text_of_json_dumps(case, indent):
    obj = CASES[case]
    want = json.dumps(json_safe(obj), indent=indent, allow_nan=False)
    assert indented_json(obj, indent) == want
    assert json_text(obj, indent=indent) == want


def test_random_nested_data_alike():
    rng = np.random.default_rng(0)

    def value(depth):
        k = rng.integers(0, 7 if depth < 4 else 4)
        if k == 0:
            return float(rng.normal() * 10.0 ** rng.integers(-8, 8))
        if k == 1:
            return int(rng.integers(-10**6, 10**6))
        if k == 2:
            return rng.normal(size=int(rng.integers(0, 5)))
        if k == 3:
            return [None, "é", False][int(rng.integers(0, 3))]
        if k == 4:
            return [value(depth + 1) for _ in range(int(rng.integers(0, 4)))]
        return {f"k{i}": value(depth + 1) for i in range(int(rng.integers(0, 4)))}

    for _ in range(200):
        obj = value(0)
        assert indented_json(obj, 2) == json.dumps(json_safe(obj), indent=2, allow_nan=False)


def test_what_it_cannot_write_takes_the_standard_path():
    class Thing:
        pass

    assert indented_json({"a": [1, Thing()]}, 2) is None
    assert indented_json([1j], 2) is None
    with pytest.raises(TypeError, match="not JSON serializable"):
        json_text({"a": Thing()})
