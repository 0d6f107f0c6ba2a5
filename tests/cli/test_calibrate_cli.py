"""``dbbcal calibrate``: the report folder on a small noise-free campaign, failure paths
(exit 1 still writes what was learned) and bad input (exit 2 names file and fix)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner

import dbbcal
from dbbcal.cli import main
from dbbcal.cli.calibrate import _families_text
from docs_runs import USER_GUIDE, USER_GUIDE_GROUP, bash_blocks, check_blocks, user_guide_run

pytestmark = pytest.mark.xdist_group(USER_GUIDE_GROUP)
"""Keeps this module on one xdist worker, the user guide's: its ``calibrated`` fixture is
built once, and the example campaign's calibration is the user guide's own run
(tests/docs_runs.py)."""

IDX = [0, 5, 10, 15, 20, 29]  # six of the paper's 30 centres


def invoke(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


def _write(folder, samples=60, joints=True, centres=None):
    from dbbcal.campaign import write_campaign
    from dbbcal.campaign.paper_campaign import PAPER_CENTRES_MM, paper_campaign, paper_error_deltas

    nom = dbbcal.load_robot("epson-c4-a901")
    true = nom.perturbed(paper_error_deltas(nom, "A1-2", "deg"))
    c = PAPER_CENTRES_MM[IDX] if centres is None else centres
    rng = np.random.default_rng(5)
    offsets = rng.normal(scale=0.05, size=(len(c), 3)) * [1, 1, 0]
    camp = paper_campaign(samples=samples, true_robot=true, centres_mm=c,
                          centre_offsets_mm=offsets)
    folder.mkdir(parents=True, exist_ok=True)
    return write_campaign(folder / "campaign.toml", camp, write_joints=joints), true, offsets


@pytest.fixture(scope="module")
def calibrated(tmp_path_factory):
    base = tmp_path_factory.mktemp("cal")
    toml, true, offsets = _write(base / "campaign")
    out = base / "out"
    # the version-1 fit (every identifiable column): these tests check the solver and the
    # report on noise-free data; the default rule is tested in test_calibrate_trust.py
    r = invoke("calibrate", toml, "--out", out, "--quiet", "--rule", "columns")
    return r, toml, out, true, offsets


def test_results_json_has_design_keys(calibrated):
    r, _, out, _, _ = calibrated
    assert r.exit_code == 0, r.output
    res = json.loads((out / "results.json").read_text())
    assert set(res) >= {"identifiability", "params", "residual_rms_mm", "iterations"}
    assert set(res["identifiability"]) >= {"rank", "identifiable", "unidentifiable",
                                           "condition_number", "nuisance"}
    model = dbbcal.load_robot("epson-c4-a901")
    considered = res["identifiability"]["identifiable"] + res["identifiability"]["unidentifiable"]
    assert sorted(considered) == sorted(model.param_names[:model.n_kinematic])
    for name, p in res["params"].items():
        assert set(p) >= {"nominal", "identified", "std"}
        assert p["nominal"] == pytest.approx(model.params[model.param_index[name]], abs=0)
    assert set(res["residual_rms_mm"]) == {"before", "after"}
    assert isinstance(res["iterations"], list) and res["iterations"]
    assert len(res["circles"]) == len(IDX)


def test_noise_free_fit_reaches_the_data(calibrated):
    _, _, out, _, _ = calibrated
    res = json.loads((out / "results.json").read_text())
    rms = res["residual_rms_mm"]
    # noise-free data: what remains is the part of the true errors outside the identifiable
    # span (second order, far below a micrometre here) and rounding
    assert rms["before"] > 0.01
    assert rms["after"] < 1e-5
    for c in res["circles"]:
        assert c["re_after_predicted_mm"] < 1e-4 < c["re_before_mm"]


def test_identified_centres_match_the_set_up_errors(calibrated):
    _, _, out, _, offsets = calibrated
    from dbbcal.campaign.paper_campaign import PAPER_CENTRES_MM

    res = json.loads((out / "results.json").read_text())
    got = np.array([c["identified_centre_mm"] for c in res["circles"]])
    # in-plane components of each set-up error are identified (to what the kinematic
    # errors absorb, well below 10 um here); the height is held at nominal
    assert np.abs(got[:, :2] - (PAPER_CENTRES_MM[IDX] + offsets)[:, :2]).max() < 0.01
    assert np.array_equal(got[:, 2], PAPER_CENTRES_MM[IDX][:, 2])


def test_calibrated_robot_file_is_the_identified_model(calibrated):
    _, _, out, _, _ = calibrated
    res = json.loads((out / "results.json").read_text())
    cal = dbbcal.load_robot(out / "calibrated_robot.toml")
    for name, p in res["params"].items():
        # the file holds angles in exact degrees (provenance.degree_exact): an angle moves by
        # at most half an ulp of its degree value, < 4e-15 rad; lengths are bit-exact
        tol = 0.0 if cal.is_length[cal.param_index[name]] else 4e-15
        assert abs(cal.params[cal.param_index[name]] - p["identified"]) <= tol
        if not p["fitted"]:
            assert p["identified"] == p["nominal"]


def test_report_and_figures_exist(calibrated):
    _, _, out, _, _ = calibrated
    html = (out / "report.html").read_text()
    res = json.loads((out / "results.json").read_text())
    for rel in res["files"].values():
        assert (out / rel).exists(), rel
    figs = sorted(p.name for p in (out / "figures").glob("*.png"))
    assert html.count("<img ") == len(figs)
    standard = ["convergence.png", "identifiability.png", "map_G.png", "map_RE.png",
                "residual_histogram.png", "workspace_change.png"]
    pages = [f"setup_P{k + 1:02d}.png" for k in range(len(IDX))]  # one circle per set-up
    assert figs == sorted(standard + pages)
    for text in ("Headline", "Overview", "Set-up P01", "Identifiability", "Parameters",
                 "Convergence", "Residuals", "Circles"):
        assert text in html


def test_refuses_existing_folder_without_force(calibrated):
    _, toml, out, _, _ = calibrated
    r = invoke("calibrate", toml, "--out", out, "--quiet")
    assert r.exit_code == 2 and "--force" in r.output


def test_json_paper_method_and_force(tmp_path):
    toml, _, _ = _write(tmp_path / "c", samples=36, joints=False)  # joints by nominal IK
    out = tmp_path / "out"
    from dbbcal.run_folder import RunFolder

    with RunFolder(out, verb="calibrate") as earlier:       # --force replaces an earlier run
        (earlier.path / "results.json").write_text("{}")
    (out / "keep.txt").write_text("user file")
    r = invoke("calibrate", toml, "--out", out, "--method", "paper", "--iterations", "6",
               "--json", "--force")
    assert r.exit_code == 0, r.output
    res = json.loads(r.stdout)
    assert res == json.loads((out / "results.json").read_text())
    assert res["method"] == "paper" and len(res["iterations"]) <= 6
    assert res["residual_rms_mm"]["after"] < 1e-3 * res["residual_rms_mm"]["before"]
    assert (out / "keep.txt").read_text() == "user file"


def test_nothing_identifiable_exits_1_and_writes_what_it_learned(tmp_path):
    """Three readings, and three set-up unknowns (centre x, y and the bar offset) that
    explain any three readings: no kinematic parameter is identifiable."""
    from dbbcal.campaign import Campaign, CircleTest, write_campaign
    from dbbcal.metrology.circle_io import CircleData

    ang = np.array([-90.0, 30.0, 150.0])
    circ = CircleTest(name="P01", centre_mm=[35.0, 571.0, 120.0],
                      data=CircleData(ang, np.array([0.01, -0.02, 0.015])))
    camp = Campaign(robot=dbbcal.load_robot("epson-c4-a901"), bar_length_mm=150.0,
                    circles=[circ], robot_ref="epson-c4-a901")
    toml = write_campaign(tmp_path / "campaign.toml", camp)
    out = tmp_path / "out"
    r = invoke("calibrate", toml, "--out", out, "--bar-offset", "--quiet")
    assert r.exit_code == 1, r.output
    assert "nothing is identifiable" in r.output and str(out) in r.output
    res = json.loads((out / "results.json").read_text())
    assert res["status"]["ok"] is False and "identifiable" in res["status"]["message"]
    assert res["identifiability"]["rank"] == 0
    assert (out / "report.html").exists() and not (out / "calibrated_robot.toml").exists()
    r2 = invoke("calibrate", toml, "--out", out, "--bar-offset", "--json", "--force")
    assert r2.exit_code == 1 and json.loads(r2.stdout)["status"]["ok"] is False


def _campaign_text(tmp_path):
    toml, _, _ = _write(tmp_path / "c", samples=12)
    return toml, toml.read_text()


@pytest.mark.parametrize("edit, expect", [
    (lambda t: t.replace("[ballbar]", "[balbar]"), ["balbar", "ballbar"]),
    (lambda t: t.replace('data = "P01.csv"', 'data = "nope.csv"'), ["nope.csv", "P01"]),
    (lambda t: t.replace("length = 150.0", "length = -1.0"), ["length", "positive"]),
    (lambda t: t.replace('robot = "epson-c4-a901"', 'robot = "epson"'), ["epson", "preset"]),
    (lambda t: t.replace("centre = [35.0, 571.0, 120.0]", "centre = [3000.0, 571.0, 120.0]"),
     ["P01"]),
])
def test_bad_campaign_exit_2(tmp_path, edit, expect):
    toml, text = _campaign_text(tmp_path)
    toml.write_text(edit(text))
    r = invoke("calibrate", toml, "--out", tmp_path / "out", "--quiet")
    assert r.exit_code == 2, r.output
    for word in expect:
        assert word in r.output
    assert not (tmp_path / "out").exists()  # nothing written on bad input


def test_bad_csv_row_names_file_and_line(tmp_path):
    toml, _ = _campaign_text(tmp_path)
    csv = toml.parent / "P02.csv"
    lines = csv.read_text().splitlines()
    k = next(i for i, ln in enumerate(lines) if "deviation_mm" in ln and not ln.startswith("#"))
    col = lines[k].split(",").index("deviation_mm")
    cells = lines[k + 2].split(",")
    cells[col] = "abc"
    lines[k + 2] = ",".join(cells)
    csv.write_text("\n".join(lines) + "\n")
    r = invoke("calibrate", toml, "--out", tmp_path / "out")
    assert r.exit_code == 2
    assert "P02.csv" in r.output and f"line {k + 3}" in r.output and "deviation_mm" in r.output


def test_missing_campaign_and_bad_options(tmp_path):
    r = invoke("calibrate", tmp_path / "none.toml", "--out", tmp_path / "o")
    assert r.exit_code == 2 and "none.toml" in r.output
    toml, _ = _campaign_text(tmp_path)
    assert invoke("calibrate", toml, "--range", "0").exit_code == 2
    assert invoke("calibrate", toml, "--method", "newton").exit_code == 2


def test_help_has_examples():
    r = invoke("calibrate", "--help")
    assert r.exit_code == 0 and "dbbcal calibrate" in r.output and "Examples" in r.output


def test_no_convergence_exits_1_and_still_writes_everything(tmp_path, monkeypatch):
    """A solver that stops without converging (here: LM limited to 2 evaluations through
    the library's max_nfev option) gives exit 1, the reason, and the full report."""
    import dbbcal.workflow.calibration_run as calibration_run

    real = calibration_run.calibrate_campaign

    def limited(campaign, method="lm", **kw):
        return real(campaign, method, max_nfev=2, **kw)

    # the calibrate verb calls the identification through the workflow's calibration run
    monkeypatch.setattr(calibration_run, "calibrate_campaign", limited)
    toml, _, _ = _write(tmp_path / "c", samples=24)
    out = tmp_path / "out"
    r = invoke("calibrate", toml, "--out", out, "--quiet")
    assert r.exit_code == 1, r.output
    assert "did not converge" in r.output and str(out) in r.output
    res = json.loads((out / "results.json").read_text())
    assert res["converged"] is False and res["status"]["ok"] is False
    # fail closed (issue 9): no model from a run that did not converge, but the report
    assert not (out / "calibrated_robot.toml").exists() and (out / "report.html").exists()
    assert res["status"]["model_written"] is False
    assert "NOT converged" in (out / "report.html").read_text()


def test_campaign_with_interferometer_line(tmp_path):
    """Circles and a laser-interferometer line fitted together; the report shows the line's
    figures and its ISO 230-2 table."""
    from dbbcal.campaign import LineTest, line_joints, write_campaign
    from dbbcal.campaign.paper_campaign import PAPER_CENTRES_MM, paper_campaign, paper_error_deltas
    from dbbcal.metrology.interferometer import PositioningData

    nom = dbbcal.load_robot("epson-c4-a901")
    true = nom.perturbed(paper_error_deltas(nom, "A1-2", "deg"))
    camp = paper_campaign(samples=36, true_robot=true, centres_mm=PAPER_CENTRES_MM[[0, 12, 25]])
    tg = np.repeat(np.linspace(-150.0, 150.0, 6), 10)
    d = np.tile(np.repeat([1, -1], 5), 6)
    run = np.tile(np.arange(1, 6), 12)
    origin, u = np.array([0.0, 600.0, 120.0]), np.array([1.0, 0.0, 0.0])
    stub = LineTest("X", origin, u, PositioningData(tg, tg, d, run))
    q = line_joints(nom, stub)
    measured = (true.fk_positions(q) - origin) @ u
    line = LineTest("X", origin, u, PositioningData(tg, measured, d, run))
    camp.lines.append(line)
    toml = write_campaign(tmp_path / "c" / "campaign.toml", camp)
    out = tmp_path / "out"
    r = invoke("calibrate", toml, "--out", out, "--quiet", "--rule", "columns")
    assert r.exit_code == 0, r.output
    res = json.loads((out / "results.json").read_text())
    assert "X:zero" in res["nuisance"]
    assert res["residual_rms_by_setup_mm"]["X"]["after"] < 1e-5
    html = (out / "report.html").read_text()
    assert "Laser interferometer" in html and "ISO 230-2" in html
    assert (out / "figures" / "interferometer_X.png").exists()


@pytest.mark.slow
def test_example_campaign_end_to_end(tmp_path_factory):
    """The shipped example folder (virtual cell, 60 circles, 2 interferometer lines)
    through `dbbcal calibrate`, as the user guide and the example's README run it: the
    output of the user guide's own first block (tests/docs_runs.py), read here."""
    first = bash_blocks(USER_GUIDE)[0]
    command = "dbbcal calibrate examples/epson-30-planes/campaign.toml --out my-first-calibration"
    assert command in first.splitlines()
    run = user_guide_run(tmp_path_factory)
    check_blocks(run, len(bash_blocks(USER_GUIDE)))
    out = run.folder / "my-first-calibration"
    res = json.loads((out / "results.json").read_text())
    assert set(res) >= {"identifiability", "params", "residual_rms_mm", "iterations"}
    assert set(res["identifiability"]) >= {"rank", "identifiable", "unidentifiable",
                                           "condition_number", "nuisance"}
    assert all(set(p) >= {"nominal", "identified", "std"} for p in res["params"].values())
    # calibrated (exit 0); the verdict warns of exactly the circles whose G is predicted
    # worse (issue 23: the exit code, status and report say so alike). Since the
    # selection's passes and the geometry chosen again given the families (issue 20) no
    # circle's G is predicted worse on this campaign (before, the CW circles' was)
    assert res["status"]["ok"] and res["status"]["state"] == "calibrated"
    worse = [c["name"] for c in res["circles"] if c["G_change_predicted_pct"] > 0]
    warned = [w for w in res["status"]["warnings"] if "G got worse on" in w]
    assert bool(worse) == bool(warned)
    assert len(res["circles"]) == 60
    rms = res["residual_rms_mm"]
    # the virtual robot's non-geometric effects remain; the default fits only the
    # combinations the data determine and cross-validation accepts
    assert rms["after"] < 0.6 * rms["before"]
    assert res["summary"]["re_mean_after_predicted_mm"] < res["summary"]["re_mean_before_mm"]
    html = (out / "report.html").read_text()
    # one page per set-up (CCW and CW together), 6 overview/detail figures, 2 lines
    assert html.count("<img ") == len(list((out / "figures").glob("*.png"))) == 30 + 6 + 2
    assert len(res["setups"]) == 30 and all(len(s["circles"]) == 2 for s in res["setups"])
    assert len((out / "report.html").read_bytes()) <= 2_000_000
    assert "Laser interferometer" in html
    cal = dbbcal.load_robot(out / "calibrated_robot.toml")
    assert cal.param_names == dbbcal.load_robot("epson-c4-a901").param_names


def test_warnings_and_strict(tmp_path, monkeypatch):
    import dbbcal.workflow.calibration_outcomes as outcomes

    # patched where the calibration's outcomes call it
    monkeypatch.setattr(outcomes, "plausibility_warnings",
                        lambda result, campaign: ["d6 ran away"])
    toml, _, _ = _write(tmp_path / "c", samples=12)
    r = invoke("calibrate", toml, "--out", tmp_path / "a", "--quiet", "--rule", "columns")
    assert r.exit_code == 0 and "warning: d6 ran away" in r.output
    assert (tmp_path / "a" / "calibrated_robot.toml").exists()
    r = invoke("calibrate", toml, "--out", tmp_path / "b", "--quiet", "--strict", "--rule",
               "columns")
    assert r.exit_code == 1 and "under --strict" in r.output and "d6 ran away" in r.output
    res = json.loads((tmp_path / "b" / "results.json").read_text())
    assert res["status"]["warnings"][0] == "d6 ran away"
    # fail closed (issue 9): --strict rejected, so no model file
    assert not (tmp_path / "b" / "calibrated_robot.toml").exists()
    assert res["status"]["state"] == "refused"


def test_joints_ik_and_noise_rule(tmp_path):
    toml, _, _ = _write(tmp_path / "c", samples=24)
    r = invoke("calibrate", toml, "--out", tmp_path / "o", "--joints", "ik", "--noise", "0.001",
               "--max-std", "0.01", "--json", "--quiet")
    assert r.exit_code == 0, r.output
    res = json.loads(r.stdout)
    assert res["options"]["joints"] == "ik" and res["options"]["noise_mm"] == 0.001
    assert res["identifiability"]["tolerance"]["noise_mm"] == 0.001
    r = invoke("calibrate", toml, "--out", tmp_path / "p", "--noise", "0.001")
    assert r.exit_code == 2 and "--max-std" in r.output


def test_polar_range_option(tmp_path):
    toml, _, _ = _write(tmp_path / "c", samples=12)
    r = invoke("calibrate", toml, "--out", tmp_path / "a", "--quiet", "--polar-range",
               "-250,300")
    assert r.exit_code == 0, r.output
    assert "-250 to +300 µm, chosen by the user" in (tmp_path / "a" / "report.html").read_text()
    for bad in ("5,10", "-5", "a,b", "-5,inf"):
        r = invoke("calibrate", toml, "--out", tmp_path / "b", "--quiet", "--polar-range", bad)
        assert r.exit_code == 2 and "--polar-range" in r.output, (bad, r.output)


def test_the_summary_names_the_accepted_families():
    """The CLI's held-out line names each accepted family with the combinations its
    last accepted trial fitted (results.json ``trust``), and nothing without them."""
    trust = {"families": ["compliance", "transmission"], "cross_validation": {"families": [
        {"family": "compliance", "accepted": True, "combinations_fitted": 4,
         "combination_std_mm": [0.1] * 8},
        {"family": "transmission", "accepted": False, "combinations_fitted": 0,
         "combination_std_mm": [0.1] * 6},
        {"family": "transmission", "accepted": True, "combinations_fitted": 5,
         "combination_std_mm": [0.1] * 6}]}}
    assert _families_text(trust) == (" and the families compliance (4 of 8 combinations), "
                                     "transmission (5 of 6 combinations)")
    assert _families_text({"families": [], "cross_validation": {}}) == ""
    servo = {"families": ["servo"], "cross_validation": {"families": [
        {"family": "servo", "accepted": True, "combinations_fitted": 2,
         "combination_std_mm": [0.1] * 3}]}}
    assert _families_text(servo, {"servo": {"in_model": False}}) == (
        " and the families servo (a nuisance of the campaign, not in the model; 2 of 3 "
        "combinations)")
