"""RobotModel.metadata: validation, immutability, round trip through the [calibration] table."""

import math
from datetime import date

import numpy as np
import pytest

import dbbcal
from dbbcal.errors import InputError
from dbbcal.kinematics.metadata import freeze_metadata, thaw_metadata

META = {
    "method": "dbb-default",
    "version": "0.1.0",
    "observation_kinds": ["dbb"],
    "changed": ["d3", "alpha4"],
    "campaign": {"file": "campaign.toml", "sha256": "ab" * 32},
    "n_circles": 30,
    "strict": True,
    "validity_domain": {
        "planes": ["xy"],
        "height_mm": {"xy": [150.0, 350.0]},
        "tool_rpy_deg": [[180.0, 0.0, 0.0]],
        "tolerance_deg": 5.0,
        "arrays_of_tables": [{"kind": "xy", "z": 250.0}, {"kind": "xy", "z": -0.5}],
        "nested": [[1, 2], [3.25]],
    },
}


def test_absent_is_empty_and_read_only():
    m = dbbcal.load_robot("puma560-mdh")
    assert dict(m.metadata) == {}
    m2 = m.with_metadata(META)
    with pytest.raises(TypeError):
        m2.metadata["method"] = "x"  # type: ignore[index]
    with pytest.raises(TypeError):
        m2.metadata["campaign"]["file"] = "y"  # type: ignore[index]
    assert isinstance(m2.metadata["changed"], tuple)
    # the caller's dict is copied, not shared
    src = {"a": [1.0]}
    m3 = m.with_metadata(src)
    src["a"].append(2.0)
    assert m3.metadata["a"] == (1.0,)


def test_round_trip_through_toml_exactly(tmp_path):
    m = dbbcal.load_robot("epson-c4-a901").with_metadata(META)
    p = tmp_path / "cal.toml"
    m.to_toml(p)
    assert "[calibration]" in p.read_text()
    back = dbbcal.load_robot(p)
    assert back == m
    assert back.metadata_dict() == META
    assert thaw_metadata(back.metadata) == m.metadata_dict()


def test_kept_by_with_params_perturbed_and_with_tool():
    m = dbbcal.load_robot("puma560-mdh").with_metadata(META)
    assert m.perturbed({"d3": 0.1}).metadata_dict() == META
    assert m.with_params(m.params).metadata_dict() == META
    assert m.with_tool([0, 0, 100, 0, 0, 0]).metadata_dict() == META


def test_equality_is_kinematic():
    m = dbbcal.load_robot("puma560-mdh")
    assert m.with_metadata(META) == m           # as with name and source
    assert m.with_metadata(META) != m.perturbed({"d3": 1e-6})
    with pytest.raises(TypeError):
        hash(m.with_metadata(META))              # models stay unhashable (numpy arrays)


@pytest.mark.parametrize("bad, where", [
    ({"a": None}, "metadata.a"),
    ({"a": {"b": [1.0, math.nan]}}, "metadata.a.b[1]"),
    ({"a": math.inf}, "metadata.a"),
    ({"d": date(2026, 12, 16)}, "ISO 8601"),
    ({1: "x"}, "key 1"),
    ({"": 1}, "key ''"),
    ({"a": {1, 2}}, "set"),
    ({"a": 2**70}, "64-bit"),
    ({"a": np.zeros(2)}, "ndarray"),
])
def test_invalid_values_are_refused_with_the_key_path(bad, where):
    with pytest.raises(ValueError, match=None) as exc:
        dbbcal.load_robot("puma560-mdh").with_metadata(bad)
    assert where in str(exc.value)


def test_depth_is_capped():
    deep: dict = {}
    cur = deep
    for _ in range(40):
        cur["x"] = {}
        cur = cur["x"]
    with pytest.raises(ValueError, match="deeper than"):
        freeze_metadata(deep)


def _robot_text(extra: str, top: str = "") -> str:
    return ('name = "one"\nangle_unit = "deg"\n' + top + '[[joints]]\nconvention = "dh"\n'
            'theta = 0.0\nd = 0.0\na = 100.0\nalpha = 0.0\n' + extra)


@pytest.mark.parametrize("extra, needle", [
    ("[calibration]\nwhen = 2026-12-16\n", "calibration.when"),
    ("[calibration]\nx = nan\n", "calibration.x is nan"),
    ("[calibration.domain]\nh = [1.0, inf]\n", "calibration.domain.h[1]"),
    ("", "must be a [calibration] table"),
])
def test_bad_calibration_table_in_a_file_is_input_error(tmp_path, extra, needle):
    p = tmp_path / "r.toml"
    p.write_text(_robot_text(extra, "" if extra else 'calibration = "dbb"\n'))
    with pytest.raises(InputError) as exc:
        dbbcal.load_robot(p)
    msg = str(exc.value)
    assert str(p) in msg and needle in msg


def test_file_without_calibration_writes_none(tmp_path):
    p = tmp_path / "r.toml"
    p.write_text(_robot_text(""))
    m = dbbcal.load_robot(p)
    assert dict(m.metadata) == {}
    m.to_toml(tmp_path / "o.toml")
    assert "calibration" not in (tmp_path / "o.toml").read_text()
