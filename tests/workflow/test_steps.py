"""The workflow steps behind the verbs (calibration_run, compensation_run,
verification_run): what the command line relies on, checked without it."""

from __future__ import annotations

from pathlib import Path

import pytest

import dbbcal
from dbbcal.errors import InputError
from dbbcal.workflow.calibration_run import resolve_joints, without_logged_joints
from dbbcal.workflow.compensation_run import correction_mode
from dbbcal.workflow.judged import measured_classes
from dbbcal.workflow.verification import VerificationInputs
from dbbcal.workflow.verification_run import check_comparable, worse_after

CAMPAIGN = Path(__file__).resolve().parents[1] / "data" / "golden-campaign" / "campaign.toml"


def test_resolve_joints_gives_the_joints_of_campaign_resolved_with_progress():
    camp = without_logged_joints(dbbcal.read_campaign(CAMPAIGN))
    assert all(c.joints_rad is None and c.joints_source == "" for c in camp.circles)
    seen = []
    mine = resolve_joints(camp, lambda label, done, total: seen.append((label, done, total)))
    ref = camp.resolved()
    n = len(camp.circles)
    assert seen == [("inverse kinematics of the circles", k, n) for k in range(1, n + 1)]
    for a, b in zip(mine.circles, ref.circles, strict=True):
        assert a.joints_source == b.joints_source == "ik"
        assert (a.joints_rad == b.joints_rad).all()
    assert resolve_joints(mine) is mine              # nothing left to resolve


def test_correction_mode_from_flags_and_metadata():
    model = dbbcal.load_robot("epson-c4-a901")
    with pytest.raises(InputError, match="exclude each other"):
        correction_mode(model, "m.toml", True, True)
    assert correction_mode(model, "m.toml", True, False) == (True, "--position-only")
    notes = []
    use, why = correction_mode(model, "m.toml", False, False,
                               lambda text, level: notes.append(level))
    assert (use, notes) == (False, ["note"])         # a preset records no observation kinds
    assert "does not record" in why


def test_verification_judgements():
    circles_only = VerificationInputs(circles=[object()])
    with pytest.raises(InputError, match="no circle tests to compare"):
        check_comparable(circles_only, VerificationInputs())
    check_comparable(circles_only, None)

    def judged(re_after_mm: float) -> dict:
        res = {"circles": [{"name": "P1", "re_before_mm": 0.01, "re_after_mm": re_after_mm,
                            "G_before_mm": 0.01, "G_after_mm": 0.005}], "summary": {},
               "interferometer": {"X": {"range_before_mm": 0.03, "range_after_mm": 0.01,
                                        "std_before_mm": 0.01, "std_after_mm": 0.01}}}
        return {**res, "judged": [c.to_json_dict() for c in measured_classes(res)]}

    # the verdict's sentence of each class that got worse (here RE alone: G fell, the
    # line's range fell and its std is unchanged)
    assert worse_after(judged(0.02)) == [
        "RE got worse on 1 of 1 circles; the mean RE of the circles got worse: 10.00 um -> "
        "20.00 um (+100.0 %) (measured)"]
    assert worse_after(judged(0.005)) == []
