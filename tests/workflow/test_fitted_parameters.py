"""Parameters as fitted (issue 23, item 3), on the golden campaign, where the issue's
findings reproduce: 5 combinations fitted while 19 parameters read "fitted"; d1 moved by
1.3e-12 mm with a standard error of 9.6e-14 mm, "significant", though nothing moves it;
theta6 "changed" by -2.2e-20 rad; a3 and a4 both -237.557 um; the centre balls' z moved
although cz is held."""

from __future__ import annotations

import html
import json
import re
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

import dbbcal
from dbbcal.cli import main
from dbbcal.workflow.fitted_parameters import NUMERICAL_NOISE_MM, ParameterEstimate

pytestmark = pytest.mark.xdist_group("tests-fitted_parameters")
"""One xdist worker: the calibration fixture is built once."""

CAMPAIGN = Path(__file__).resolve().parents[1] / "data" / "golden-campaign" / "campaign.toml"


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("fitted") / "cal"
    r = CliRunner().invoke(main, ["calibrate", str(CAMPAIGN), "--out", str(out)])
    assert r.exit_code == 0, r.output
    cal = dbbcal.calibrate(CAMPAIGN)
    res = json.loads((out / "results.json").read_text())
    page = (out / "report.html").read_text()
    text = html.unescape(re.sub(r"\s+", " ", re.sub(r"<[^>]+>", " ", page)))
    return cal, res, page, text, r.output


def _row(page: str, first_cell: str, cells: int) -> list[str]:
    """The other cells of the report's table row whose first cell is ``first_cell`` and
    that has ``cells`` cells in all."""
    for m in re.finditer(rf"<tr><td>{re.escape(first_cell)}</td>(.*?)</tr>", page):
        row = [html.unescape(c) for c in re.findall(r"<td>(.*?)</td>", m.group(1))]
        if len(row) + 1 == cells:
            return row
    raise AssertionError(f"no row {first_cell!r} of {cells} cells")


def test_the_fitted_combinations_are_listed_not_the_parameters_as_fitted(run):
    cal, res, page, text, _ = run
    k = res["trust"]["fitted_combinations"]
    assert k == 5 and len(cal.combinations) == k
    assert len(res["fitted_parameters"]["combinations"]) == k
    statuses = {p["status"] for p in res["params"].values()}
    assert "fitted" not in statuses and statuses <= {"effective", "not determined", "held",
                                                     "placement"}
    assert f"Fitted combinations ({k})" in text
    for c in cal.combinations:
        assert c.std_mm is not None and c.std_mm > 0
        assert c.determined == (abs(c.value_mm) > 2 * c.std_mm)
        row = _row(page, str(c.index), 5)
        assert row[0] == f"{1e3 * c.value_mm:+.2f}" and c.meaning == row[3]
        # what it does physically: its leading parameters and the tool displacement
        assert max(c.loadings, key=lambda n: abs(c.loadings[n])) in c.meaning
        d = c.displacement
        assert d["radial"] ** 2 + d["tangential"] ** 2 + d["vertical"] ** 2 == pytest.approx(
            d["rms"] ** 2, rel=1e-12)
    # value and loadings read as results.json trust.combinations (one sign convention)
    for c, t in zip(cal.combinations, res["trust"]["combinations"], strict=False):
        assert c.value_mm == pytest.approx(t["value_mm"], rel=1e-12)
        assert c.loadings == pytest.approx({n: t["loadings"][n] for n in c.loadings})
    # the implied changes are labelled effective, in the report and the API
    assert "effective" in text and "minimum-norm split" in text
    assert cal.fitted.change("a3").status == cal.fitted.change("a4").status == "effective"


def test_a_combinations_tool_displacement_is_the_models_own(run):
    """The displacement per mm of combination 1 equals what the nominal model's forward
    kinematics moves the tool by (central difference of the parameter change)."""
    cal, *_ = run
    from dbbcal.workflow.fitted_parameters import POSE_STRIDE

    c = cal.combinations[0]
    nom = cal.nominal
    dx = np.zeros(nom.params.size)
    for n, w in c.loadings.items():
        dx[nom.param_index[n]] = w
    circles = cal.campaign.resolved().circles
    q = np.vstack([np.asarray(x.joints_rad)[::POSE_STRIDE] for x in circles])
    h = 1e-4                              # mm of the combination: FK is smooth, error h^2
    d = (nom.with_params(nom.params + h * dx).fk_positions(q)
         - nom.with_params(nom.params - h * dx).fk_positions(q)) / (2 * h)
    rms = float(np.sqrt(np.mean(np.sum(d ** 2, axis=1))))
    # the loadings omit the components below 1e-3 of the largest (LOADING_TOL)
    assert rms == pytest.approx(c.displacement["rms"], rel=5e-3)


def test_a_change_below_two_standard_errors_or_numerical_noise_is_not_determined(run):
    cal, res, page, *_ = run
    for ch in cal.fitted.changes:
        if ch.change is None:
            continue
        scale = 1.0 if ch.unit == "mm" else cal.fitted.length_scale_mm
        assert abs(ch.change) > 2 * ch.std and abs(ch.change) * scale > NUMERICAL_NOISE_MM
    # d1: 1.3e-12 mm, "significant" against its 9.6e-14 mm before; no combination moves it
    d1 = cal.fitted.change("d1")
    assert abs(d1.value - d1.nominal) < 1e-11 and d1.change is None
    assert d1.status == "held" and _row(page, "d1", 8)[3] == ""
    shown = [n for n, p in res["params"].items() if p["status"] == "not determined"]
    assert shown and all(_row(page, n, 8)[3] == "" for n in shown)


def test_nothing_held_is_shown_as_moved(run):
    cal, res, page, _, _ = run
    held = res["held_at_nominal"]
    assert "theta6" in held
    for n in held:
        ch = cal.fitted.change(n)
        assert ch.status == "held" and ch.change is None and cal.params[n].std is None
        row = _row(page, n, 8)
        assert row[3] == "" and row[1] == row[2]   # nominal = the model's value, no change
    assert cal.params["theta6"].value == cal.nominal.params[cal.nominal.param_index["theta6"]]
    # the centre balls' z is held: shown as held, not as the -+65 um the placement moved it
    for c in res["circles"]:
        assert c["identified_centre_fitted"] == [True, True, False]
        assert abs(c["identified_centre_mm"][2] - c["centre_mm"][2]) > 1e-3
        assert _row(page, c["name"], 10)[7].endswith(", held")


def test_params_map_each_name_to_its_value_and_std(run):
    cal, res, *_ = run
    assert list(cal.params) == list(cal.result.param_names)
    value, std = cal.params["a1"]
    assert isinstance(cal.params["a1"], ParameterEstimate)
    assert value == cal.calibrated.params[cal.calibrated.param_index["a1"]]
    assert std == pytest.approx(res["params"]["a1"]["std"], rel=1e-12)
    assert len(repr(cal.params["a1"])) < 80 and len(repr(cal.fitted)) < 300


def test_one_vocabulary_structural_rank_and_fitted_combinations(run):
    cal, res, _, text, output = run
    r = CliRunner().invoke(main, ["identifiability", str(CAMPAIGN)])
    assert r.exit_code == 0 and f"structural rank {res['identifiability']['rank']}" in r.output
    for said in (output, text, repr(cal), cal.summary()):
        assert "structural rank" in said and "fitted combination" in said
        assert "identifiable:" not in said
    assert "structural rank" in repr(cal.identifiability)
