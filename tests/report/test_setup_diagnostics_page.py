"""The ranked diagnostics of a calibration: computed per circle and per CCW/CW pair by the
workflow, written to results.json and rendered on each set-up page (the report computes
nothing)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from dbbcal.identification.identify import calibrate_campaign
from dbbcal.workflow.calibration_outcomes import calibration_outcomes

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "epson-30-planes"


def _two_setups(folder: Path) -> Path:
    """The example campaign's first two set-ups (CCW and CW each) in ``folder``."""
    text = (EXAMPLE / "campaign.toml").read_text()
    head, *circles = text.split("[[circle]]")
    keep = [c for c in circles if 'setup = "P01"' in c or 'setup = "P02"' in c]
    for c in keep:
        name = c.split('data = "')[1].split('"')[0]
        shutil.copy(EXAMPLE / name, folder / name)
    path = folder / "campaign.toml"
    path.write_text(head + "".join("[[circle]]" + c for c in keep))
    return path


def test_setup_pages_carry_the_ranked_lists(tmp_path):
    from dbbcal.campaign import read_campaign
    from dbbcal.identification.config import CalibrationConfig
    from dbbcal.report.folders import write_report
    from dbbcal.workflow.calibration_run import JudgedIdentification, calibration_from_judged

    camp = read_campaign(_two_setups(tmp_path))
    res = calibrate_campaign(camp, "lm")
    outcomes = calibration_outcomes(res, camp, workspace=False)
    assert [d.name for d in outcomes.diagnostics] == ["P01", "P02"]
    d = outcomes.diagnostics[0]
    assert sorted(d.runs) == ["P01-ccw", "P01-cw"] and not d.skipped
    (names, pair), = d.pairs
    assert sorted(names) == ["P01-ccw", "P01-cw"]
    # the example cell's lost motion (0.75 arcmin on joint 1) is found, with servo mismatch
    found = {it.key: it for it in pair.found}
    assert found["lost_motion:1"].values[0][1] == pytest.approx(0.75, abs=0.1)
    assert "servo" in found
    write_report(calibration_from_judged(JudgedIdentification(res, outcomes), camp,
                                         CalibrationConfig(method="lm")), tmp_path / "rep")
    data = json.loads((tmp_path / "rep" / "results.json").read_text())
    ranked = data["setups"][0]["diagnostics"]["pairs"][0]["ranked"]
    assert ranked["items"][0]["rms_um"] == pytest.approx(pair.items[0].rms_um)
    html = (tmp_path / "rep" / "report.html").read_text()
    assert html.count("both directions together, as measured") == 2
    assert html.count("this run alone, as measured") == 4
    assert "how it was found" in html and "counted once" in html
