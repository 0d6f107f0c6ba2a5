"""The front door with parameter families (issue 22): ``dbbcal.calibrate`` tries them by
default, ``Calibration.model`` carries the accepted ones, ``dbbcal.compensate`` inverts
them, ``families=()`` gives the geometry alone."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import dbbcal
from dbbcal.identification.config import CalibrationConfig

CAMPAIGN = Path(__file__).parents[1] / "data" / "golden-campaign" / "campaign.toml"


@pytest.fixture(scope="module")
def calibration():
    return dbbcal.calibrate(CAMPAIGN)


def test_families_accepted_and_inverted(calibration):
    cal = calibration
    assert cal.applied
    names = cal.model.family_names
    assert names and "servo" not in names           # a nuisance never joins the model
    # the repr names what the selection accepted, as the command line's held-out line
    assert f"and {'+'.join(cal.result.combination_fit.families)}" in repr(cal)
    q = np.radians([[0.0, -40.0, 10.0, 0.0, 40.0, 90.0], [10.0, -35.0, 15.0, 5.0, 30.0, 90.0]])
    out = dbbcal.compensate(cal, q, position_only=True)
    assert out.ok
    ctx = cal.model.context(q)
    got = cal.model.fk_positions(out.program.q_rad, ctx)
    assert np.abs(got - cal.nominal.fk_positions(q)).max() < 1e-8


def test_geometry_only(calibration):
    geo = dbbcal.calibrate(CAMPAIGN, CalibrationConfig(families=()))
    assert not geo.model.families
    assert "families" not in geo.result.combination_fit.cv
    assert calibration.result.residual_rms_after_mm < geo.result.residual_rms_after_mm


def test_the_model_file_carries_the_accepted_families(calibration, tmp_path):
    """What `dbbcal calibrate` writes: calibrated_robot.toml with a [families.<name>]
    table per accepted family, read back to the same predictions."""
    from dbbcal.compensation.calibrated_robot import read_calibrated

    files = dbbcal.write_report(calibration, tmp_path / "cal")
    back = read_calibrated(files["calibrated_robot.toml"])
    assert back.family_names == calibration.model.family_names
    q = calibration.campaign.circles[0].joints_rad[:20]
    np.testing.assert_allclose(back.fk_positions(q), calibration.model.fk_positions(q),
                               rtol=0, atol=1e-9)


def test_each_familys_values_say_whether_each_term_is_determined(calibration, tmp_path):
    """A family fitted with fewer combinations than terms has effective values (the
    minimum-norm split): results.json, the model file and the API say so, from the
    selection's own record, and the model file reads back with it."""
    from dbbcal.compensation.calibrated_robot import read_calibrated
    from dbbcal.errors import InputError
    from dbbcal.identification.families.spec import family_from_toml

    records = {r["family"]: r for r in calibration.result.combination_fit.cv["families"]
               if r["accepted"]}
    assert records
    for fam in calibration.result.families:
        k = records[fam.name]["combinations_fitted"]
        assert fam.combinations_fitted == k
        assert fam.values_are == ("determined" if k == len(fam.values) else "effective")
        doc = fam.to_toml()
        assert doc["combinations_fitted"] == k and doc["values_are"] == fam.values_are
    calibration.write(tmp_path / "cal")
    model = read_calibrated(tmp_path / "cal" / "calibrated_robot.toml")
    for fam in model.families:
        assert fam.combinations_fitted == records[fam.name]["combinations_fitted"]
    fam = model.families[0]
    for bad in (0, len(fam.values) + 1):
        with pytest.raises(InputError, match="combinations_fitted must be 1"):
            family_from_toml(fam.name, dict(fam.to_toml(), combinations_fitted=bad), 6, "m")


def test_in_sample_residuals_after_are_the_fitted_models_own(calibration):
    """The outcomes' 'after' residuals (the report's histogram, results.json
    residual_rms_by_kind_mm) are those of the model the identification fitted, families
    and the servo's nuisance included: they were the geometry's alone (68 um against the
    fit's 12 um on the example campaign)."""
    assert [f.name for f in calibration.result.families]
    assert np.array_equal(calibration.outcomes.residual_after_mm,
                          calibration.result.residuals_after)
    geo = dbbcal.calibrate(CAMPAIGN, CalibrationConfig(families=()))
    assert np.array_equal(geo.outcomes.residual_after_mm, geo.result.residuals_after)
