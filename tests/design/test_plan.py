"""Campaign design: ranks reached, runnable programs, the pieces of the criterion."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

import dbbcal
from dbbcal.cli import main
from dbbcal.design.plan_folder import read_plan
from dbbcal.design.selection import _project_out, setup_information
from dbbcal.design.setup_geometry import Volume, planned_arc, segment_distances
from dbbcal.kinematics.circle_paths import circle_points, plane_frame

pytestmark = pytest.mark.xdist_group("design-plan")
"""Keeps this module on one xdist worker: its ``epson_plan`` fixture is built once."""

PRESET = Path(dbbcal.__file__).parent / "presets" / "epson_c4_a901.toml"


def _robot_file(tmp_path, xyz):
    text = PRESET.read_text(encoding="utf-8")
    p = tmp_path / "robot.toml"
    p.write_text(text + f"\n[tool]\nxyz = {list(map(float, xyz))}\nrpy = [0.0, 0.0, 0.0]\n")
    return p


def _design(args):
    r = CliRunner().invoke(main, ["design", *args, "--json"])
    assert r.exit_code == 0, r.output
    return json.loads(r.output)


@pytest.fixture(scope="module")
def epson_plan(tmp_path_factory):
    out = tmp_path_factory.mktemp("plan") / "epson"
    return out, _design(["epson-c4-a901", "--out", str(out), "--draws", "1", "--workers",
                         "1"])


def _check_programs(out, doc, model):
    robot, _, _, planned = read_plan(out)
    assert len(planned) == doc["circles"]
    lim = robot.limits
    for pc in planned:
        g = pc.geometry
        frame = plane_frame(g["plane"])
        pts = circle_points(g["centre_mm"], g["bar_length_mm"], np.radians(pc.angles_deg),
                            frame)
        # every planned pose reaches its circle to 1e-6 mm inside the joint limits
        assert np.abs(model.fk_positions(pc.q) - pts).max() < 1e-6
        assert np.all(pc.q >= lim[:, 0]) and np.all(pc.q <= lim[:, 1])
        span = pc.angles_deg.max() - pc.angles_deg.min()
        assert span == pytest.approx(g["span_deg"] - (1.0 if g["span_deg"] == 360 else 0))


def test_epson_reaches_max_rank_18(epson_plan):
    out, doc = epson_plan
    assert doc["max_rank"] == 18 and doc["rank"] == 18 and doc["rank_at_noise"] == 18
    assert doc["paper_campaign_rank"] == 9
    assert len(doc["considered"]) == 24
    # at most 16 circles chosen, each run both ways (CCW and CW over the same poses)
    assert 3 <= doc["pivot_placements"] <= 4 and doc["circles"] <= 2 * 16
    assert doc["both_directions"]
    for s in doc["setups"]:
        dirs = [c["direction"] for c in s["circles"]]
        assert dirs == ["ccw", "cw"] * (len(dirs) // 2)
    # every cross-validation fold of the plan determines all its combinations
    v = doc["validation"]
    assert v["ok"] and v["kind"] == "blocked" and v["folds"] == 8 and v["rank"] == 18
    for key in ("theta1", "d1"):            # a base rotation/translation: never seen
        assert key in doc["unidentifiable"]
    p = doc["predicted"]
    assert p["after_rigid_mm"] < 0.01 * p["before_rigid_mm"]
    mc = p["monte_carlo"]
    assert mc["designed"]["draws"] + mc["designed"]["failed"] == 1
    assert set(mc["paper"]["calibrated"]) == {"tilted", "vertical"}
    # the default identification, fail-closed: the draws not applied are counted
    assert set(mc["designed"]["not_applied"]) == {"calibrated", "oracle"}
    assert sum(mc["designed"]["fitted"].values()) == mc["designed"]["draws"]
    report = (out / "report.md").read_text()
    assert "Monte Carlo" in report and "not applied (scored as nominal)" in report
    assert "each circle run both ways: yes" in report and "every fold determines" in report
    # the held-out circles' roundness, in the json and the report's table
    rd = mc["designed"]["nominal"]["vertical"]["roundness_mean_mm"]
    assert rd > 0 and f"{rd:.4f} |" in report and "| roundness |" in report
    for s in doc["setups"]:
        assert len(s["centre_mm"]) == 3
        for c in s["circles"]:
            assert (out / c["program"]).exists()
            assert set(c) >= {"name", "plane", "tool_rpy_deg", "bar_length_mm", "program"}
    _check_programs(out, doc, dbbcal.load_robot("epson-c4-a901"))
    text = (out / "campaign.toml").read_text()
    assert 'setup = "S1"' in text and "data" not in text


def test_refuses_non_empty_folder(epson_plan):
    out, _ = epson_plan
    r = CliRunner().invoke(main, ["design", "epson-c4-a901", "--out", str(out)])
    assert r.exit_code == 2 and "not empty" in r.output
    from dbbcal.run_folder import check_run_folder

    assert check_run_folder(out) == []  # a complete run folder with its manifest


def test_offset_tool_reaches_21_with_at_most_6_pivots(tmp_path):
    robot = _robot_file(tmp_path, [30.0, 0.0, 0.0])
    out = tmp_path / "plan"
    doc = _design([str(robot), "--out", str(out), "--setups", "6"])
    assert doc["max_rank"] == 21 and doc["rank"] == 21
    # at least the three set-ups calibrate's leave-one-set-up-out needs (--min-setups 3)
    assert 3 <= doc["pivot_placements"] <= 6
    assert (out / "robot.toml").exists()
    _check_programs(out, doc, dbbcal.load_robot(robot))


@pytest.mark.parametrize("args, match", [
    (["--bar-lengths", "150,x"], "numbers separated by commas"),
    (["--bar-lengths", "-5"], "must be positive"),
    (["--tool-offset", "1,2"], "give 3 numbers"),
    (["--volume", "0,1,2,3,4"], "give 6 numbers"),
    (["--volume", "1,0,0,1,0,1"], "upper bounds must exceed"),
    (["--setups", "0"], "at least 1"),
    (["--setups", "2", "--min-setups", "3"], "more than --setups"),
    (["--noise", "0"], "positive"),
])
def test_bad_options(tmp_path, args, match):
    r = CliRunner().invoke(main, ["design", "epson-c4-a901", "--out", str(tmp_path / "o"),
                                  *args])
    assert r.exit_code == 2 and match in r.output, r.output
    assert not (tmp_path / "o").exists()


def test_segment_distances_against_sampling():
    rng = np.random.default_rng(3)
    t = np.linspace(0.0, 1.0, 401)
    for _ in range(20):
        a0, a1, b0, b1 = rng.normal(size=(4, 3))
        if _ == 0:
            b1 = b0                               # a point
        pa = a0 + t[:, None] * (a1 - a0)
        pb = b0 + t[:, None] * (b1 - b0)
        brute = np.linalg.norm(pa[:, None] - pb[None], axis=2).min()
        d = segment_distances(a0, a1, b0, b1)
        assert d <= brute + 1e-12 and d >= brute - 1e-4


def test_planned_arc_leaves_out_the_bottom():
    assert planned_arc(plane_frame("xy"), 220.0) == (0.0, 360.0)
    for plane in ("yz", "zx"):
        f = plane_frame(plane)
        start, span = planned_arc(f, 220.0)
        a = np.radians(start + np.linspace(0.0, span, 50))
        z = circle_points([0, 0, 0], 1.0, a, f)[:, 2]
        # the lowest point of the arc is 70 deg from the bottom: z = -cos(70 deg)
        assert z.min() == pytest.approx(-np.cos(np.radians(70.0)), abs=1e-9)


def test_setup_information_is_the_projected_information():
    from dbbcal.design.candidates import Candidate

    rng = np.random.default_rng(0)
    cands = []
    for _ in range(3):
        r, n = rng.normal(size=(20, 7)), rng.normal(size=(20, 3))
        cands.append(Candidate(0, np.zeros(3), "xy", np.eye(3), np.zeros(3), 1.0, 0.0, 360.0,
                               "ccw", np.zeros(20), np.zeros((20, 6)), r, n, 20))
    rows = np.vstack([c.rows for c in cands])
    cen = np.vstack([c.centre_rows for c in cands])
    proj = _project_out(rows, cen)
    assert np.allclose(setup_information(cands), proj.T @ proj, atol=1e-10)


def test_volume_grid():
    v = Volume((0.0, 0.0, 0.0), (2.0, 4.0, 6.0))
    g = v.grid((3, 1, 2))
    assert g.shape == (6, 3) and set(g[:, 1]) == {2.0} and set(g[:, 0]) == {0.0, 1.0, 2.0}


def test_bad_planned_program_names_file_and_line(epson_plan, tmp_path):
    """The plan's program CSVs follow the common CSV rules (dbbcal.csv_core): a wrong
    header, a bad number or too few poses name the file and the line."""
    import shutil

    out, _ = epson_plan
    bad = tmp_path / "plan"
    shutil.copytree(out, bad)
    prog = sorted((bad / "programs").glob("*.csv"))[0]
    lines = prog.read_text(encoding="utf-8").splitlines()
    head = next(i for i, ln in enumerate(lines) if ln and not ln.startswith("#"))
    rows = lines[:head + 1] + lines[head + 1:head + 3]
    rows[head + 1] = rows[head + 1].replace(",", ",x", 1)
    prog.write_text("\n".join(rows) + "\n", encoding="utf-8")
    with pytest.raises(dbbcal.InputError, match=rf"{prog.name}: line {head + 2}, column"):
        read_plan(bad)
    prog.write_text("\n".join(lines[:head + 1] + lines[head + 1:head + 3]) + "\n",
                    encoding="utf-8")
    with pytest.raises(dbbcal.InputError, match="at least 3 poses; got 2"):
        read_plan(bad)
    prog.write_text("angle_deg,q1\n0,0\n", encoding="utf-8")
    with pytest.raises(dbbcal.InputError, match=rf"{prog.name}: line 1: the header must be "):
        read_plan(bad)
