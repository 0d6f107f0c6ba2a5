"""Pose campaigns through the command line: a virtual tracker campaign calibrated, its tool
points used by ``robot fk --point`` and ``compensate --point``; bad pose files exit 2
naming the file and the line; a campaign mixing circles and poses reports each kind's
residual on its own."""

from __future__ import annotations

import json
import shutil
import tomllib

import numpy as np
import pytest
from click.testing import CliRunner

import dbbcal
from dbbcal.cli import main
from dbbcal.compensation.calibrated_robot import read_calibrated
from dbbcal.compensation.joint_correction import JointProgram, read_program_csv, write_program_csv


def run(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


@pytest.fixture(scope="module")
def tracker(tmp_path_factory):
    """A virtual tracker campaign (24 poses, two stations) and its calibration folder."""
    base = tmp_path_factory.mktemp("trk")
    r = run("simulate", "campaign", "--kind", "poses", "--out", base / "c", "--poses", 24,
            "--stations", 2, "--seed", 3, "--quiet")
    assert r.exit_code == 0, r.output
    r = run("calibrate", base / "c" / "campaign.toml", "--out", base / "cal", "--quiet")
    assert r.exit_code == 0, r.output
    return base


def test_tracker_campaign_end_to_end(tracker):
    res = json.loads((tracker / "cal" / "results.json").read_text())
    assert res["status"]["state"] == "calibrated"
    kinds = res["residual_rms_by_kind_mm"]
    assert set(kinds) == {"pose"} and kinds["pose"]["after"] < kinds["pose"]["before"]
    assert {p["station"] for p in res["poses"]} == {"T1", "T2"}
    truth = json.loads((tracker / "c" / "truth.json").read_text())
    for p in res["poses"]:
        placed = np.array(p["station_placement"]["instrument_from_base"])
        true = np.array(truth["stations"][p["station"]]["instrument_from_base"])
        # the rigid gauge moves the placement by the rigid motion the data cannot see:
        # within a few mm and tenths of a degree of the truth, not metres
        assert np.abs(placed[:3, 3] - true[:3, 3]).max() < 20.0
        assert np.abs(placed[:3, :3] - true[:3, :3]).max() < 0.01
        assert p["error_3d_held_out_mm"]["mean"] < p["error_3d_before_mm"]["mean"]
    doc = tomllib.loads((tracker / "cal" / "calibrated_robot.toml").read_text())
    assert set(doc["tool_points"]) == {"SMR1", "SMR2", "SMR3"}
    assert set(res["tool_points"]) == {"SMR1", "SMR2", "SMR3"}
    # no circles: the report's headline says their figures do not apply, not that the
    # campaign has no held-out figures (it has the cross-validation's by pose)
    html = (tracker / "cal" / "report.html").read_text()
    assert "no ball-bar circles" in html and "No held-out figures" not in html


def test_fk_and_compensate_for_a_named_point(tracker, tmp_path):
    cal = tracker / "cal" / "calibrated_robot.toml"
    model = read_calibrated(cal)            # every parameter the file holds, families too
    nominal = dbbcal.load_robot(tracker / "cal" / "nominal_robot.toml")
    assert dict(nominal.tool_points) == {"SMR1": (0.0, 0.0, 0.0), "SMR2": (60.0, 0.0, -30.0),
                                         "SMR3": (0.0, 60.0, -30.0)}
    q = np.radians([[10, -20, 50, 5, 40, 10], [30, -10, 40, 0, 60, -20]])
    write_program_csv(tmp_path / "p.csv", JointProgram(q, names=["a", "b"]))
    fk = json.loads(run("robot", "fk", cal, "--program", tmp_path / "p.csv", "--point",
                        "SMR3", "--json").output)
    np.testing.assert_allclose([row["xyz_mm"] for row in fk],
                               model.fk_positions(q, point="SMR3"), atol=1e-9)
    r = run("compensate", "--model", cal, "--program", tmp_path / "p.csv", "--point", "SMR3",
            "--out", tmp_path / "pc.csv", "--json")
    assert r.exit_code == 0, r.output
    assert json.loads(r.output)["point"] == "SMR3"
    qc = read_program_csv(tmp_path / "pc.csv", n_joints=6).q_rad
    # the calibrated robot's reflector reaches where the nominal model put it
    np.testing.assert_allclose(model.fk_positions(qc, point="SMR3"),
                               nominal.at_point("SMR3").fk_positions(q), atol=1e-6)
    assert np.abs(qc - q).max() > 1e-6
    bad = run("compensate", "--model", cal, "--program", tmp_path / "p.csv", "--point", "SMR7",
              "--out", tmp_path / "px.csv")
    assert bad.exit_code == 2 and "SMR7" in bad.output and not (tmp_path / "px.csv").exists()
    # a controller program's targets are for the tool it names: --point is refused
    script = tmp_path / "p.script"
    script.write_text("def prog():\n  movej([0.1, -0.3, 0.8, 0.0, 0.6, 0.1])\nend\n")
    bad = run("compensate", "--model", cal, "--program", script, "--point", "SMR3",
              "--out", tmp_path / "px.script")
    assert bad.exit_code == 2 and "--point SMR3" in bad.output and "joint CSV" in bad.output
    assert not (tmp_path / "px.script").exists()


def _cell(line: str, j: int, value: str) -> str:
    """``line`` with its ``j``-th cell (0-based) replaced by ``value``."""
    cells = line.split(",")
    cells[j] = value
    return ",".join(cells)


def _bad_copy(tracker, tmp_path, edit):
    c = tmp_path / "bad"
    shutil.copytree(tracker / "c", c)
    csv = c / "tracker.csv"
    lines = csv.read_text().splitlines()
    lines = edit(lines)
    csv.write_text("\n".join(lines) + "\n")
    return c / "campaign.toml", csv


@pytest.mark.parametrize("what, edit, line, words", [
    ("unknown point", lambda ls: [*ls[:5], _cell(ls[5], 9, "SMR9"), *ls[6:]], 6,
     ["point 'SMR9'"]),
    ("column count", lambda ls: [*ls[:3], ls[3] + ",7", *ls[4:]], 4, ["values for"]),
    ("NaN", lambda ls: [*ls[:2], _cell(ls[2], 7, "nan"), *ls[3:]], 3, ["'nan'", "y_mm"]),
    ("mixed joints", lambda ls: [*ls[:3], _cell(ls[3], 0, "1.5"), *ls[4:]], 4,
     ["pose 'P001'", "same joints"]),
])
def test_bad_pose_files_exit_2_naming_file_and_line(tracker, tmp_path, what, edit, line,
                                                    words):
    toml, csv = _bad_copy(tracker, tmp_path, edit)
    r = run("calibrate", toml, "--out", tmp_path / "out", "--quiet")
    assert r.exit_code == 2, (what, r.output)
    assert f"{csv}: line {line}" in r.output, (what, r.output)
    for w in words:
        assert w in r.output, (what, r.output)
    assert "Traceback" not in r.output and not (tmp_path / "out").exists()


def test_station_without_instrument_frame_exits_2(tracker, tmp_path):
    c = tmp_path / "bad"
    shutil.copytree(tracker / "c", c)
    toml = c / "campaign.toml"
    toml.write_text(toml.read_text().replace('frame = "instrument"', 'frame = "base"'))
    r = run("calibrate", toml, "--out", tmp_path / "out", "--quiet")
    assert r.exit_code == 2
    assert f"{c / 'tracker.csv'}: line 1, column 'station'" in r.output
    assert 'frame = "instrument"' in r.output


def test_mixed_campaign_reports_each_kind(tmp_path):
    r = run("simulate", "campaign", "--out", tmp_path / "m", "--seed", 2, "--planes", "1-4",
            "--samples", 60, "--no-lines", "--with-poses", 16, "--quiet")
    assert r.exit_code == 0, r.output
    camp = dbbcal.read_campaign(tmp_path / "m" / "campaign.toml")
    assert len(camp.circles) == 8 and len(camp.poses) == 1
    r = run("calibrate", tmp_path / "m" / "campaign.toml", "--out", tmp_path / "cal", "--quiet")
    assert r.exit_code == 0, r.output
    res = json.loads((tmp_path / "cal" / "results.json").read_text())
    kinds = res["residual_rms_by_kind_mm"]
    assert set(kinds) == {"dbb", "pose"}
    assert kinds["dbb"]["readings"] == 8 * 60 and kinds["pose"]["readings"] == 16 * 3 * 3
    assert set(res["weights_by_kind_mm"]) == {"dbb", "pose:tracker"}
    assert all(v > 0 for v in res["weights_by_kind_mm"].values())
    folds = res["trust"]["cross_validation"]["folds"]
    assert "pose" in json.dumps(folds) and "P01" in json.dumps(folds)   # both kinds held out
    assert res["joint_check"]["applied"] is False or "circle" in res["joint_check"]["note"]
