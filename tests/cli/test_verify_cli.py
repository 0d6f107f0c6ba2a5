"""``dbbcal verify``: figures from circle and interferometer files, the report, bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner

from dbbcal.cli import main
from dbbcal.metrology.circle_io import CircleData, CircleMeta, write_circle_csv
from dbbcal.metrology.interferometer import PositioningData, write_positioning_csv

A = np.arange(0.0, 360.0, 2.0)


def _circle(path, name, amp, centre=(35.0, 571.0, 120.0), length=150.0):
    meta = CircleMeta(name=name, centre_mm=np.array(centre), nominal_length_mm=length)
    dev = amp * np.cos(np.radians(2 * A))  # an oval: RE = 2 amp exactly at these angles
    write_circle_csv(path, CircleData(A, dev, meta=meta))
    return path


def _line(path, scale, seed=0):
    rng = np.random.default_rng(seed)
    tg = np.repeat(np.linspace(-200, 200, 6), 10)
    d = np.tile(np.repeat([1, -1], 5), 6)
    run = np.tile(np.arange(5), 12)
    dev = scale * (1e-3 * tg + 0.01 * d) + rng.normal(scale=1e-3, size=tg.size)
    data = PositioningData(tg, tg + dev, d, run)
    write_positioning_csv(path, data)
    return data


def invoke(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


@pytest.fixture
def files(tmp_path):
    f = {}
    for k, (x, y) in enumerate([(35.0, 571.0), (-35.0, 571.0), (105.0, 631.0)]):
        n = f"P{k + 1:02d}"
        f[f"b{n}"] = _circle(tmp_path / f"before_{n}.csv", n, 0.2 + 0.01 * k, (x, y, 120.0))
        f[f"a{n}"] = _circle(tmp_path / f"after_{n}.csv", n, 0.1 + 0.01 * k, (x, y, 120.0))
    f["bx_data"] = _line(tmp_path / "X.before.csv", 1.0)
    f["ax_data"] = _line(tmp_path / "X.after.csv", 0.5, seed=1)
    f["bx"], f["ax"] = tmp_path / "X.before.csv", tmp_path / "X.after.csv"
    return f


def test_circles_before_after_json(files):
    r = invoke("verify", files["aP01"], files["aP02"], files["aP03"],
               "--before", files["bP01"], "--before", files["bP02"], "--before", files["bP03"],
               "--json")
    assert r.exit_code == 0, r.output
    out = json.loads(r.stdout)
    re_after = [c["re_after_mm"] for c in out["circles"]]
    re_before = [c["re_before_mm"] for c in out["circles"]]
    assert re_after == pytest.approx([0.2, 0.22, 0.24], abs=1e-12)
    assert re_before == pytest.approx([0.4, 0.42, 0.44], abs=1e-12)
    s = out["summary"]
    assert s["re_mean_after_mm"] == pytest.approx(0.22)
    assert s["re_std_after_mm"] == pytest.approx(0.02)  # ddof = 1
    assert s["improvement_pct"] == pytest.approx(100 * (0.42 - 0.22) / 0.42)
    assert out["circles"][2]["centre_mm"] == [105.0, 631.0, 120.0]


def test_pairing_by_name_not_order(files):
    r = invoke("verify", files["aP01"], files["aP02"], "--before", files["bP02"],
               "--before", files["bP01"], "--json")
    out = json.loads(r.stdout)
    assert [c["name"] for c in out["circles"]] == ["P01", "P02"]
    assert out["circles"][0]["re_before_mm"] == pytest.approx(0.4)


def test_interferometer_figures(files):
    from dbbcal.metrology.interferometer import iso230_2, paper_range_std

    r = invoke("verify", files["ax"], "--before", files["bx"], "--json")
    assert r.exit_code == 0, r.output
    e = json.loads(r.stdout)["interferometer"]["X.after"]
    rng_a, std_a = paper_range_std(files["ax_data"])
    rng_b, _ = paper_range_std(files["bx_data"])
    assert e["range_after_mm"] == pytest.approx(rng_a) and e["std_after_mm"] == pytest.approx(std_a)
    assert e["range_before_mm"] == pytest.approx(rng_b)
    assert e["iso230_2_after"]["A_mm"] == pytest.approx(iso230_2(files["ax_data"]).A_mm)


def test_report_written_and_refused_without_force(files, tmp_path):
    out = tmp_path / "rep"
    args = ["verify", files["aP01"], files["aP02"], files["ax"], "--before", files["bP01"],
            "--before", files["bP02"], "--before", files["bx"], "--out", out, "--quiet"]
    r = invoke(*args)
    assert r.exit_code == 0, r.output
    assert r.stdout == ""
    html = (out / "report.html").read_text()
    assert html.count("<img ") == 2 + 2 + 1  # bars, map, 2 polar plots, interferometer
    assert "ISO 230-2" in html
    res = json.loads((out / "results.json").read_text())
    assert set(res) >= {"circles", "summary", "interferometer"}
    r2 = invoke(*args)
    assert r2.exit_code == 2 and "--force" in r2.output
    assert invoke(*args, "--force").exit_code == 0


def test_fail_if_worse_exit_1(files):
    r = invoke("verify", files["bP01"], "--before", files["aP01"], "--fail-if-worse")
    assert r.exit_code == 1 and "worse after than before" in r.output
    assert invoke("verify", files["aP01"], "--before", files["bP01"],
                  "--fail-if-worse").exit_code == 0


def test_bad_inputs_exit_2(files, tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("time,value\n0,1\n")
    r = invoke("verify", bad)
    assert r.exit_code == 2 and str(bad) in r.output and "angle_deg" in r.output
    r = invoke("verify", tmp_path / "missing.csv")
    assert r.exit_code == 2 and "missing.csv" in r.output
    nolen = tmp_path / "nolen.csv"
    write_circle_csv(nolen, CircleData(A, 0.01 * np.cos(np.radians(A))))
    r = invoke("verify", nolen)
    assert r.exit_code == 2 and "--length" in r.output
    assert invoke("verify", nolen, "--length", "150").exit_code == 0
    assert invoke("verify", nolen, "--length", "-1").exit_code == 2
    r = invoke("verify", files["aP01"], files["aP02"], "--before", files["bP03"])
    assert r.exit_code == 2 and "before" in r.output
    row = tmp_path / "row.csv"
    row.write_text("angle_deg,deviation_mm\n0,0.01\n1,abc\n2,0.0\n")
    r = invoke("verify", row, "--length", "150")
    assert r.exit_code == 2 and "line 3" in r.output


def test_duplicate_names_rejected(files):
    r = invoke("verify", files["aP01"], files["bP01"])
    assert r.exit_code == 2 and "P01" in r.output and "more than once" in r.output


def _campaign(folder, amp, line_scale):
    import dbbcal
    from dbbcal.campaign import Campaign, CircleTest, LineTest, write_campaign

    circles = []
    for k, (x, y) in enumerate([(35.0, 571.0), (-35.0, 631.0)]):
        dev = (amp + 0.01 * k) * np.cos(np.radians(2 * A))
        circles.append(CircleTest(name=f"P{k + 1:02d}", centre_mm=[x, y, 120.0],
                                  data=CircleData(A, dev)))
    line = LineTest(name="X", origin_mm=[0.0, 600.0, 120.0], direction=[1.0, 0.0, 0.0],
                    data=_line(folder / "tmp_X.csv", line_scale))
    (folder / "tmp_X.csv").unlink()
    camp = Campaign(robot=dbbcal.load_robot("epson-c4-a901"), bar_length_mm=150.0,
                    circles=circles, lines=[line], robot_ref="epson-c4-a901")
    return write_campaign(folder / "campaign.toml", camp, write_joints=False)


def test_campaigns_before_after(tmp_path):
    (tmp_path / "before").mkdir()
    (tmp_path / "after").mkdir()
    before = _campaign(tmp_path / "before", 0.2, 1.0)
    after = _campaign(tmp_path / "after", 0.1, 0.5)
    r = invoke("verify", after, "--before", before, "--json")
    assert r.exit_code == 0, r.output
    out = json.loads(r.stdout)
    assert [c["name"] for c in out["circles"]] == ["P01", "P02"]
    assert [c["re_after_mm"] for c in out["circles"]] == pytest.approx([0.2, 0.22])
    assert out["circles"][1]["centre_mm"] == [-35.0, 631.0, 120.0]
    assert out["summary"]["improvement_pct"] == pytest.approx(100 * (0.41 - 0.21) / 0.41)
    assert out["interferometer"]["X"]["range_after_mm"] < out["interferometer"]["X"][
        "range_before_mm"]
    bad = tmp_path / "bad.toml"
    bad.write_text((tmp_path / "after" / "campaign.toml").read_text().replace("[ballbar]",
                                                                              "[balbar]"))
    r = invoke("verify", bad)
    assert r.exit_code == 2 and "balbar" in r.output and "ballbar" in r.output


def test_workflow_calibrate_compensate_measure_verify(tmp_path):
    """The chain a cell runs, with the virtual truth standing in for the robot: calibrate
    from DBB circles, compensate each circle's joint program, 'measure' the compensated
    circles on the true robot, verify against the first measurement."""
    import dbbcal
    from dbbcal.campaign import write_campaign
    from dbbcal.campaign.paper_campaign import PAPER_CENTRES_MM, paper_campaign, paper_error_deltas
    from dbbcal.compensation.joint_correction import (
        JointProgram,
        read_program_csv,
        write_program_csv,
    )

    nom = dbbcal.load_robot("epson-c4-a901")
    true = nom.perturbed(paper_error_deltas(nom, "A1-2", "deg"))
    centres = PAPER_CENTRES_MM[[0, 9, 18, 27]]
    before = paper_campaign(samples=48, true_robot=true, centres_mm=centres)
    (tmp_path / "before").mkdir()
    toml_b = write_campaign(tmp_path / "before" / "campaign.toml", before)
    r = invoke("calibrate", toml_b, "--out", tmp_path / "cal", "--quiet")
    assert r.exit_code == 0, r.output
    model = tmp_path / "cal" / "calibrated_robot.toml"
    after = paper_campaign(samples=48, true_robot=true, centres_mm=centres)
    for c in after.circles:
        prog = tmp_path / f"{c.name}_program.csv"
        write_program_csv(prog, JointProgram(c.joints_rad))
        out = tmp_path / f"{c.name}_corrected.csv"
        r = invoke("compensate", "--model", model, "--program", prog, "--out", out,
                   "--position-only", "--quiet")
        assert r.exit_code == 0, r.output
        q = read_program_csv(out).q_rad
        p = true.fk_positions(q)  # the true robot runs the corrected program
        c.data.deviation_mm = np.linalg.norm(p - c.centre_mm, axis=1) - after.bar_length_mm
        c.data.joints_deg = np.degrees(q)
        c.joints_rad = q
    (tmp_path / "after").mkdir()
    toml_a = write_campaign(tmp_path / "after" / "campaign.toml", after)
    r = invoke("verify", toml_a, "--before", toml_b, "--json", "--fail-if-worse")
    # one of the four circles' RE is larger after (its eccentricity, below): a worsening
    # in any judged class fails --fail-if-worse and is a warning (issue 23)
    assert r.exit_code == 1 and "RE got worse on 1 of 4 circles" in r.stderr, r.output
    out = json.loads(r.stdout)
    assert any("RE got worse on 1 of 4 circles" in w for w in out["warnings"])
    s = out["summary"]
    assert s["re_mean_before_mm"] > 0.05
    # noise-free and geometric only: the compensated circles are round (ISO 230-4 G about
    # their own centre) to what the identifiable span leaves, below a micrometre ...
    assert max(c["G_after_mm"] for c in out["circles"]) < 1e-3
    assert min(c["G_before_mm"] for c in out["circles"]) > 0.01
    # ... but they sit off the centre ball by the true robot's rigid offset: a bar cannot
    # tell a shift of the robot from a shift of its centre balls, and the default leaves
    # that placement at the nominal's (issue 9 item 4: what the bar never measured is not
    # applied), so RE about the nominal centre keeps that eccentricity (measured: 130 ->
    # 123 um here) while G, about each circle's own centre, is what the calibration fixes
    assert s["re_mean_after_mm"] < s["re_mean_before_mm"]


def test_position_data_and_single_run_interferometer(tmp_path):
    """Laser-tracker style x_mm, y_mm circles are evaluated about their centre; an
    interferometer file with one run per direction gives range/std but no ISO 230-2."""
    t = np.radians(A)
    r = 150.0 + 0.05 * np.cos(3 * t)
    xy = np.column_stack([35.0 + r * np.cos(t), 571.0 + r * np.sin(t)])
    meta = CircleMeta(name="T1", centre_mm=np.array([35.0, 571.0, 120.0]),
                      nominal_length_mm=150.0)
    p = tmp_path / "t1.csv"
    write_circle_csv(p, CircleData(A, xyz_mm=xy, meta=meta))
    tg = np.repeat([0.0, 100.0], 2)
    data = PositioningData(tg, tg + np.array([0.01, 0.0, 0.02, 0.01]), [1, -1, 1, -1], [1] * 4)
    x = tmp_path / "x.csv"
    write_positioning_csv(x, data)
    res = invoke("verify", p, x, "--json")
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    assert out["circles"][0]["re_after_mm"] == pytest.approx(0.1, abs=1e-9)
    e = out["interferometer"]["x"]
    assert e["range_after_mm"] == pytest.approx(0.02) and e["iso230_2_after"] is None
    assert "at least 2" in e["iso230_2_after_note"]
