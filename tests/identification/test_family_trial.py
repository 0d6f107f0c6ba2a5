"""The family trial of the default fit (issue 22), within the selection's cross-validation:
a family the data carry is accepted and its values recovered with standard errors that
cover them; a campaign whose families are all refused gives the geometric result; the
record in results.json."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from dbbcal.identification.blocks import blocks_from_campaign
from dbbcal.identification.families.spec import LostMotionFamily
from dbbcal.identification.identify import calibrate_campaign
from dbbcal.metrology.circle_io import CircleData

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
