"""Issue 9 item 4 with other instruments: the rigid gauge is fixed only along the rigid
directions that position or interferometer data leave free (identification/gauge.py)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from campaign_helpers import campaign_from
from dbbcal.campaign import LineTest
from dbbcal.identification.blocks import blocks_from_campaign
from dbbcal.identification.gauge import best_rigid, free_rigid_directions
from dbbcal.identification.identify import calibrate_campaign
from dbbcal.identification.observations import ObservationModel
from dbbcal.metrology.interferometer import PositioningData

TRUE = {"a2": 0.1, "d4": -0.05, "alpha2": 3e-4, "alpha3": 2e-4, "theta2": 1e-4, "a3": 0.05,
        "d1": 0.3, "alpha1": 2e-4, "theta1": 2e-4}


@pytest.fixture(scope="module")
def true_robot(epson):
    return epson.perturbed(TRUE)


def _lines(camp, true):
    """Lines X and Y through (0, 601, 120) as in the example campaign, read on the true
    robot at the nominal-IK joints of their targets."""
    target = np.linspace(-200.0, 200.0, 9)
    lines = []
    for name, u in (("X", (1.0, 0.0, 0.0)), ("Y", (0.0, 1.0, 0.0))):
        ln = LineTest(name=name, origin_mm=np.array([0.0, 601.0, 120.0]), direction=u,
                      data=PositioningData(target, target, np.ones(9), np.ones(9)))
        ln = replace(camp, circles=[], lines=[ln]).resolved().lines[0]
        p = true.fk_positions(ln.joints_rad)
        meas = (p - ln.origin_mm) @ ln.direction
        lines.append(replace(ln, data=replace(ln.data, measured_mm=meas)))
    return lines


def _readings(res, camp):
    obs = ObservationModel(res.calibrated, blocks_from_campaign(camp))
    return obs.predict(obs.x0(), res.nuisance_values), obs


def test_lines_leave_every_rigid_direction_free(paper_base, true_robot):
    """A line's zero absorbs what a rigid motion does to points on the line (the rotation
    acts as omega . (o x u), a constant): the full gauge applies, as for DBB data alone,
    and the line readings change by less than the bar's accuracy."""
    camp = replace(campaign_from(paper_base, true_robot, "dbb"),
                   lines=_lines(paper_base, true_robot))
    res = calibrate_campaign(camp, families=())   # the geometry's gauge
    g = res.combination_fit.gauge
    assert g["applied"] and g["determined_directions"] == 0
    assert g["readings_change_rms_mm"] < 0.7e-3
    q = res.combination_fit.domain_sampling.q   # the gauge's poses: the domain's sampling
    r, t = best_rigid(res.calibrated.fk_positions(q).T, res.nominal.fk_positions(q).T)
    assert np.abs(r - np.eye(3)).max() < 1e-9 and np.abs(t).max() < 1e-6
    pred, obs = _readings(res, camp)
    e = obs.measured - pred
    assert float(np.sqrt(np.mean(e * e))) == pytest.approx(res.residual_rms_after_mm,
                                                           rel=1e-6)


def test_planar_positions_fix_three_directions_and_keep_them(epson, paper_base, true_robot):
    """xy position circles at one height see the in-plane translations and the rotation
    about z (3 directions); the gauge moves only along the other 3: the xy readings keep
    their fit, and the remaining rigid displacement has no component along the free
    directions (the restricted least-squares optimality)."""
    dbb = campaign_from(paper_base, true_robot, "dbb")
    xy = campaign_from(replace(paper_base, circles=paper_base.circles[:6]), true_robot, "xy")
    xy = [replace(c, name=c.name + "-xy", setup=c.name + "-xy") for c in xy.circles]
    camp = replace(dbb, circles=dbb.circles + xy)
    res = calibrate_campaign(camp, families=())   # the geometry's gauge
    g = res.combination_fit.gauge
    assert g["applied"] and g["determined_directions"] == 3
    # the free directions are those the xy data cannot see: the readings change by far
    # less than the bar's accuracy
    assert g["readings_change_rms_mm"] < 0.07e-3
    obs = ObservationModel(epson, blocks_from_campaign(camp))
    p_n = obs._positions(epson.params)
    p_free = calibrate_campaign(camp, gauge=False,
                                families=()).calibrated.fk_positions(obs.q).T
    p_c = res.calibrated.fk_positions(obs.q).T
    centred = p_n - p_n.mean(axis=1, keepdims=True)
    radius = float(np.sqrt(np.mean(np.sum(centred * centred, axis=0))))
    free, std = free_rigid_directions(obs, p_free, radius)
    assert free.shape == (6, 3)
    # measured: 0.015, 0.042, 0.18 um determined, 610 and 840 um and infinite free
    assert np.sort(std)[2] < 1e-3 and np.sort(std)[3] > 0.5
    # the translation along z is free (planar xy data never see it)
    assert np.linalg.norm(free[5]) == pytest.approx(1.0, abs=1e-6)
    from dbbcal.identification.gauge import _twist_rows

    q_d = res.combination_fit.domain_sampling.q            # the gauge minimises over these poses
    p_n, p_c = epson.fk_positions(q_d).T, res.calibrated.fk_positions(q_d).T
    d = (p_n - p_c).T.reshape(-1)
    grad = free.T @ (_twist_rows(p_c, radius).reshape(-1, 6).T @ d)
    assert np.abs(grad).max() < 1e-9 * float(np.linalg.norm(d)) * np.sqrt(d.size)
    # the rigid displacement left is along the determined directions (the xy data say
    # where the robot is in x, y and about z): the unrestricted fit would remove more
    _, t = best_rigid(p_c, p_n)
    assert np.linalg.norm(t) > 1e-3


def test_full_position_data_fix_the_gauge(paper_base, true_robot):
    """xyz data at several heights determine all six: the gauge changes nothing."""
    dbb = campaign_from(paper_base, true_robot, "dbb")
    pick = [paper_base.circles[i] for i in (0, 9, 20, 29)]
    lifted = [replace(c, centre_mm=c.centre_mm + np.array([0.0, 0.0, dz]), joints_rad=None)
              for c, dz in zip(pick, (0.0, 120.0, -80.0, 60.0), strict=True)]
    xyz = campaign_from(replace(paper_base, circles=lifted).resolved(), true_robot, "xyz")
    xyz = [replace(c, name=c.name + "-xyz", setup=c.name + "-xyz") for c in xyz.circles]
    res = calibrate_campaign(replace(dbb, circles=dbb.circles + xyz))
    g = res.combination_fit.gauge
    assert not g["applied"] and g["determined_directions"] == 6


def _xy_campaign(paper_base, true_robot):
    dbb = campaign_from(paper_base, true_robot, "dbb")
    xy = campaign_from(replace(paper_base, circles=paper_base.circles[:6]), true_robot, "xy")
    xy = [replace(c, name=c.name + "-xy", setup=c.name + "-xy") for c in xy.circles]
    return replace(dbb, circles=dbb.circles + xy)


def test_gauge_uses_the_identifications_max_std(paper_base, true_robot):
    """The gauge counts a rigid direction as determined by the tolerance the
    identification ran with (``max_std_mm``), not by the default: on the planar xy
    campaign the directions the xy data see have standard errors 0.015-0.18 um, the others
    610 and 840 um and infinite. A tolerance of 1 mm makes the two finite weak ones
    determined (5), a tolerance of 0.1 um drops the 0.18 um one (2); any tolerance between
    0.18 um and 610 um (0.02 mm here, 0.05 mm the default) leaves the split of the default
    (3), and DBB data alone leave all six free whatever the tolerance."""
    from dbbcal.identification.gauge import fix_gauge

    camp = _xy_campaign(paper_base, true_robot)
    free_fit = calibrate_campaign(camp, gauge=False, families=())
    obs = ObservationModel(paper_base.robot, blocks_from_campaign(camp))
    full = free_fit.calibrated.params
    nu = free_fit.nuisance_values
    determined = {tol: fix_gauge(obs, full, nu, max_std_mm=tol)[2]["determined_directions"]
                  for tol in (1e-4, 0.02, 0.05, 1.0)}
    assert determined == {1e-4: 2, 0.02: 3, 0.05: 3, 1.0: 5}
    assert fix_gauge(obs, full, nu)[2]["determined_directions"] == 3      # the default
    # threaded through identify: the option reaches the gauge and is recorded
    for tol, n in ((1.0, 5), (0.02, 3)):
        g = calibrate_campaign(camp, max_std_mm=tol, families=()).combination_fit.gauge
        assert g["max_std_mm"] == tol and g["determined_directions"] == n
    # DBB data alone: nothing is determined, at any tolerance
    dbb = campaign_from(paper_base, true_robot, "dbb")
    for tol in (1e-3, 1.0):
        g = calibrate_campaign(dbb, max_std_mm=tol, families=()).combination_fit.gauge
        assert g["applied"] and g["determined_directions"] == 0 and g["max_std_mm"] == tol


def test_gauge_is_fixed_on_a_sampling_of_the_validity_domain(epson, paper_base, true_robot):
    """The gauge's poses are the stated sampling of the validity domain (a 3 x 3 grid of
    the campaign's box, flat in z at one height, with its one tool orientation); over them
    the calibrated model has no rigid displacement against the nominal, and on exact data
    its absolute error against the true robot is not above the nominal's there."""
    camp = campaign_from(paper_base, true_robot, "dbb")
    res = calibrate_campaign(camp)
    g, dom = res.combination_fit.gauge, res.combination_fit.domain
    ds = res.combination_fit.domain_sampling
    assert g["applied"] and g["over"] == "validity domain sampling"
    assert "not determined by these data" in g["note"]
    assert ds.counts == (3, 3, 1) and ds.requested == 9 and 3 <= ds.q.shape[0] <= 9
    lo, hi = (np.array(c) for c in dom.positions_mm)
    p_n = epson.fk_positions(ds.q)
    assert np.all(p_n >= lo - 1e-6) and np.all(p_n <= hi + 1e-6)
    assert np.allclose(ds.rpy_deg, dom.tool_rpy_deg[0])
    r, t = best_rigid(res.calibrated.fk_positions(ds.q).T, p_n.T)
    assert np.abs(r - np.eye(3)).max() < 1e-9 and np.abs(t).max() < 1e-6
    p_true = true_robot.fk_positions(ds.q)
    err = {name: float(np.sqrt(np.mean(np.sum((m.fk_positions(ds.q) - p_true) ** 2,
                                               axis=1))))
           for name, m in (("nominal", epson), ("calibrated", res.calibrated))}
    assert err["calibrated"] <= err["nominal"]
