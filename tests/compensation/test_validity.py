"""Validity domain: what a campaign covered, and the program rows that leave it (and why)."""

from __future__ import annotations

import numpy as np
import pytest

from dbbcal.campaign import circle_joints
from dbbcal.campaign.paper_campaign import PAPER_CENTRES_MM, PAPER_TOOL_RPY_DEG
from dbbcal.compensation.validity import (
    ValidityDomain,
    _outside_hull,
    check_program,
    observation_kinds,
    validity_domain,
)

L = 150.0
Z = float(PAPER_CENTRES_MM[0, 2])


@pytest.fixture(scope="module")
def domain(paper_base):
    return validity_domain(paper_base)


def _circle(epson, centre, rpy_deg=PAPER_TOOL_RPY_DEG, plane="xy", radius=L, n=12, seed=None):
    ang = np.radians(np.arange(n) * 360.0 / n - 90.0)
    return circle_joints(epson, np.asarray(centre, float), radius, ang, np.radians(rpy_deg),
                         plane=plane, seed_rad=seed)


def test_domain_of_the_paper_campaign(domain, paper_base):
    assert [p.plane for p in domain.planes] == ["xy"] and domain.planes[0].circles == 30
    assert domain.planes[0].height_mm == (Z, Z)
    assert domain.tool_rpy_deg == (tuple(PAPER_TOOL_RPY_DEG),)
    assert domain.bar_lengths_mm == (L,)
    pts = np.vstack([c.commanded_points(L)[:, :2] for c in paper_base.circles])
    hull = np.array(domain.planes[0].hull_mm)
    # every commanded point lies inside the (simplified) hull up to its 0.5 mm tolerance
    assert _outside_hull(pts, hull).max() <= 0.5
    assert hull[:, 0].min() == pytest.approx(pts[:, 0].min(), abs=0.5)
    q = np.degrees(np.vstack([c.joints_rad for c in paper_base.circles]))
    assert np.allclose(np.array(domain.joint_range), np.c_[q.min(0), q.max(0)])
    assert "xy planes at z = 120.0 mm" in domain.describe()


def test_plain_dict_round_trip_and_model_metadata(domain, epson, tmp_path):
    doc = domain.to_dict()
    assert ValidityDomain.from_dict(doc) == domain
    model = epson.with_metadata({"validity_domain": doc})
    model.to_toml(tmp_path / "m.toml")
    import dbbcal

    back = dbbcal.load_robot(tmp_path / "m.toml")
    assert ValidityDomain.from_dict(back.metadata["validity_domain"]) == domain


def test_campaign_points_and_circles_between_the_centres_are_inside(domain, paper_base, epson):
    q = np.vstack([c.joints_rad for c in paper_base.circles])
    assert check_program(domain, epson, q) == []
    mid = (PAPER_CENTRES_MM[0] + PAPER_CENTRES_MM[1]) / 2
    assert check_program(domain, epson, _circle(epson, mid)) == []
    # a few mm off the plane is inside (the 10 mm height margin)
    assert check_program(domain, epson, _circle(epson, mid + np.array([0, 0, 6.0]))) == []


def test_circle_above_the_plane_is_outside_by_height(domain, epson):
    q = _circle(epson, PAPER_CENTRES_MM[0] + [0, 0, 100.0])
    out = check_program(domain, epson, q, names=[f"p{i}" for i in range(len(q))])
    assert len(out) == len(q)
    assert all("height: z = 220.0 mm" in s and "z = 120.0 mm (+-10 mm)" in s for s in out)
    assert out[0].startswith("p0: ")


def test_vertical_plane_names_the_plane_orientation(domain, epson):
    centre = PAPER_CENTRES_MM[7] + [0, 0, 150.0]
    q = _circle(epson, centre, plane="zx", radius=100.0, n=16)
    out = check_program(domain, epson, q)
    assert out[0].startswith("program: plane orientation") and "90.0 deg" in out[0]
    assert any("height" in s for s in out[1:])


def test_tilted_tool_is_named(domain, epson):
    q = _circle(epson, PAPER_CENTRES_MM[3], rpy_deg=(180.0, 20.0, 0.0))
    out = check_program(domain, epson, q)
    assert len(out) == len(q)
    assert all("tool tilt: orientation 20.0 deg (tool axis 20.0 deg)" in s for s in out)
    # within the 5 deg tolerance it is inside
    q = _circle(epson, PAPER_CENTRES_MM[3], rpy_deg=(180.0, 3.0, 0.0))
    assert not any("tool tilt" in s for s in check_program(domain, epson, q))


def test_far_in_plane_point_is_outside_by_extent(domain, paper_base, epson):
    from dbbcal.kinematics.circle_paths import tool_poses

    hull = np.array(domain.planes[0].hull_mm)
    y_low = hull[:, 1].min()       # the hull's near edge is flat (y = const) around x = 0
    pose = tool_poses(np.array([[0.0, y_low - 60.0, Z]]), np.radians(PAPER_TOOL_RPY_DEG))
    q = epson.ik(pose, paper_base.circles[0].joints_rad[0])
    (out,) = check_program(domain, epson, q, names=["near base"])
    assert out.startswith("near base: extent: (x, y) = (0.0, ") and "60.0 mm outside" in out
    assert "height" not in out and "tool" not in out


def test_joint_range(domain, epson, paper_base):
    q = paper_base.circles[0].joints_rad[:3].copy()
    q[1, 3] += np.radians(45.0)    # q4 never moved in the campaign (tool straight down)
    out = check_program(domain, epson, q)
    assert any(s.startswith("row 2:") and "joint range: q4 = 45.0 deg" in s for s in out)


def test_outside_hull_distances():
    square = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)
    pts = np.array([[0.5, 0.5], [2.0, 0.5], [-1.0, -1.0], [1.0, 1.0]])
    assert np.allclose(_outside_hull(pts, square), [0, 1, np.sqrt(2), 0])
    seg = np.array([[0, 0], [2, 0]], float)
    assert np.allclose(_outside_hull(np.array([[1.0, 1.0], [3.0, 0.0]]), seg), [1, 1])


@pytest.mark.parametrize("change, needle", [
    (lambda d: d.update(version=2), "version = 2"),
    (lambda d: d["planes"][0].update(plane="xz"), "planes[0].plane = 'xz'"),
    (lambda d: d["planes"][0].update(height_mm=[1.0, float("nan")]), "height_mm[1]"),
    (lambda d: d["planes"][0].update(height_mm=[2.0, 1.0]), "lower above upper"),
    (lambda d: d.update(tool_rpy_deg=[]), "tool_rpy_deg: empty"),
    (lambda d: d.update(extra=1), "unknown key 'extra'"),
    (lambda d: d["margins"].update(height_mm=-1.0), "margins.height_mm = -1.0"),
    (lambda d: d.update(prismatic=[True]), "prismatic"),
])
def test_from_dict_refuses_malformed(domain, change, needle):
    doc = domain.to_dict()
    change(doc)
    with pytest.raises(ValueError) as exc:
        ValidityDomain.from_dict(doc)
    assert needle in str(exc.value)


def test_observation_kinds_of_a_campaign(paper_base):
    from dbbcal.compensation.joint_correction import measures_orientation

    kinds = observation_kinds(paper_base)
    assert kinds == ["dbb"]
    assert measures_orientation(paper_base.robot.with_metadata(
        {"observation_kinds": kinds})) is False
