"""The pose-set reader: the ``[[poses]]`` contract and the refusals that name file and line."""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np
import pytest

from dbbcal.campaign.poses import (
    INSTRUMENTS,
    parse_tool_points,
    read_pose_csv,
    read_pose_tables,
)
from dbbcal.campaign.poses_write import pose_csv_text, pose_tables_toml
from dbbcal.errors import InputError

POINTS = {"SMR1": np.array([0.0, 0.0, 100.0]), "SMR2": np.array([50.0, 0.0, 100.0])}
HEAD = "q1,q2,q3,q4,q5,q6,x_mm,y_mm,z_mm,point"


def _csv(tmp_path: Path, text: str, name: str = "t.csv") -> Path:
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


def _read(path, frame="base", n=6):
    return read_pose_csv(path, n_joints=n, tool_points=POINTS, frame=frame, set_name="trk",
                         campaign="c.toml")


def _campaign(tmp_path: Path, tables: str, csv: str) -> tuple[dict, list]:
    (tmp_path / "trk.csv").write_text(csv, encoding="utf-8")
    doc = tomllib.loads(tables)
    return read_pose_tables(doc, "c.toml", tmp_path, 6, lambda f, where: tmp_path / f)


TABLES = """
[[poses]]
name = "trk"
data = "trk.csv"
frame = "instrument"
instrument = "laser-tracker"
[tool_points]
SMR1 = [0.0, 0.0, 100.0]
SMR2 = [50.0, 0.0, 100.0]
"""


def test_good_file_reads_every_column(tmp_path):
    text = (HEAD + ",pose,station,time_s,payload_kg\n"
            "# a comment\n"
            "0,10,20,30,40,50,1.5,2.5,3.5,SMR1,P1,S1,0.0,5\n"
            "0,10,20,30,40,50,1.6,2.6,3.6,SMR2,P1,S1,1.0,5\n"
            "1,11,21,31,41,51,4,5,6,SMR1,P2,S2,2.0,0\n")
    points, sets = _campaign(tmp_path, TABLES, text)
    s = sets[0]
    assert set(points) == {"SMR1", "SMR2"}
    assert s.n_samples == 3 and s.pose_names() == ["P1", "P2"]
    assert s.pose_index().tolist() == [0, 0, 1]
    assert s.station_names() == ["S1", "S2"]
    assert s.points == ("SMR1", "SMR2", "SMR1")
    np.testing.assert_array_equal(s.xyz_mm[2], [4.0, 5.0, 6.0])
    np.testing.assert_allclose(s.joints_rad[0], np.radians([0, 10, 20, 30, 40, 50]))
    assert s.time_s.tolist() == [0.0, 1.0, 2.0] and s.payload_kg.tolist() == [5, 5, 0]
    assert s.lines.tolist() == [3, 4, 5]
    assert s.noise_default and s.noise_mm == INSTRUMENTS["laser-tracker"].sigma_mm


def test_written_files_read_back(tmp_path):
    text = (HEAD + ",pose,station\n"
            "0,10,20,30,40,50,1.5,2.5,3.5,SMR1,P1,S1\n"
            "0.1234567890123,11,21,31,41,51,4,5,6.000000000001,SMR2,P2,S1\n")
    _, sets = _campaign(tmp_path, TABLES.replace('instrument = "laser-tracker"',
                                                 'instrument = "cmm"\nnoise_mm = 0.004'), text)
    s = sets[0]
    assert s.noise_mm == 0.004 and not s.noise_default
    out = tmp_path / "out"
    out.mkdir()
    (out / "trk.csv").write_text(pose_csv_text(s), encoding="utf-8")
    doc = tomllib.loads("\n".join(pose_tables_toml([s], POINTS)))
    _, back = read_pose_tables(doc, "c.toml", out, 6, lambda f, where: out / f)
    b = back[0]
    np.testing.assert_array_equal(b.joints_deg, s.joints_deg)
    np.testing.assert_array_equal(b.xyz_mm, s.xyz_mm)
    assert (b.points, b.poses, b.stations) == (s.points, s.poses, s.stations)
    assert (b.frame, b.instrument, b.noise_mm) == ("instrument", "cmm", 0.004)


def test_without_pose_column_rows_with_equal_joints_are_one_pose(tmp_path):
    p = _csv(tmp_path, HEAD + "\n"
             "0,10,20,30,40,50,1,2,3,SMR1\n"
             "0,10,20,30,40,50,1,2,3,SMR2\n"
             "0,10,20,30,40,51,1,2,3,SMR1\n")
    cols = _read(p)
    assert cols["poses"] == ("line 2", "line 2", "line 4")
    assert cols["stations"] is None


def test_instrument_frame_without_station_is_one_station(tmp_path):
    p = _csv(tmp_path, HEAD + "\n0,10,20,30,40,50,1,2,3,SMR1\n")
    assert _read(p, frame="instrument")["stations"] == ("trk",)


@pytest.mark.parametrize("body, line, words", [
    ("0,10,20,30,40,50,1,2,3,SMR9\n", 2, ["point 'SMR9'", "tool_points"]),
    ("0,10,20,30,40,50,1,2,3\n", 2, ["9 values for 10 columns"]),
    ("0,10,20,30,40,50,1,2,3,SMR1,7\n", 2, ["11 values for 10 columns"]),
    ("0,10,20,30,40,50,1,nan,3,SMR1\n", 2, ["'nan' is not a finite number", "y_mm"]),
    ("0,10,20,30,40,50,1,2,3,SMR1\n0,10,20,30,40,inf,1,2,3,SMR1\n", 3, ["q6"]),
    ("0,10,20,30,40,50,1,2,3,SMR1\n0,10,20,30,40,50,1,2,1e9,SMR1\n", 3, ["plausible"]),
])
def test_bad_rows_name_file_and_line(tmp_path, body, line, words):
    p = _csv(tmp_path, HEAD + "\n" + body)
    with pytest.raises(InputError) as e:
        _read(p)
    msg = str(e.value)
    assert f"{p}: line {line}" in msg, msg
    for w in words:
        assert w in msg, msg


def test_pose_id_with_mixed_joints_names_both_lines(tmp_path):
    p = _csv(tmp_path, HEAD + ",pose\n"
             "0,10,20,30,40,50,1,2,3,SMR1,P1\n"
             "0,10,20,30,40,50,1,2,3,SMR2,P2\n"
             "0,10,20.5,30,40,50,1,2,3,SMR2,P1\n")
    with pytest.raises(InputError) as e:
        _read(p)
    msg = str(e.value)
    assert f"{p}: line 4" in msg and "pose 'P1'" in msg and "q3" in msg
    assert "line 2" in msg


def test_pose_with_two_payloads_is_refused(tmp_path):
    p = _csv(tmp_path, HEAD + ",pose,payload_kg\n"
             "0,10,20,30,40,50,1,2,3,SMR1,P1,5\n"
             "0,10,20,30,40,50,1,2,3,SMR2,P1,0\n")
    with pytest.raises(InputError, match=r"line 3.*one pose has one payload"):
        _read(p)


def test_station_without_instrument_frame_names_file_and_line(tmp_path):
    p = _csv(tmp_path, "# tracker export\n" + HEAD + ",station\n0,10,20,30,40,50,1,2,3,SMR1,S1\n")
    with pytest.raises(InputError) as e:
        _read(p, frame="base")
    msg = str(e.value)
    assert f"{p}: line 2, column 'station'" in msg and 'frame = "instrument"' in msg


@pytest.mark.parametrize("head, words", [
    ("q1,q2,q3,q4,q5,x_mm,y_mm,z_mm,point", ["5 joint columns", "6-joint"]),
    ("q1,q2,q3,q4,q5,q6,x_mm,y_mm,z,point", ["unknown column 'z'"]),
    ("q1,q2,q3,q4,q5,q6,x_mm,y_mm,z_mm", ["'point' is missing"]),
    ("q1,q2,q3,q4,q5,q6,x_mm,y_mm,z_mm,point,payload", ["Did you mean 'payload_kg'"]),
])
def test_bad_headers_name_the_header_line(tmp_path, head, words):
    p = _csv(tmp_path, head + "\n")
    with pytest.raises(InputError) as e:
        _read(p)
    msg = str(e.value)
    assert f"{p}: line 1" in msg, msg
    for w in words:
        assert w in msg, msg


def test_negative_payload_and_empty_names_are_refused(tmp_path):
    p = _csv(tmp_path, HEAD + ",payload_kg\n0,10,20,30,40,50,1,2,3,SMR1,-1\n")
    with pytest.raises(InputError, match=r"line 2.*negative"):
        _read(p)
    p = _csv(tmp_path, HEAD + ",pose\n0,10,20,30,40,50,1,2,3,SMR1,\n", "e.csv")
    with pytest.raises(InputError, match=r"line 2.*empty pose"):
        _read(p)


def test_empty_file_is_refused(tmp_path):
    with pytest.raises(InputError, match="no data rows"):
        _read(_csv(tmp_path, HEAD + "\n"))


@pytest.mark.parametrize("change, words", [
    (('frame = "instrument"', 'frame = "world"'), ["frame = 'world'", "'base'"]),
    (('instrument = "laser-tracker"', 'instrument = "laser_tracker"'),
     ["Did you mean 'laser-tracker'"]),
    (('instrument = "laser-tracker"', 'instrument = "cmm"\nnoise_mm = -1'), ["noise_mm"]),
    (('instrument = "laser-tracker"', 'instrument = "cmm"\nnoise = 0.1'),
     ["unknown key 'noise'", "noise_mm"]),
    (('data = "trk.csv"', 'data = "missing.csv"'), ["does not exist"]),
    (("SMR2 = [50.0, 0.0, 100.0]", "SMR2 = [50.0, 0.0]"), ["SMR2 must be 3 finite"]),
])
def test_bad_tables_name_campaign_and_key(tmp_path, change, words):
    csv = HEAD + "\n0,10,20,30,40,50,1,2,3,SMR1\n"
    with pytest.raises(InputError) as e:
        _campaign(tmp_path, TABLES.replace(*change), csv)
    msg = str(e.value)
    assert "c.toml" in msg or "missing.csv" in msg, msg
    for w in words:
        assert w in msg, msg


def test_pose_set_needs_tool_points_and_unique_names(tmp_path):
    csv = HEAD + "\n0,10,20,30,40,50,1,2,3,SMR1\n"
    no_points = TABLES.split("[tool_points]")[0]
    with pytest.raises(InputError, match="no \\[tool_points\\]"):
        _campaign(tmp_path, no_points, csv)
    twice = TABLES.replace("[tool_points]", TABLES.split("[tool_points]")[0].strip()
                           + "\n[tool_points]")
    with pytest.raises(InputError, match="two \\[\\[poses\\]\\] tables are named 'trk'"):
        _campaign(tmp_path, twice, csv)


def test_tool_points_table_checks():
    assert parse_tool_points({"A": [1, 2, 3]}, "c.toml")["A"].tolist() == [1.0, 2.0, 3.0]
    for bad in ({}, {"A": [1, 2, True]}, {"A": [1e9, 0, 0]}, [1, 2, 3]):
        with pytest.raises(InputError, match=r"c\.toml: \[tool_points\]"):
            parse_tool_points(bad, "c.toml")


def test_default_noise_is_half_the_vendor_mpe():
    # the documented rule: 1 sigma = MPE (k = 2) at the stated conditions, halved
    lt = INSTRUMENTS["laser-tracker"]
    assert lt.sigma_mm == pytest.approx((0.015 + 0.006 * 4.0) / 2.0, abs=0.001)
    cmm = INSTRUMENTS["cmm"]
    assert cmm.sigma_mm == pytest.approx((2.2 + 1000.0 / 300.0) / 2.0 / 1000.0, abs=0.0003)
    for kind in INSTRUMENTS.values():
        assert kind.sigma_mm > 0 and kind.basis and kind.mpe
