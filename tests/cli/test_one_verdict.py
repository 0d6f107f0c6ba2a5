"""One verdict, everywhere (issue 23, items 1 and 2), on one virtual cell end to end:
calibrate, compensate, measure again, verify against the calibration's prediction.

Each test answers one measurement of the issue on the code it was filed against:
``calibrate`` exited 0 while its report said "G got worse on 29 of 30 CW circles" and the
API's ``cal.worse`` was False with ``cal.warnings == ()``; nothing compared the
prediction with the measurement; ISO 9283 poses got worse without comment; a reduction
read "+49.6 %" in one place and "-56.4 %" in the next.
"""

from __future__ import annotations

import html
import json
import re
import shutil
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from click.testing import CliRunner

import dbbcal
from dbbcal.cli import main
from dbbcal.workflow.verdict import CHANGE_SIGN_NOTE, format_change

pytestmark = pytest.mark.xdist_group("tests-one_verdict")
"""One xdist worker: the cell fixture is built once."""

VERDICTS = {"as predicted", "did not deliver", "better than predicted"}


def _runner() -> CliRunner:
    try:                                   # click < 8.2 mixes stderr into stdout by default
        return CliRunner(mix_stderr=False)
    except TypeError:
        return CliRunner()


def invoke(*args):
    return _runner().invoke(main, [str(a) for a in args])


def _program(path: Path) -> Path:
    """12 joint targets on a 100 mm circle inside P01's circle, tool down."""
    from dbbcal.campaign import circle_joints

    nom = dbbcal.load_robot("epson-c4-a901")
    ang = np.radians(np.arange(0.0, 360.0, 30.0))
    q = np.degrees(circle_joints(nom, [35.0, 571.0, 120.0], 100.0, ang,
                                 np.radians([180.0, 0.0, 0.0])))
    path.write_text("name,q1,q2,q3,q4,q5,q6\n" + "".join(
        f"W{k + 1}," + ",".join(f"{v:.6f}" for v in row) + "\n" for k, row in enumerate(q)))
    return path


@pytest.fixture(scope="module")
def cell(tmp_path_factory):
    """A virtual cell (six planes, both directions, two interferometer lines), its
    calibration (--json), the circles measured again with the calibrated model, and a
    12-pose program measured by a tracker before and after compensation."""
    base = tmp_path_factory.mktemp("one-verdict")
    vc, cal = base / "vc", base / "cal"
    r = invoke("simulate", "campaign", "--out", vc, "--seed", "12", "--planes",
               "1,6,11,16,21,30", "--samples", "36", "--quiet")
    assert r.exit_code == 0, r.output
    # the geometry only: with the parameter families this cell's calibration no longer
    # makes any circle's G worse (the selection of issue 20 chooses the geometry again
    # given the accepted families), and these tests need a worse figure to judge
    calibrate = invoke("calibrate", vc / "campaign.toml", "--out", cal, "--json",
                       "--families", "none")
    r = invoke("simulate", "measure", "--robot-from", vc, "--model",
               cal / "calibrated_robot.toml", "--out", base / "after", "--quiet")
    assert r.exit_code == 0, r.output
    prog = _program(base / "weld_path.csv")
    r = invoke("compensate", "--model", cal / "calibrated_robot.toml", "--program", prog,
               "--out", base / "weld_corrected.csv", "--quiet")
    assert r.exit_code == 0, r.output
    for src, out, extra in ((prog, "weld_before.csv", ()),
                            (base / "weld_corrected.csv", "weld_after.csv",
                             ("--commanded-by", cal / "calibrated_robot.toml"))):
        r = invoke("simulate", "measure", "--robot-from", vc, "--program", src, "--out",
                   base / out, *extra, "--quiet")
        assert r.exit_code == 0, r.output
    verify = invoke("verify", base / "after" / "campaign.toml", base / "weld_after.csv",
                    "--before", vc / "campaign.toml", "--before", base / "weld_before.csv",
                    "--calibration", cal, "--json")
    return SimpleNamespace(base=base, vc=vc, cal=cal, calibrate=calibrate, verify=verify)


@pytest.mark.slow
def test_calibrate_exit_code_status_api_report_and_stderr_say_one_thing(cell):
    """It exited 0 and wrote the model while the report said G got worse; the API's
    ``worse`` was False and ``warnings`` empty."""
    r = cell.calibrate
    res = json.loads((cell.cal / "results.json").read_text())
    st = res["status"]
    assert json.loads(r.stdout) == res
    assert r.exit_code == st["exit_code"] == 0 and st["state"] == "calibrated"
    assert (cell.cal / "calibrated_robot.toml").is_file()
    assert any(w.startswith("G got worse on") for w in st["warnings"])
    api = dbbcal.calibrate(cell.vc / "campaign.toml", dbbcal.CalibrationConfig(families=()))
    assert list(api.warnings) == st["warnings"] and api.state == st["state"]
    assert api.worse and api.applied and api.refused == ""
    assert [c.sentence() for c in api.verdict.worse] == [w["warning"] for w in st["worse"]]
    report = html.unescape((cell.cal / "report.html").read_text())
    for w in st["warnings"]:
        assert f"warning: {w}" in r.stderr
        assert w in report
    assert st["verdict"] in report                     # the verdict's line heads the report
    assert res["headline"]["worse_first"] == [w["warning"] for w in st["worse"]]


@pytest.mark.slow
def test_strict_refuses_alike_in_the_exit_code_the_api_and_the_folder(cell, tmp_path):
    out = tmp_path / "strict"
    r = invoke("calibrate", cell.vc / "campaign.toml", "--out", out, "--strict", "--quiet",
               "--families", "none")
    st = json.loads((out / "results.json").read_text())["status"]
    assert r.exit_code == st["exit_code"] == 1 and st["state"] == "refused"
    assert not (out / "calibrated_robot.toml").exists()
    api = dbbcal.calibrate(cell.vc / "campaign.toml",
                           dbbcal.CalibrationConfig(strict=True, families=()))
    assert not api.applied and api.state == "refused" and api.refused == st["why_no_model"]
    # a folder that wrote no model is bad input for verify --calibration (exit 2)
    r = invoke("verify", cell.base / "after" / "campaign.toml", "--before",
               cell.vc / "campaign.toml", "--calibration", out)
    assert r.exit_code == 2 and "state is 'refused'" in r.output
    assert "Traceback" not in r.output


@pytest.mark.slow
def test_verify_compares_every_item_with_its_prediction(cell):
    """calibrate predicted RE after 158.5 um, verify measured 321.5 um, and nothing
    compared the two: now every item carries its prediction, the prediction's standard
    uncertainty and a verdict, per item and overall."""
    from dbbcal.workflow.prediction import FigurePrediction, judge_prediction
    from dbbcal.workflow.verify_prediction import ORDER

    r = cell.verify
    assert r.exit_code == 0, r.output                  # exit 1 only with --fail-if-worse
    out = json.loads(r.stdout)
    assert out["verdict"] in VERDICTS and out["calibration"] == str(cell.cal)
    assert len(out["circles"]) == 12
    for c in out["circles"]:
        verdicts = []
        for fig in ("re", "G"):
            assert c[f"{fig}_predicted_std_mm"] > 0
            pred = FigurePrediction(c[f"{fig}_predicted_mm"], c[f"{fig}_predicted_std_mm"],
                                    0.0, 0.0)
            verdicts.append(judge_prediction(c[f"{fig}_after_mm"], pred)[0])
        assert c["verdict"] == min(verdicts, key=ORDER.__getitem__)   # the worst figure's
        assert "held out" in c["prediction_source"]    # the calibration's own, held out
    s = out["summary"]
    assert s["re_mean_predicted_mm"] > 0 and s["re_mean_predicted_std_mm"] > 0
    assert s["re_mean_verdict"] in VERDICTS
    for e in out["interferometer"].values():
        assert e["range_predicted_std_mm"] > 0 and e["verdict"] in VERDICTS
    (poses,) = out["poses"].values()
    assert all(p["AP_predicted_std_mm"] > 0 and p["verdict"] in VERDICTS
               for p in poses["poses"])
    # the report says the same, and --fail-if-worse turns a worse or undelivered result
    # into exit 1
    worse = bool(out["warnings"])
    r = invoke("verify", cell.base / "after" / "campaign.toml", "--before",
               cell.vc / "campaign.toml", "--calibration", cell.cal, "--fail-if-worse",
               "--quiet")
    assert r.exit_code == (1 if worse else 0)


@pytest.mark.slow
def test_poses_that_got_worse_are_a_warning(cell):
    """ISO 9283 AP stayed about 1 mm with 5 of 12 poses worse, without comment."""
    out = json.loads(cell.verify.stdout)
    (name, poses), = out["poses"].items()
    worse = [p["pose"] for p in poses["poses"] if p["AP_after_mm"] > p["AP_before_mm"]]
    assert 0 < len(worse) < 12
    sentence = f"AP got worse on {len(worse)} of 12 poses of {name}"
    assert any(w.startswith(sentence) for w in out["warnings"])
    assert f"warning: {sentence}" in cell.verify.stderr


@pytest.mark.slow
def test_changes_are_signed_one_way_in_the_repr_the_rows_and_the_summary(cell):
    """The same result read "+49.6 %" in Verification's repr and "-56.4 %" per circle."""
    ver = dbbcal.verify(cell.base / "after" / "campaign.toml", cell.vc / "campaign.toml")
    s = ver.results["summary"]
    assert s["change_pct"] == pytest.approx(
        100 * (s["re_mean_after_mm"] / s["re_mean_before_mm"] - 1))
    assert s["change_pct"] < 0 and ver.change_pct == s["change_pct"]
    assert format_change(s["change_pct"]) in repr(ver) and len(repr(ver)) < 300
    for c in ver.circles:
        assert c["change_pct"] == pytest.approx(100 * (c["re_after_mm"] / c["re_before_mm"]
                                                       - 1))
    with pytest.warns(DeprecationWarning, match="change_pct"):
        assert ver.improvement_pct == pytest.approx(-s["change_pct"])
    text = invoke("verify", cell.base / "after" / "campaign.toml", "--before",
                  cell.vc / "campaign.toml").stdout
    assert text.count(CHANGE_SIGN_NOTE) == 1
    assert f"change of the mean {format_change(s['change_pct'])}" in text
    assert not re.search(r"(--|\+-|-\+)\d[\d.]* ?%", text)
    assert "improvement" not in text


@pytest.mark.slow
def test_the_calibration_report_labels_every_after_as_a_prediction(cell):
    page = (cell.cal / "report.html").read_text()
    text = html.unescape(re.sub(r"\s+", " ", re.sub(r"<[^>]+>", " ", page)))
    labels = re.findall(r"\b(?:RE|G|H)\b after[^.;]{0,12}", text)
    assert labels and all("predicted" in x for x in labels), labels


@pytest.mark.slow
def test_a_folder_without_its_model_files_is_bad_input(cell, tmp_path):
    broken = tmp_path / "cal"
    shutil.copytree(cell.cal, broken)
    (broken / "nominal_robot.toml").unlink()
    r = invoke("verify", cell.base / "after" / "campaign.toml", "--before",
               cell.vc / "campaign.toml", "--calibration", broken)
    assert r.exit_code == 2 and "nominal_robot.toml" in r.output
