"""Campaign format extension: set-ups, per-circle bar length, any plane, partial arcs."""

from __future__ import annotations

import numpy as np
import pytest

from dbbcal.campaign import Campaign, CircleTest, read_campaign, write_campaign
from dbbcal.errors import InputError
from dbbcal.kinematics.circle_paths import bar_angle_rad, circle_points, plane_frame
from dbbcal.metrology.circle_io import CircleData

CENTRE = np.array([0.0, 600.0, 300.0])


def _data(angles_deg):
    a = np.asarray(angles_deg, float)
    return CircleData(angle_deg=a, deviation_mm=np.zeros(a.size))


def _campaign(epson):
    full = np.arange(0.0, 360.0, 30.0)
    arc = np.linspace(-20.0, 200.0, 12)
    circles = [
        CircleTest(name="S1-xy", centre_mm=CENTRE, data=_data(full), setup="S1"),
        CircleTest(name="S1-yz", centre_mm=CENTRE, data=_data(arc), setup="S1", plane="yz",
                   start_deg=-20.0, span_deg=220.0, direction="cw"),
        CircleTest(name="S1-tilt", centre_mm=CENTRE, data=_data(arc), setup="S1",
                   frame=plane_frame(normal=[1.0, 1.0, 0.0], zero_direction=[0, 0, -1.0]),
                   tool_rpy_deg=[150.0, 0.0, 0.0], bar_length_mm=100.0,
                   start_deg=-20.0, span_deg=220.0),
        CircleTest(name="P2", centre_mm=CENTRE + np.array([0, 50, 0]), data=_data(full)),
    ]
    return Campaign(robot=epson, bar_length_mm=150.0, circles=circles,
                    robot_ref="epson-c4-a901")


def test_plane_frame_conventions():
    for name in ("xy", "yz", "zx"):
        f = plane_frame(name)
        assert np.allclose(np.cross(f[2], f[0]), f[1])       # v = n x u
        a = np.radians([0.0, 37.0, 123.0])
        assert np.allclose(circle_points(CENTRE, 150.0, a, name),
                           circle_points(CENTRE, 150.0, a, f), atol=1e-12)
    f = plane_frame(normal=[0.0, 0.0, 2.0], zero_direction=[1.0, 0.0, 5.0])
    assert np.allclose(f, plane_frame("xy"))
    f = plane_frame(normal=[1.0, 1.0, 0.0], zero_direction=[0.0, 0.0, -1.0])
    pts = circle_points(CENTRE, 150.0, np.radians([0.0, 90.0, 200.0]), f)
    assert np.allclose(pts[0], CENTRE + np.array([0, 0, -150.0]))
    assert np.allclose((pts - CENTRE) @ f[2], 0.0, atol=1e-12)
    assert np.allclose(np.degrees(bar_angle_rad(pts, CENTRE, f)), [0.0, 90.0, -160.0])
    with pytest.raises(ValueError, match="parallel"):
        plane_frame(normal=[0, 0, 1.0], zero_direction=[0, 0, 3.0])


def test_roundtrip_setups_lengths_planes_arcs(tmp_path, epson):
    camp = _campaign(epson)
    assert list(camp.setups()) == ["S1", "P2"]
    assert camp.circles[3].setup == "P2"
    tilt = camp.circles[2]
    assert tilt.custom_plane and tilt.plane == "yz"     # nearest (tie: first axis)
    pts = tilt.commanded_points(150.0)
    assert np.allclose(np.linalg.norm(pts - CENTRE, axis=1), 100.0)
    path = write_campaign(tmp_path / "c.toml", camp.resolved())
    text = path.read_text()
    assert 'setup = "S1"' in text and "bar_length = 100.0" in text and "normal = " in text
    assert "span_deg = 220.0" in text and 'plane = "yz"' in text
    back = read_campaign(path)
    for a, b in zip(camp.circles, back.circles, strict=True):
        assert (a.name, a.setup, a.plane, a.direction) == (b.name, b.setup, b.plane, b.direction)
        assert a.bar_length_mm == b.bar_length_mm
        assert (a.start_deg, a.span_deg) == (b.start_deg, b.span_deg)
        assert np.abs(a.frame - b.frame).max() < 1e-15
        # the joints (nominal IK) put the nominal tool ball on the circle of its own bar
        p = epson.fk_positions(b.joints_rad)
        assert np.abs(p - b.commanded_points(back.bar_length_mm)).max() < 1e-8
    assert np.allclose(np.linalg.norm(epson.fk_positions(back.circles[2].joints_rad) - CENTRE,
                                      axis=1), 100.0)
    assert "nominal_length_mm: 100" in (tmp_path / "S1-tilt.csv").read_text()


def test_old_files_default_to_one_setup_per_circle(tmp_path, epson):
    camp = Campaign(robot=epson, bar_length_mm=150.0, robot_ref="epson-c4-a901",
                    circles=[CircleTest(name="A", centre_mm=CENTRE,
                                        data=_data(np.arange(0, 360, 45.0)))])
    path = write_campaign(tmp_path / "c.toml", camp)
    text = path.read_text()
    for key in ("setup", "bar_length", "normal", "span_deg", "plane"):
        assert key not in text
    back = read_campaign(path)
    c = back.circles[0]
    assert c.setup == "A" and c.bar_length_mm is None and c.start_deg is None
    assert np.array_equal(c.frame, plane_frame("xy"))


def _write(tmp_path, body):
    (tmp_path / "A.csv").write_text("angle_deg,deviation_mm\n0,0\n120,0\n240,0\n")
    (tmp_path / "B.csv").write_text("angle_deg,deviation_mm\n0,0\n120,0\n240,0\n")
    p = tmp_path / "c.toml"
    p.write_text('robot = "epson-c4-a901"\n[ballbar]\nlength = 150.0\n' + body)
    return p


CIRCLE_A = '[[circle]]\nname = "A"\ncentre = [0.0, 600.0, 300.0]\ndata = "A.csv"\n'
CIRCLE_B = '[[circle]]\nname = "B"\ncentre = [0.0, 650.0, 300.0]\ndata = "B.csv"\n'


@pytest.mark.parametrize("extra_a, extra_b, match", [
    ('setup = "S"\n', 'setup = "S"\n', "share set-up 'S'.*different nominal centres"),
    ('setup = "B"\n', 'setup = "X"\n', "set-up name 'B' of circle 'A' is the name of a circle"),
    ("span_deg = 400.0\nstart_deg = 0.0\n", "", r"span_deg 400 must lie in \(0, 360\]"),
    ("span_deg = 200.0\n", "", "start_deg and span_deg together"),
    ("bar_length = -3.0\n", "", "bar_length must be a positive number"),
    ('plane = "yz"\nnormal = [1.0, 0.0, 0.0]\n', "", "either plane or normal"),
    ("normal = [0.0, 0.0, 0.0]\n", "", "non-zero vector"),
    ("zero_direction = [1.0, 0.0, 0.0]\n", "", "zero_direction needs normal"),
    ("normal = [0.0, 0.0, 1.0]\nzero_direction = [0.0, 0.0, 2.0]\n", "", "parallel"),
    ('setup = ""\n', "", "setup '' must be a non-empty name"),
    ("setpu = \"S\"\n", "", "Did you mean 'setup'"),
])
def test_bad_extended_keys(tmp_path, extra_a, extra_b, match):
    p = _write(tmp_path, CIRCLE_A + extra_a + CIRCLE_B + extra_b)
    with pytest.raises(InputError, match=match):
        read_campaign(p, resolve=False)


def test_observation_blocks_use_each_circles_own_bar_length(epson):
    """A circle run with an extension bar is modelled with its own length (the
    identification reads ||p - c|| - L per circle), the others with the campaign's."""
    from dbbcal.identification.blocks import blocks_from_campaign

    blocks = {b.name: b for b in blocks_from_campaign(_campaign(epson))}
    assert blocks["S1-tilt"].bar_length_mm == 100.0
    assert blocks["S1-xy"].bar_length_mm == 150.0 and blocks["P2"].bar_length_mm == 150.0
