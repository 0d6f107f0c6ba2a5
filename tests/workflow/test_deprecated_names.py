"""Names renamed for what they say (issue 27) still resolve, with a DeprecationWarning."""

from __future__ import annotations

import pytest

import dbbcal.workflow.calibration_run as calibration_run


@pytest.mark.parametrize(("old", "new"), [
    ("Attempt", "JudgedIdentification"),
    ("attempt_calibration", "identify_and_judge"),
    ("calibration_of", "calibration_from_judged"),
])
def test_old_calibration_run_names_warn_and_resolve(old, new):
    with pytest.warns(DeprecationWarning, match=new):
        obj = getattr(calibration_run, old)
    assert obj is getattr(calibration_run, new)


def test_unknown_names_still_raise():
    with pytest.raises(AttributeError, match="no_such_name"):
        calibration_run.no_such_name  # noqa: B018


def test_calibration_result_trust_is_combination_fit():
    from dbbcal.identification.result import CalibrationResult

    prop = CalibrationResult.trust
    assert isinstance(prop, property)

    class _R:
        combination_fit = object()

    with pytest.warns(DeprecationWarning, match="combination_fit"):
        assert prop.fget(_R()) is _R.combination_fit
