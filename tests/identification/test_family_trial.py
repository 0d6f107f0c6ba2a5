"""The family trial of the default fit (issue 22), within the selection's cross-validation:
a family the data carry is accepted and its values recovered with standard errors that
cover them; a campaign whose families are all refused gives the geometric result; the
record in results.json."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

import dbbcal
from dbbcal.identification import default_fit
from dbbcal.identification.blocks import blocks_from_campaign
from dbbcal.identification.families.spec import LostMotionFamily
from dbbcal.identification.families.trial import tool_axis_tilt_deg
from dbbcal.identification.identify import calibrate_campaign
from dbbcal.metrology.circle_io import CircleData
from dbbcal.simulate.effects import default_effects
from dbbcal.simulate.poses import PoseCellConfig, write_virtual_pose_campaign

ERRORS = {"theta2": 3e-4, "a2": 0.1, "alpha3": -2e-4, "d4": 0.15, "theta5": 2e-4}
WIDTHS_URAD = np.array([220.0, 180.0, 250.0])
LOST = LostMotionFamily(joints=(1, 2, 3), transition_rad=2.9e-4)


def _campaign(base, epson, with_lost_motion: bool, seed: int):
    """The base campaign's joints, read on a robot with geometric errors (and the lost
    motion of LOST), 0.5 um of reading noise."""
    true = epson.perturbed(ERRORS)
    rng = np.random.default_rng(seed)
    circles = []
    for c, b in zip(base.circles, blocks_from_campaign(base), strict=True):
        q = c.joints_rad
        if with_lost_motion:
            q = q + LOST.basis(epson, q, b.context) @ WIDTHS_URAD
        p = true.fk_positions(q)
        dev = np.linalg.norm(p - c.centre_mm, axis=1) - base.bar_length_mm
        dev = dev + rng.normal(0.0, 5e-4, dev.shape)
        circles.append(replace(c, data=CircleData(angle_deg=c.data.angle_deg,
                                                  deviation_mm=dev,
                                                  joints_deg=c.data.joints_deg)))
    return replace(base, circles=circles)


def test_lost_motion_accepted_and_recovered(paper_base, epson):
    camp = _campaign(paper_base, epson, True, 1)
    res = calibrate_campaign(camp, families=("lost_motion",))
    trials = res.combination_fit.cv["families"]
    assert res.combination_fit.families == ["lost_motion"], trials[0]["reason"]
    t = trials[0]
    assert t["accepted"] and t["cv_rms_with_mm"] < 0.5 * t["cv_rms_without_mm"]
    assert t["cv_mse_gain_mm2"] > t["se_of_difference_mm2"]
    _assert_nested_rule(t)
    # the same folds as the geometry's candidates
    assert res.combination_fit.cv["folds"]["count"] >= 8
    fam = {f.name: f for f in res.families}["lost_motion"]
    # joint 1's flank is its own on these circles: its width is determined and recovered;
    # joints 2 and 3 move together on planes of one height (their flanks change together),
    # so only their combination is fitted (the free part held at zero, as for the
    # geometry)
    i = list(fam.spec.names).index("lost_motion:j1")
    assert abs(fam.values[i] - WIDTHS_URAD[0]) < max(4 * fam.std[i], 0.02 * WIDTHS_URAD[0])
    doc = json.loads(json.dumps(res.to_json_dict()))
    assert doc["trust"]["families"] == ["lost_motion"]
    assert doc["trust"]["cross_validation"]["families"][0]["family"] == "lost_motion"
    assert "lost_motion" in doc["families"] and doc["families"]["lost_motion"]["in_model"]
    # the geometry fitted with the family is better than the geometric fit of the same data
    geo = calibrate_campaign(camp, families=())
    assert res.residual_rms_after_mm < 0.5 * geo.residual_rms_after_mm


def _assert_nested_rule(t):
    """A family's candidates (0: without it; the nested counts, or the block's alone)
    judged by the geometry's rule: the count fitted is the smallest within one standard
    error of the lowest."""
    ks, cv, within = (t["candidates_combinations"], t["cv_rms_by_combinations_mm"],
                      t["within_one_se_of_best"])
    nested = t["candidates"] == "nested"
    assert ks == (list(range(t["combinations"] + 1)) if nested else [0, t["combinations"]])
    assert len(cv) == len(within) == len(ks) and within[int(np.argmin(cv))]
    assert t["combinations_fitted"] == ks[within.index(True)]
    assert t["accepted"] == (t["combinations_fitted"] > 0)
    if t["accepted"]:
        assert t["cv_rms_with_mm"] == cv[within.index(True)]


def test_tool_axis_tilt(paper_base, epson):
    """The paper's planes at one tool orientation tilt the tool axis by nothing; a wrist
    joint turned by 20 deg tilts it by 20 deg."""
    q = np.vstack([c.joints_rad for c in paper_base.circles])
    assert tool_axis_tilt_deg(epson, q) < 1e-6
    q2 = np.vstack([q[:1], q[:1] + np.radians([0, 0, 0, 0, 20.0, 0])])
    assert tool_axis_tilt_deg(epson, q2) == pytest.approx(20.0, abs=1e-9)
    assert tool_axis_tilt_deg(epson, q) < default_fit.NESTED_MIN_TILT_DEG < 20.0


def test_one_orientation_judges_the_block_within_the_tolerance(paper_base, epson,
                                                                 monkeypatch):
    """The paper's planes hold one tool orientation: the family is one block, its leading
    combinations within ``max_std_mm`` (step 1a); with the tilt threshold at 0 deg the
    same campaign's family is judged as nested candidates (step 1b), every combination
    whatever its standard error, and the rule takes the smallest within one standard
    error of the lowest."""
    camp = _campaign(paper_base, epson, True, 1)
    tol = 0.002                      # below the family's standard errors (4-64 um here)
    t = calibrate_campaign(camp, families=("lost_motion",),
                           max_std_mm=tol).combination_fit.cv["families"][0]
    assert t["candidates"] == "block" and t["combinations_within_max_std"] == 0
    assert not t["accepted"] and t["combinations"] == 0
    monkeypatch.setattr(default_fit, "NESTED_MIN_TILT_DEG", 0.0)
    res = calibrate_campaign(camp, families=("lost_motion",), max_std_mm=tol)
    t = res.combination_fit.cv["families"][0]
    assert t["candidates"] == "nested" and t["combinations"] >= 1
    assert t["accepted"] and res.combination_fit.families == ["lost_motion"], t["reason"]
    _assert_nested_rule(t)


def test_a_tracker_campaign_of_a_bending_arm_gets_the_compliance(tmp_path):
    """Poses over the joint space (many tool orientations) of an arm that bends under
    gravity, 10 um tracker noise: every combination of the compliance has a standard
    error above the 50-um tolerance at the noise of the geometric fit's residual, and
    the nested candidates still give it; the held-out error falls far below the
    geometry's."""
    cfg = PoseCellConfig(seed=5, n_poses=40, stations=1, noise_mm=0.01,
                         effects=default_effects().only("compliance"))
    write_virtual_pose_campaign(tmp_path / "c", cfg)
    camp = dbbcal.read_campaign(tmp_path / "c" / "campaign.toml")
    res = calibrate_campaign(camp)
    cv = res.combination_fit.cv
    t = next(r for r in cv["families"] if r["family"] == "compliance")
    assert t["candidates"] == "nested" and t["combinations_within_max_std"] == 0
    assert t["accepted"] and "compliance" in res.combination_fit.families, t["reason"]
    _assert_nested_rule(t)
    geo = calibrate_campaign(camp, families=()).combination_fit.cv["held_out_rms_mm"]
    assert cv["held_out_rms_mm"]["after"] < 0.2 * geo["after"]


def test_refused_families_leave_the_geometric_result(paper_base, epson):
    camp = _campaign(paper_base, epson, False, 2)
    geo = calibrate_campaign(camp, families=())
    fam = calibrate_campaign(camp, families=("lost_motion", "compliance"))
    assert fam.combination_fit.families == []
    assert not fam.families
    a, b = geo.to_json_dict(), fam.to_json_dict()
    trials = b["trust"]["cross_validation"].pop("families")
    assert {t["family"] for t in trials} == {"lost_motion", "compliance"}
    assert not any(t["accepted"] for t in trials)
    # the geometric parameters and every figure of the result: the same fit, to rounding
    # (the trial's model carries the families' columns at zero)
    assert a["params"].keys() == b["params"].keys()
    assert fam.param_names == geo.param_names
    np.testing.assert_allclose(fam.calibrated.params, geo.calibrated.params, rtol=0,
                               atol=1e-12)
    assert fam.residual_rms_after_mm == pytest.approx(geo.residual_rms_after_mm, rel=1e-9)
    assert a["trust"]["fitted_combinations"] == b["trust"]["fitted_combinations"]


@pytest.mark.parametrize("rule", ["columns"])
def test_other_rules_fit_without_families(paper_base, epson, rule):
    camp = _campaign(paper_base, epson, True, 3)
    res = calibrate_campaign(camp, rule=rule)
    assert res.combination_fit is None and not res.families
