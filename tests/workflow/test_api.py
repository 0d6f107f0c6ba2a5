"""The front door: the config is validated once, the functions give the numbers the
command line gives (the golden results.json of ``dbbcal calibrate``), result objects read
well, a calibration that was not applied cannot be compensated with, and bad input says
what is wrong."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import matplotlib.figure
import numpy as np
import pytest

import dbbcal
from dbbcal.errors import ComputationError, InputError
from dbbcal.identification.families.choose import FamilyOptions

DATA = Path(__file__).resolve().parents[1] / "data"
CAMPAIGN = DATA / "golden-campaign" / "campaign.toml"
GOLDEN = DATA / "golden-results.json"


@pytest.fixture(scope="module")
def cal():
    # the geometry only: the golden results are the geometric model's (families: their
    # own tests, tests/workflow/test_families_api.py)
    return dbbcal.calibrate(CAMPAIGN, dbbcal.CalibrationConfig(families=()))


@pytest.fixture(scope="module")
def golden():
    return json.loads(GOLDEN.read_text(encoding="utf-8"))


# --------------------------------------------------------------------------- config


@pytest.mark.parametrize("changes, field", [
    ({"method": "gauss"}, "method"), ({"loss": "l2"}, "loss"), ({"joints": "both"}, "joints"),
    ({"eps": 0.0}, "eps"), ({"eps": float("nan")}, "eps"), ({"iterations": 0}, "iterations"),
    ({"iterations": 2.5}, "iterations"), ({"range_mm": -1.0}, "range_mm"),
    ({"noise_mm": 0.001}, "noise_mm needs max_std_mm"), ({"rule": "cv"}, "rule"),
    ({"noise_mm": -1.0, "max_std_mm": 0.01}, "noise_mm"), ({"bar_offset": 1}, "bar_offset"),
    ({"method": "paper", "loss": "huber"}, "loss"), ({"pose_precision_mm": 0}, "pose_prec"),
])
def test_config_refuses_bad_values_naming_the_field(changes, field):
    with pytest.raises(InputError, match=field):
        dbbcal.CalibrationConfig(**changes)


def test_config_is_frozen_recorded_and_maps_to_the_library_options():
    cfg = dbbcal.CalibrationConfig()
    with pytest.raises(AttributeError):
        cfg.method = "paper"
    assert repr(cfg) == "CalibrationConfig()"
    paper = cfg.replace(method="paper", iterations=5)
    assert repr(paper) == "CalibrationConfig(method='paper', iterations=5)"
    noisy = cfg.replace(noise_mm=0.02, max_std_mm=0.01, loss="soft_l1")
    assert noisy.effective_rule == "columns"
    # max_std_mm alone: the threshold of the default (auto) rule, as `calibrate --max-std`
    auto = cfg.replace(max_std_mm=0.005)
    assert auto.effective_rule == "auto"
    # bounds on parameters need the columns rule
    assert cfg.replace(bounds={"a2": (-1.0, 1.0)}).effective_rule == "columns"
    # the families: every one by default with the default rule, none with the others
    assert auto.family_options() == FamilyOptions()
    assert auto.replace(families=()).family_options() is None
    assert paper.family_options() is None
    assert auto.analysis_options()["max_std_mm"] is None
    assert paper.effective_rule == "columns" and cfg.effective_rule == "auto"
    assert json.loads(json.dumps(noisy.to_json_dict())) == noisy.to_json_dict()
    assert dbbcal.CalibrationConfig(**noisy.to_json_dict()) == noisy
    with pytest.raises(InputError, match="no option 'itertions'"):
        cfg.replace(itertions=3)
    with pytest.raises(InputError, match="iterations"):
        cfg.replace(iterations=-1)


# --------------------------------------------------------------------------- analyse


def test_analyse_gives_the_identifiability_of_the_command_line(golden):
    ident = dbbcal.analyse(CAMPAIGN)
    g = golden["identifiability"]
    assert ident.rank == g["rank"]
    assert ident.identifiable == g["identifiable"]
    assert sorted(ident.unidentifiable) == sorted(g["unidentifiable"])
    assert ident.condition_number == pytest.approx(g["condition_number"], rel=1e-6)
    assert repr(ident).startswith(f"Identifiability(structural rank {g['rank']} of 24: basis ")
    assert "rank tolerance" in ident.summary()
    d = ident.to_json_dict()
    json.dumps(d, allow_nan=False)
    assert d["config"] == dbbcal.CalibrationConfig().to_json_dict()


# --------------------------------------------------------------------------- calibrate


def test_calibrate_gives_the_results_json_of_the_command_line(cal, golden):
    """The API's to_json_dict holds the numbers of ``dbbcal calibrate``'s results.json
    (the golden file, which tests/test_golden_results.py ties to the command)."""
    d = cal.to_json_dict()
    json.dumps(d, allow_nan=False)
    assert d["identifiability"]["rank"] == golden["identifiability"]["rank"]
    for name, p in golden["params"].items():
        assert d["params"][name]["fitted"] == p["fitted"]
        tol = 1e-4 * p["std"] + 1e-9 if p["std"] else 1e-12
        assert abs(d["params"][name]["identified"] - p["identified"]) <= tol, name
    for key in ("before", "after"):
        assert d["residual_rms_mm"][key] == pytest.approx(golden["residual_rms_mm"][key],
                                                          rel=1e-5)
    # the held-out figures of the status come from the folds' set-up refits, converged to
    # their own tolerance: equal to the golden file's within it, not to the bit
    status = {k: v for k, v in d["status"].items() if k not in ("message", "worse")}
    assert status == {k: v for k, v in golden["status"].items() if k != "worse"}
    assert len(d["status"]["worse"]) == len(golden["status"]["worse"])
    for mine, theirs in zip(d["status"]["worse"], golden["status"]["worse"], strict=True):
        assert mine.keys() == theirs.keys()
        for key, v in theirs.items():
            if isinstance(v, float):
                assert mine[key] == pytest.approx(v, rel=1e-9), key
            else:
                assert mine[key] == v, key
    assert [c["name"] for c in d["circles"]] == [c["name"] for c in golden["circles"]]
    for mine, theirs in zip(d["circles"], golden["circles"], strict=True):
        for key in ("re_before_mm", "re_after_predicted_mm", "G_before_mm",
                    "G_after_predicted_mm", "residual_rms_before_mm", "residual_rms_after_mm"):
            assert mine[key] == pytest.approx(theirs[key], rel=1e-5), (mine["name"], key)
    for key, v in golden["summary"].items():
        if isinstance(v, str):          # after_source: a label of the report's headline
            continue
        assert d["summary"][key] == pytest.approx(v, rel=1e-5), key
    assert d["config"] == dbbcal.CalibrationConfig(families=()).to_json_dict()


def test_per_run_and_per_setup_outcomes(cal, golden):
    names = [s.name for s in cal.runs]
    assert names == list(golden["residual_rms_by_setup_mm"])
    line = cal.run("X")
    assert line.kind == "line" and line.re_before_mm is None
    assert line.residual_rms_after_mm == pytest.approx(
        golden["residual_rms_by_setup_mm"]["X"]["after"], rel=1e-5)
    c = cal.run("P01-ccw")
    assert c.kind == "dbb" and c.angle_rad.shape == c.radius_before_mm.shape == (36,)
    # the predicted profile is the bar length plus what the model could not explain
    assert c.re_after_predicted_mm == pytest.approx(np.ptp(c.radius_after_mm), abs=1e-15)
    with pytest.raises(KeyError, match="no run 'P99'"):
        cal.run("P99")
    # set-ups: this campaign names none; the two directions at one centre ball are one
    assert [su.name for su in cal.setups] == ["P01", "P06", "P11", "P16", "P21", "P30"]
    assert all(len(su.runs) == 2 and su.H_before_mm is not None for su in cal.setups)


def test_result_objects_read_on_one_line_and_a_screen(cal):
    assert len(repr(cal)) < 300 and "\n" not in repr(cal)
    assert repr(cal).startswith(f"Calibration(lm, calibrated, {len(cal.warnings)} warning(s), "
                                "structural rank 9, ")
    assert "12 circles" in repr(cal) and "fitted combination(s)" in repr(cal)
    text = cal.summary()
    assert len(text.splitlines()) < 60
    assert "d3" in text and "held at nominal" in text and "P30-cw" in text


def test_plot_helpers_return_figures(cal):
    for fig in (cal.plot_parameters(), cal.plot_setups(), cal.plot_residuals(),
                cal.plot_circle("P06-cw"), cal.identifiability.plot()):
        assert isinstance(fig, matplotlib.figure.Figure) and fig.axes
    with pytest.raises(KeyError, match="line"):
        cal.plot_circle("Y")


def test_write_is_what_the_command_writes(cal, tmp_path):
    files = cal.write(tmp_path / "out")
    written = json.loads(files["results.json"].read_text(encoding="utf-8"))
    d = cal.to_json_dict()
    for key in ("params", "residual_rms_mm", "status", "config"):
        assert written[key] == d[key], key
    assert {k: written["summary"][k] for k in d["summary"]} == d["summary"]
    for mine, theirs in zip(d["circles"], written["circles"], strict=True):
        assert {k: theirs[k] for k in mine} == mine     # the report adds more keys
    assert dbbcal.load_robot(files["calibrated_robot.toml"]).params == pytest.approx(
        cal.calibrated.params, abs=1e-12)
    with pytest.raises(InputError):
        cal.write(tmp_path / "out")        # not empty: refused without force


def test_calibrate_accepts_a_campaign_and_refuses_other_things():
    camp = dbbcal.read_campaign(CAMPAIGN)
    assert len(camp.circles) == 12 and len(camp.lines) == 2
    with pytest.raises(InputError, match="expected a Campaign or the path"):
        dbbcal.calibrate(42)
    with pytest.raises(InputError, match=r"expected a dbbcal\.CalibrationConfig"):
        dbbcal.calibrate(camp, {"method": "lm"})
    with pytest.raises(InputError, match=r"no-such\.toml"):
        dbbcal.read_campaign(CAMPAIGN.parent / "no-such.toml")


def test_joints_ik_drops_the_logged_joints():
    cfg = dbbcal.CalibrationConfig(joints="ik")
    camp = dbbcal.read_campaign(CAMPAIGN, cfg)
    assert all(c.joints_rad is None and c.data.joints_deg is None for c in camp.circles)
    assert all(c.joints_rad is not None for c in dbbcal.read_campaign(CAMPAIGN).circles)


# --------------------------------------------------------------------------- compensate


def test_compensate_reaches_what_the_nominal_model_promised(cal, tmp_path):
    q = cal.campaign.circles[3].joints_rad[::6]
    new = dbbcal.compensate(cal, q_rad=q)
    assert new.ok and new.program.q_rad.shape == q.shape
    promised = cal.nominal.fk(q)
    reached = cal.calibrated.fk(new.program.q_rad)
    assert np.abs(reached[:, :3, 3] - promised[:, :3, 3]).max() < 1e-8
    assert np.abs(new.corrections_rad).max() > 1e-6        # it did correct something
    assert repr(new).startswith(f"CompensatedProgram({len(q)} of {len(q)} points corrected")
    path = new.write(tmp_path / "p.csv")
    back = dbbcal.compensate(cal.calibrated, path, nominal=cal.nominal)  # CSV in, degrees
    assert back.program.q_rad.shape == q.shape
    d = new.to_json_dict()
    assert d["points"] == d["corrected"] == len(q) and d["failures"] == []


def test_compensate_refuses_a_calibration_not_applied_and_a_bare_model(cal):
    from dbbcal.workflow.verdict import judge_calibration

    q = cal.campaign.circles[0].joints_rad[:3]
    assert cal.warnings and cal.applied            # warnings alone do not refuse ...
    strict = dbbcal.calibrate(CAMPAIGN, dbbcal.CalibrationConfig(families=(), strict=True))
    assert not strict.applied and strict.state == "refused"    # ... under strict they do
    assert "refused" in repr(strict) and "under --strict" in strict.refused
    with pytest.raises(ComputationError, match=r"not applied \(refused: warnings under"):
        dbbcal.compensate(strict, q_rad=q)
    not_converged = judge_calibration(replace(cal.result, converged=False),
                                      cal.verdict.classes, ())
    with pytest.raises(ComputationError, match="did not converge"):
        dbbcal.compensate(replace(cal, verdict=not_converged), q_rad=q)
    with pytest.raises(InputError, match="needs nominal="):
        dbbcal.compensate(cal.calibrated, q_rad=q)
    with pytest.raises(InputError, match="expected a Calibration or a RobotModel"):
        dbbcal.compensate("calibrated_robot.toml", q_rad=q)


def test_a_program_with_a_point_out_of_reach_is_not_written(cal, tmp_path):
    """A model whose upper arm is 50 mm shorter cannot reach the far side of the outer
    circles: those points are named, and no partly corrected program is written."""
    short = cal.nominal.perturbed({"a2": -50.0})
    q = np.vstack([cal.campaign.circles[0].joints_rad[:2],
                   cal.campaign.circles[-1].joints_rad])        # P30: up to 876 mm out
    new = dbbcal.compensate(short, q_rad=q, nominal=cal.nominal)
    assert not new.ok and new.failures
    assert all(why for _, _, why in new.failures)
    with pytest.raises(ComputationError, match="not written"):
        new.write(tmp_path / "p.csv")
    assert not (tmp_path / "p.csv").exists()


# --------------------------------------------------------------------------- verify


def test_verify_figures_and_improvement():
    ver = dbbcal.verify(CAMPAIGN, before=CAMPAIGN)
    assert len(ver.circles) == 12 and ver.improvement_pct == 0.0
    assert set(ver.results["interferometer"]) == {"X", "Y"}
    assert repr(ver).startswith("Verification(12 circle(s), mean RE after ")
    assert "axis X" in ver.summary()
    json.dumps(ver.to_json_dict(), allow_nan=False)
    assert isinstance(ver.plot(), matplotlib.figure.Figure)
    with pytest.raises(InputError):
        dbbcal.verify([])


def test_the_package_exports_the_front_door():
    for name in ("read_campaign", "analyse", "calibrate", "compensate", "verify",
                 "CalibrationConfig", "Calibration", "Identifiability", "CompensatedProgram",
                 "Verification", "SetupOutcome", "RunOutcome"):
        assert name in dbbcal.__all__ and getattr(dbbcal, name) is not None


def test_shared_setups_give_one_centre_per_setup(tmp_path):
    """Circles of one set-up (the virtual cell writes ``setup = PNN`` for both directions)
    share their identified centre ball in the outcomes (they crashed the per-circle
    outcomes when the set-ups shared one slice of the nuisance vector)."""
    from dbbcal.campaign.paper_campaign import PAPER_CENTRES_MM
    from dbbcal.simulate import ExperimentConfig
    from dbbcal.simulate.campaign import write_virtual_campaign

    cell = ExperimentConfig(seed=5, centres_mm=PAPER_CENTRES_MM[[0, 29]], names=["A", "B"],
                            interferometer=False)
    toml = write_virtual_campaign(tmp_path / "c", cell, samples=24)
    cal = dbbcal.calibrate(toml)
    assert [r.name for r in cal.runs] == ["A-ccw", "A-cw", "B-ccw", "B-cw"]
    assert [su.name for su in cal.setups] == ["A", "B"]
    a_ccw, a_cw = cal.run("A-ccw"), cal.run("A-cw")
    np.testing.assert_array_equal(a_ccw.identified_centre_mm, a_cw.identified_centre_mm)
    assert not np.array_equal(a_ccw.identified_centre_mm, cal.run("B-cw").identified_centre_mm)
