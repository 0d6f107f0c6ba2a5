"""The calibration report builder: its residuals agree with the solver's, its predicted
circles follow the stated rule, and the folder holds every file."""

from __future__ import annotations

import json

import numpy as np
import pytest

import dbbcal
from dbbcal.campaign.paper_campaign import PAPER_CENTRES_MM, paper_campaign, paper_error_deltas
from dbbcal.identification.identify import calibrate_campaign
from dbbcal.report import calibration_report as CR
from dbbcal.workflow import outcomes as W
from dbbcal.workflow import plausibility as P
from dbbcal.workflow.calibration_outcomes import calibration_outcomes

IDX = [0, 7, 14, 22, 29]


def _campaign(kind="dbb", samples=48, seed=3):
    nom = dbbcal.load_robot("epson-c4-a901")
    true = nom.perturbed(paper_error_deltas(nom, "A1-2", "deg"))
    rng = np.random.default_rng(seed)
    off = rng.normal(scale=0.05, size=(len(IDX), 3)) * [1, 1, 0] if kind == "dbb" else None
    return paper_campaign(samples=samples, kind=kind, true_robot=true,
                          centres_mm=PAPER_CENTRES_MM[IDX], centre_offsets_mm=off)


@pytest.fixture(scope="module")
def dbb_result():
    camp = _campaign()
    return camp, calibrate_campaign(camp, "lm")


def test_residuals_agree_with_the_solver(dbb_result):
    camp, res = dbb_result
    nuis, offset = W.identified_setup(res)
    outcomes, r_before, r_after = W.circle_outcomes(camp, res.calibrated, nuis, offset)
    assert np.allclose(r_after, res.residuals_after, atol=1e-12)
    assert np.sqrt(np.mean(r_before**2)) == pytest.approx(res.residual_rms_before_mm, rel=1e-12)
    for o, c in zip(outcomes, camp.circles, strict=True):
        # before: the measured profile; after: bar length + residual after (circle about
        # the identified centre ball)
        assert np.array_equal(o.radius_before_mm, camp.bar_length_mm + c.data.deviation_mm)
        assert np.allclose(o.radius_after_mm, camp.bar_length_mm + o.residual_after_mm)
        assert o.re_before_mm == pytest.approx(np.ptp(c.data.deviation_mm))
        assert o.g_before_mm <= o.re_before_mm + 1e-12


def test_xy_outcomes_use_commanded_point_plus_residual():
    camp = _campaign(kind="xy")
    res = calibrate_campaign(camp, "lm")
    nuis, offset = W.identified_setup(res)
    assert nuis == {} and offset == 0.0
    outcomes, _, _ = W.circle_outcomes(camp, res.calibrated, nuis)
    o, c = outcomes[0], camp.circles[0]
    cmd = c.commanded_points(camp.bar_length_mm)
    e = o.residual_after_mm.reshape(2, -1).T
    want = np.hypot(*(cmd[:, :2] + e - c.centre_mm[:2]).T)
    assert np.allclose(o.radius_after_mm, want)
    assert o.identified_centre_mm is None


def test_param_table_and_convergence_series(dbb_result):
    _, res = dbb_result
    pt = W.param_table(res)
    assert pt["names"] == res.param_names
    assert [s is None for s in pt["std"]] == [not f for f in res.fitted]
    norms, acc = W.convergence_series(res)
    m = res.residuals_after.size
    assert norms[0] == pytest.approx(res.residual_rms_before_mm * np.sqrt(m), rel=1e-12)
    assert norms[-1] == pytest.approx(np.linalg.norm(res.residuals_after), rel=1e-9)
    assert len(norms) == len(acc)


def test_results_json_is_strict_json():
    text = CR.results_json_text({"a": float("nan"), "b": np.float64(1.5), "c": [np.inf],
                                 "d": np.array([1, 2]), "e": np.bool_(True)})
    assert json.loads(text) == {"a": None, "b": 1.5, "c": [None], "d": [1, 2], "e": True}


def _calibration(res, camp, warnings=None):
    from dbbcal.identification.config import CalibrationConfig
    from dbbcal.workflow.calibration_run import JudgedIdentification, calibration_from_judged

    outcomes = calibration_outcomes(res, camp, plausibility=warnings)
    return calibration_from_judged(JudgedIdentification(res, outcomes), camp,
                                   CalibrationConfig(method=res.method))


def test_report_folder(dbb_result, tmp_path):
    from dbbcal.report.folders import write_report

    camp, res = dbb_result
    out = tmp_path / "rep"
    cal = _calibration(res, camp)
    written = write_report(cal, out, extra={"options": {"x": 1}})
    data = json.loads((out / "results.json").read_text())
    assert data["options"] == {"x": 1} and data["status"]["converged"] is True
    assert dbbcal.load_robot(out / "nominal_robot.toml") == camp.robot
    # the written model is the identified one in exact degrees (provenance.degree_exact)
    got = dbbcal.load_robot(out / "calibrated_robot.toml")
    assert np.allclose(got.params, res.calibrated.params, rtol=0, atol=1e-12)
    assert set(data["summary"]) >= {"re_mean_before_mm", "re_mean_after_predicted_mm"}
    assert all(p.exists() for p in written.values())
    assert sorted(data["files"]) == sorted(written)
    with pytest.raises(dbbcal.InputError, match=str(out.name)):
        write_report(cal, out)


def test_report_folder_follows_the_run_folder_rules(dbb_result, tmp_path):
    """dbbcal.write_report writes all or nothing under the command line's --force rule:
    it replaces only its own earlier run of the same verb, never a user's folder."""
    from dbbcal.report.folders import write_report
    from dbbcal.run_folder import check_run_folder, read_manifest

    camp, res = dbb_result
    cal = _calibration(res, camp)
    out = tmp_path / "rep"
    write_report(cal, out)
    first = read_manifest(out)
    assert first["verb"] == "calibrate" and check_run_folder(out) == []
    write_report(cal, out, force=True)             # its own run: replaced
    assert read_manifest(out)["run_id"] != first["run_id"]
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "results.json").write_text("my notes")
    with pytest.raises(dbbcal.InputError, match="mine"):
        write_report(cal, mine, force=True)        # a user's own folder: refused
    assert (mine / "results.json").read_text() == "my notes"
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(".")) == []


def test_report_renders_only(dbb_result, tmp_path):
    """The report writes report.html and figures, no data file; the data files are the
    result's ``write`` (no report)."""
    from dbbcal.workflow.calibration_files import calibration_results

    camp, res = dbb_result
    outcomes = calibration_outcomes(res, camp)
    CR.write_calibration_report(tmp_path / "r", res, camp, outcomes=outcomes,
                                results=calibration_results(res, outcomes))
    names = sorted(p.name for p in (tmp_path / "r").iterdir())
    assert names == ["figures", "report.html"]
    _calibration(res, camp).write(tmp_path / "d")
    names = sorted(p.name for p in (tmp_path / "d").iterdir())
    assert "report.html" not in names and "figures" not in names
    assert {"results.json", "calibrated_robot.toml", "nominal_robot.toml"} <= set(names)


def test_failure_report(tmp_path):
    from dbbcal.report.folders import write_failure_folder

    camp = _campaign(samples=12)
    out = tmp_path / "fail"
    write_failure_folder(out, camp, "nothing is identifiable (test)")
    data = json.loads((out / "results.json").read_text())
    st = data["status"]
    assert (st["ok"], st["converged"], st["message"], st["state"], st["exit_code"]) == (
        False, False, "nothing is identifiable (test)", "failed", 1)
    assert "nothing is identifiable (test)" in (out / "report.html").read_text()
    assert not (out / "calibrated_robot.toml").exists()


def test_plausibility_warnings(dbb_result):
    from dataclasses import replace

    camp, res = dbb_result
    assert P.plausibility_warnings(res, camp) == []
    k = res.param_names.index("d6")
    vals = res.identified_values.copy()
    vals[k] += 6.0  # beyond the 5 mm of a plausible length error
    w = P.plausibility_warnings(replace(res, identified_values=vals), camp)
    assert len(w) == 1 and "d6 +6" in w[0] and "degenerate" in w[0]
    j = res.param_names.index("alpha2")
    vals = res.identified_values.copy()
    vals[j] += np.radians(0.9)  # within 1 deg: no warning
    assert P.plausibility_warnings(replace(res, identified_values=vals), camp) == []
    nuis = res.nuisance_values.copy()
    nuis[res.nuisance_names.index(f"{camp.circles[1].name}:cz")] -= 400.0
    w = P.plausibility_warnings(replace(res, nuisance_values=nuis), camp)
    assert len(w) == 1 and camp.circles[1].name in w[0]
    # a fit that made the residuals worse is the verdict's (a refusing class), not a
    # plausibility warning
    worse = replace(res, residual_rms_after_mm=1.0)
    assert P.plausibility_warnings(worse, camp) == []
    v = calibration_outcomes(worse, camp, workspace=False).verdict
    assert v.state == "refused" and "made the residual RMS worse" in v.refusal
    assert any("residual RMS" in w for w in v.warnings)


def test_warnings_shown_in_report(dbb_result, tmp_path):
    camp, res = dbb_result
    from dbbcal.report.folders import write_report

    write_report(_calibration(res, camp, warnings=["look <here>"]), tmp_path / "w")
    assert "look &lt;here&gt;" in (tmp_path / "w" / "report.html").read_text()
    data = json.loads((tmp_path / "w" / "results.json").read_text())
    assert data["status"]["warnings"] == ["look <here>"]
