"""``dbbcal simulate measure``: the closed loop on the robot that wrote a campaign."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner

from dbbcal.cli import main
from dbbcal.errors import InputError
from dbbcal.metrology.circle_io import read_circle_csv


def run(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


@pytest.fixture(scope="module")
def cell(tmp_path_factory):
    d = tmp_path_factory.mktemp("cl")
    r = run("simulate", "campaign", "--out", d / "cell", "--planes", "1,12", "--seed", "3",
            "--quiet")
    assert r.exit_code == 0, r.output
    return d


def test_nominal_again_reproduces_the_campaign(cell):
    """Without a model the same commands run on the same robot: the readings differ only
    by the reading noise (0.35 um per reading, so the difference has 0.5 um)."""
    r = run("simulate", "measure", "--robot-from", cell / "cell", "--out", cell / "again",
            "--quiet")
    assert r.exit_code == 0, r.output
    for name in ("P01-ccw", "P12-cw"):
        a = read_circle_csv(cell / "cell" / f"{name}.csv")
        b = read_circle_csv(cell / "again" / f"{name}.csv")
        np.testing.assert_array_equal(a.joints_deg, b.joints_deg)
        diff = a.deviation_mm - b.deviation_mm
        assert 0.2e-3 < np.std(diff) < 0.8e-3 and np.abs(diff).max() < 3e-3
    # the virtual cell's effects were taken from the folder: with every effect off the
    # same robot gives other readings (the test above would fail)
    truth = json.loads((cell / "cell" / "truth.json").read_text())
    assert truth["cell"]["effects"]["backlash"]["enabled"] is True


def test_verify_after_compensation(cell):
    """calibrate -> measure again with compensated commands -> verify: the loop of
    docs/user-guide.md, on the virtual cell."""
    r = run("calibrate", cell / "cell" / "campaign.toml", "--out", cell / "cal", "--quiet",
            "--noise", "0.02", "--max-std", "0.01")
    assert r.exit_code == 0, r.output
    r = run("simulate", "measure", "--robot-from", cell / "cell", "--model",
            cell / "cal" / "calibrated_robot.toml", "--out", cell / "after", "--json")
    assert r.exit_code == 0, r.output
    assert json.loads(r.output)["compensated"] is True
    r = run("verify", cell / "after" / "campaign.toml", "--before",
            cell / "cell" / "campaign.toml", "--json", "--quiet")
    assert r.exit_code == 0, r.output
    s = json.loads(r.output)
    assert len(s["circles"]) == 4 and set(s["interferometer"]) == {"X", "Y"}
    # measured, not predicted: the compensated circles are rounder on this cell
    assert s["summary"]["re_mean_after_mm"] < s["summary"]["re_mean_before_mm"]


def test_program_to_iso9283(cell, tmp_path):
    prog = tmp_path / "p.csv"
    prog.write_text("name,q1,q2,q3,q4,q5,q6\nA,0,-40,10,0,40,90\nB,10,-35,15,0,30,90\n"
                    "C,-10,-45,5,0,45,90\n")
    out = tmp_path / "poses.csv"
    r = run("simulate", "measure", "--robot-from", cell / "cell", "--program", prog,
            "--cycles", "4", "--out", out)
    assert r.exit_code == 0, r.output
    r = run("verify", "--iso9283", out, "--json")
    assert r.exit_code == 0, r.output
    res = json.loads(r.output)["iso9283"]
    assert [p["pose"] for p in res["poses"]] == ["A", "B", "C"]
    # the robot's geometric errors (0.2 mm, 0.03 deg) put the poses tenths of a mm off;
    # the repeatability (1.5 arcsec per joint) is some um
    assert all(0.05 < p["AP_mm"] < 3.0 for p in res["poses"])
    assert all(0.0005 < p["RP_mm"] < 0.05 for p in res["poses"])
    r = run("simulate", "measure", "--robot-from", cell / "cell", "--program", prog, "--out",
            out)
    assert r.exit_code == 2 and "already exists" in r.output


def test_not_a_virtual_folder(tmp_path):
    from dbbcal.simulate.closed_loop import load_virtual_cell

    with pytest.raises(InputError, match=r"no truth\.json"):
        load_virtual_cell(tmp_path)
