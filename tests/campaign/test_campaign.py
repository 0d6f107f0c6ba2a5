"""Campaign files: write/read round trip and clear errors."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from dbbcal.campaign import CircleTest, LineTest, read_campaign, write_campaign
from dbbcal.campaign.paper_campaign import PAPER_CENTRES_MM, paper_campaign, paper_error_levels
from dbbcal.errors import InputError
from dbbcal.metrology.circle_io import CircleData
from dbbcal.metrology.interferometer import PositioningData


def test_paper_constants():
    assert PAPER_CENTRES_MM.shape == (30, 3)
    assert set(PAPER_CENTRES_MM[:, 0]) == {35, -35, 105, -105, 175, -175, 245, -245}
    assert set(PAPER_CENTRES_MM[:, 1]) == {511, 571, 631, 691}
    assert np.all(PAPER_CENTRES_MM[:, 2] == 120)
    assert len({tuple(c) for c in PAPER_CENTRES_MM}) == 30
    deg, rad = paper_error_levels("deg"), paper_error_levels("rad")
    assert rad["A2-3"]["angle_rad"] == 0.01
    assert deg["A2-3"]["angle_rad"] == pytest.approx(np.radians(0.01))
    assert deg["A1-3"]["length_mm"] == 0.1


def _small(epson, n=3, samples=12):
    camp = paper_campaign(robot=epson, samples=samples, kind="dbb",
                          true_robot=epson.perturbed({"a2": 0.02}))
    return replace(camp, circles=camp.circles[:n], robot_ref="epson-c4-a901")


def test_roundtrip_with_joints(tmp_path, epson):
    camp = _small(epson)
    path = write_campaign(tmp_path / "c.toml", camp)
    back = read_campaign(path)
    assert back.bar_length_mm == 150.0 and len(back.circles) == 3
    for a, b in zip(camp.circles, back.circles, strict=True):
        assert a.name == b.name and np.array_equal(a.centre_mm, b.centre_mm)
        assert np.array_equal(a.data.deviation_mm, b.data.deviation_mm)
        assert np.abs(a.joints_rad - b.joints_rad).max() < 1e-14
        assert b.joints_source == "csv" and b.kind == "dbb"
    with pytest.raises(InputError, match="exists"):
        write_campaign(tmp_path / "c.toml", camp)


def test_joints_from_nominal_ik(tmp_path, epson):
    camp = _small(epson)
    bare = replace(camp, circles=[replace(c, joints_rad=None, joints_source="",
                                          data=replace(c.data, joints_deg=None))
                                  for c in camp.circles])
    path = write_campaign(tmp_path / "c.toml", bare, write_joints=False)
    assert "q1" not in (tmp_path / "P01.csv").read_text()
    back = read_campaign(path)
    for a, b in zip(camp.circles, back.circles, strict=True):
        assert b.joints_source == "ik"
        assert np.abs(a.joints_rad - b.joints_rad).max() < 1e-9
        pts = epson.fk_positions(b.joints_rad)
        assert np.abs(pts - b.commanded_points(150.0)).max() < 1e-8


def test_xy_kind_and_in_memory_robot(tmp_path, epson):
    camp = paper_campaign(robot=epson, samples=8, kind="xyz")
    camp = replace(camp, circles=camp.circles[:2], robot_ref="")
    path = write_campaign(tmp_path / "c.toml", camp)
    assert (tmp_path / "robot.toml").exists()
    back = read_campaign(path)
    assert back.circles[0].kind == "xyz" and back.robot == epson


def test_lines(tmp_path, epson):
    camp = _small(epson, n=1)
    t = np.linspace(0.0, 100.0, 5)
    data = PositioningData(np.r_[t, t[::-1]], np.r_[t, t[::-1]] + 1e-3,
                           np.r_[np.ones(5), -np.ones(5)], np.ones(10))
    line = LineTest(name="X", origin_mm=[-50.0, 600.0, 120.0], direction=[2.0, 0.0, 0.0],
                    data=data)
    camp = replace(camp, lines=[line])
    back = read_campaign(write_campaign(tmp_path / "c.toml", camp))
    (ln,) = back.lines
    assert np.allclose(ln.direction, [1, 0, 0]) and ln.joints_rad.shape == (10, 6)
    assert np.abs(epson.fk_positions(ln.joints_rad) - ln.commanded_points()).max() < 1e-8
    assert back.n_readings == 12 + 10


CSV3 = "angle_deg,deviation_mm\n0,0\n120,0\n240,0\n"


def _write(tmp_path: Path, toml: str, csv: str | None = CSV3):
    (tmp_path / "c.toml").write_text(toml)
    if csv is not None:
        (tmp_path / "P01.csv").write_text(csv)
    return tmp_path / "c.toml"


GOOD = ('robot = "epson-c4-a901"\n[ballbar]\nlength = 150.0\n'
        '[[circle]]\nname = "P01"\ncentre = [35.0, 571.0, 120.0]\ndata = "P01.csv"\n')


def test_minimal_file(tmp_path):
    camp = read_campaign(_write(tmp_path, GOOD))
    c = camp.circles[0]
    assert c.direction == "ccw" and list(c.tool_rpy_deg) == [180, 0, 0]
    assert c.joints_source == "ik" and c.joints_rad.shape == (3, 6)


@pytest.mark.parametrize("toml, csv, match", [
    (GOOD.replace("[ballbar]", "[ballbarr]"), ...,
     "unknown key 'ballbarr'.*Did you mean 'ballbar'"),
    (GOOD.replace("centre =", "center ="), ..., "unknown key 'center'.*Did you mean 'centre'"),
    (GOOD.replace('data = "P01.csv"', 'data = "P99.csv"'), ..., "P99.csv.*does not exist"),
    (GOOD, "angle_deg,deviation_mm\n", "circle 'P01'.*0 data row"),
    (GOOD.replace("length = 150.0", "length = -1"), ..., "positive"),
    (GOOD.replace('robot = "epson-c4-a901"', 'robot = "epsom"'), ..., "neither a preset"),
    (GOOD.replace("[35.0, 571.0, 120.0]", "[3500.0, 571.0, 120.0]"), ...,
     "circle 'P01'.*reach"),
    (GOOD, "angle_deg,deviation_mm,q1,q2\n0,0,0,0\n120,0,0,0\n240,0,0,0\n",
     "2 joint columns .* 6 joints"),
    (GOOD, "# nominal_length_mm: 100\nangle_deg,deviation_mm\n0,0\n120,0\n240,0\n",
     "nominal_length_mm 100.0 but \\[ballbar\\] length is 150.0"),
    (GOOD, "# centre_mm: 0, 0, 0\nangle_deg,deviation_mm\n0,0\n120,0\n240,0\n",
     "centre_mm .* but the campaign says"),
    ('robot = "epson-c4-a901"\n[ballbar]\nlength = 150.0\n', None, "no \\[\\[circle\\]\\]"),
    ("robot = [", None, "not valid TOML"),
])
def test_bad_campaigns(tmp_path, toml, csv, match):
    if csv is ...:
        path = _write(tmp_path, toml)
    else:
        path = _write(tmp_path, toml, csv)
    with pytest.raises(InputError, match=match):
        read_campaign(path)


def test_missing_campaign_file(tmp_path):
    with pytest.raises(InputError, match="no such campaign file"):
        read_campaign(tmp_path / "none.toml")


def test_circle_test_validation(epson):
    data = CircleData(angle_deg=[0, 1, 2], deviation_mm=[0, 0, 0])
    with pytest.raises(InputError, match="direction"):
        CircleTest(name="A", centre_mm=[0, 0, 0], data=data, direction="up")
    with pytest.raises(InputError, match="joint rows"):
        CircleTest(name="A", centre_mm=[0, 0, 0], data=data, joints_rad=np.zeros((2, 6)))


def test_the_campaign_name_is_the_files_not_a_tests():
    # the golden campaign has [[line]] tables after its name: each has a name of its own
    camp = read_campaign(Path(__file__).parents[1] / "data" / "golden-campaign" / "campaign.toml")
    assert camp.lines and camp.name == "virtual cell, seed 12"
