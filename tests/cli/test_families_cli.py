"""A model file with each parameter family through ``compensate``, ``robot fk``,
``robot export``, ``simulate measure`` and ``verify`` (issue 22)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import tomli_w
from click.testing import CliRunner

import dbbcal
from dbbcal.cli import main
from dbbcal.compensation.calibrated_robot import families_doc, read_calibrated
from dbbcal.identification.families.bases import TOOL_POINT
from dbbcal.identification.families.spec import (
    ComplianceFamily,
    FittedFamily,
    LostMotionFamily,
    TransmissionFamily,
)
from dbbcal.kinematics.robot_file import robot_to_dict

FAMILIES = {
    "compliance": FittedFamily(
        ComplianceFamily(pairs=((2, 4), (2, TOOL_POINT), (3, 6), (3, TOOL_POINT)),
                         payload_joints=(2, 3)),
        np.array([120.0, 40.0, 60.0, 20.0, 25.0, 30.0]), np.full(6, 3.0)),
    "transmission": FittedFamily(
        TransmissionFamily(terms=((1, 1.0), (2, 2.0), (3, 3.0))),
        np.array([40.0, -25.0, 60.0, 10.0, -30.0, 20.0]), np.full(6, 1.5)),
    # the virtual cell's own lost motion (0.75 arcmin on joints 1-3, 1 on the wrist)
    "lost_motion": FittedFamily(
        LostMotionFamily(joints=(1, 2, 3, 4, 5), transition_rad=2.2e-4),
        np.array([218.0, 218.0, 218.0, 291.0, 291.0]), np.full(5, 5.0)),
}
PROGRAM = "name,q1,q2,q3,q4,q5,q6\nA,0,-40,10,0,40,90\nB,10,-35,15,5,30,90\nC,-10,-45,5,-5,45,90\n"


def run(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


@pytest.fixture(scope="module")
def cell(tmp_path_factory):
    d = tmp_path_factory.mktemp("fam")
    r = run("simulate", "campaign", "--out", d / "cell", "--planes", "1,12", "--seed", "3",
            "--quiet")
    assert r.exit_code == 0, r.output
    return d


def _model(tmp_path, name):
    doc = robot_to_dict(dbbcal.load_robot("epson-c4-a901").perturbed({"a2": 0.05}))
    doc["name"] = f"EPSON with {name}"
    doc["calibration"] = {"observation_kinds": ["dbb"]}
    doc["families"] = families_doc([FAMILIES[name]])
    path = tmp_path / f"{name}.toml"
    path.write_text(tomli_w.dumps(doc))
    return path


@pytest.mark.parametrize("name", sorted(FAMILIES))
def test_compensate_and_robot_fk_with_each_family(name, tmp_path):
    model = _model(tmp_path, name)
    assert read_calibrated(model).family_names == [name]
    prog, out = tmp_path / "p.csv", tmp_path / "p_cal.csv"
    prog.write_text(PROGRAM)
    r = run("compensate", "--model", model, "--nominal", "epson-c4-a901", "--program", prog,
            "--out", out, "--payload", "2", "--full-pose", "--json")
    assert r.exit_code == 0, r.output
    s = json.loads(r.stdout)
    assert s["families"] == [name] and s["payload_kg"] == 2.0 and s["corrected"] == 3
    # the compensated program under the calibrated model (its families included) is the
    # original program under the nominal one
    r1 = run("robot", "fk", model, "--program", out, "--payload", "2", "--json")
    r0 = run("robot", "fk", "epson-c4-a901", "--program", prog, "--json")
    assert r1.exit_code == 0 and r0.exit_code == 0, r1.output + r0.output
    got = np.array([p["xyz_mm"] for p in json.loads(r1.output)])
    want = np.array([p["xyz_mm"] for p in json.loads(r0.output)])
    assert np.abs(got - want).max() < 1e-6
    # without its families the same program lands elsewhere (by micrometres)
    geo = tmp_path / "geo.toml"
    r = run("robot", "export", model, "--toml", geo)
    assert r.exit_code == 0, r.output
    assert read_calibrated(geo).family_names == [name]       # TOML keeps them
    r = run("robot", "export", model, "--urdf", tmp_path / "m.urdf")
    assert r.exit_code == 0 and "URDF cannot hold them" in r.output


def test_payload_without_compliance_is_a_note(tmp_path):
    model = _model(tmp_path, "transmission")
    prog = tmp_path / "p.csv"
    prog.write_text(PROGRAM)
    r = run("compensate", "--model", model, "--nominal", "epson-c4-a901", "--program", prog,
            "--out", tmp_path / "o.csv", "--payload", "3")
    assert r.exit_code == 0 and "changes nothing" in r.output
    r = run("compensate", "--model", model, "--nominal", "epson-c4-a901", "--program", prog,
            "--out", tmp_path / "o2.csv", "--payload", "-1")
    assert r.exit_code == 2 and "--payload" in r.output


def test_measure_and_verify_with_the_cells_lost_motion(cell, tmp_path):
    """The cell's own lost motion as a model family on its true-geometry-free nominal:
    simulate measure compensates every circle with it, and verify reads the result."""
    model = _model(tmp_path, "lost_motion")
    r = run("simulate", "measure", "--robot-from", cell / "cell", "--model", model,
            "--out", tmp_path / "after", "--json")
    assert r.exit_code == 0, r.output
    assert json.loads(r.stdout)["compensated"] is True
    r = run("verify", tmp_path / "after" / "campaign.toml", "--before",
            cell / "cell" / "campaign.toml", "--json", "--quiet")
    assert r.exit_code == 0, r.output
    s = json.loads(r.stdout)                 # (the warnings go to stderr)
    assert len(s["circles"]) == 4 and set(s["interferometer"]) == {"X", "Y"}



def test_the_lost_motion_compensation_follows_each_circles_direction(cell, tmp_path):
    """The cell's true geometry with and without its own lost motion as a family: the
    family takes G down by about half on every circle, CW as much as CCW (measured: 210
    -> 105-127 um; the cell's servo lag, transmission error and compliance remain, so the
    bound is 0.75). The flank follows the order the robot runs the knots, reversed on a
    CW circle: taken in CCW order on every circle, the CW circles got the lost motion
    added twice instead of taken off (G 210 -> 350-363 um)."""
    true = dbbcal.load_robot(cell / "cell" / "true_robot.toml")
    models = {}
    for key, families in (("geometry", None), ("lost motion", [FAMILIES["lost_motion"]])):
        doc = robot_to_dict(true)
        doc["name"] = f"the cell's geometry, {key}"
        if families:
            doc["calibration"] = {"observation_kinds": ["dbb"]}
            doc["families"] = families_doc(families)
        models[key] = tmp_path / f"{key.replace(' ', '_')}.toml"
        models[key].write_text(tomli_w.dumps(doc))
    g = {}
    for key, model in models.items():
        out = tmp_path / key.replace(" ", "_")
        r = run("simulate", "measure", "--robot-from", cell / "cell", "--model", model,
                "--out", out, "--quiet")
        assert r.exit_code == 0, r.output
        r = run("verify", out / "campaign.toml", "--before", cell / "cell" / "campaign.toml",
                "--json", "--quiet")
        assert r.exit_code == 0, r.output
        report = json.loads(r.stdout)                 # (the warnings go to stderr)
        g[key] = {c["name"]: c["G_after_mm"] for c in report["circles"]}
    assert {n.split("-")[-1] for n in g["lost motion"]} == {"ccw", "cw"}
    for name, value in g["lost motion"].items():
        assert value < 0.75 * g["geometry"][name], (name, value, g["geometry"][name])


def test_compensate_and_robot_fk_with_a_net_torque_flank(tmp_path):
    """A lost motion whose joint 2 and 5 flanks follow the net torque (issue 22): the
    compensated program under the calibrated model is the program under the nominal, and
    the net law changes the correction against the motion's flank on a joint loaded
    beyond its level."""
    spec = LostMotionFamily(joints=(1,), transition_rad=2.2e-4,
                            torque_points={2: ((4, 1.0), (TOOL_POINT, 1.0)),
                                           5: ((TOOL_POINT, 1.0),)},
                            net_joints=(2, 5), friction={2: 5.0, 5: 0.05})
    fam = FittedFamily(spec, np.array([218.0, 300.0, 291.0]), np.full(3, 5.0))
    outs = {}
    for key, f in (("net", fam), ("motion", FittedFamily(spec.with_friction(
            {2: np.inf, 5: np.inf}), fam.values, fam.std))):
        doc = robot_to_dict(dbbcal.load_robot("epson-c4-a901").perturbed({"a2": 0.05}))
        doc["families"] = families_doc([f])
        model = tmp_path / f"{key}.toml"
        model.write_text(tomli_w.dumps(doc))
        prog, out = tmp_path / "p.csv", tmp_path / f"p_{key}.csv"
        prog.write_text(PROGRAM)
        r = run("compensate", "--model", model, "--nominal", "epson-c4-a901", "--program",
                prog, "--out", out, "--full-pose", "--json")
        assert r.exit_code == 0, r.output
        r1 = run("robot", "fk", model, "--program", out, "--json")
        r0 = run("robot", "fk", "epson-c4-a901", "--program", prog, "--json")
        assert r1.exit_code == 0 and r0.exit_code == 0, r1.output + r0.output
        got = np.array([p["xyz_mm"] for p in json.loads(r1.output)])
        want = np.array([p["xyz_mm"] for p in json.loads(r0.output)])
        assert np.abs(got - want).max() < 1e-6
        outs[key] = np.loadtxt(out, delimiter=",", skiprows=1, usecols=range(1, 7))
    assert read_calibrated(tmp_path / "net.toml").families[0].spec.net_joints == (2, 5)
    # joint 2 of the program is loaded far beyond 5 N m per unit weight: the load's flank,
    # not the motion's, so the two corrections differ (by tens of urad)
    assert np.abs(outs["net"] - outs["motion"]).max() > 1e-3


def test_the_lost_motion_flank_option_reaches_the_fit(cell, tmp_path):
    """``--lost-motion-flank net`` gives the lost motion's trial net-torque terms on the
    gravity-loaded joints and is recorded; the default tries the superposed terms; a bad
    value is refused as bad input."""
    terms, recorded = {}, {}
    for law in ("superposed", "net"):
        out = tmp_path / law
        r = run("calibrate", cell / "cell" / "campaign.toml", "--out", out, "--families",
                "lost_motion", "--quiet", *(("--lost-motion-flank", law) if law == "net"
                                            else ()))
        assert r.exit_code == 0, r.output
        res = json.loads((out / "results.json").read_text())
        recorded[law] = res["options"]["lost_motion_flank"]
        (trial,) = [t for t in res["trust"]["cross_validation"]["families"]
                    if t["family"] == "lost_motion"]
        terms[law] = trial["terms"]
    assert recorded == {"superposed": "superposed", "net": "net"}
    assert not any(t.endswith(":net") for t in terms["superposed"])
    assert {"lost_motion:j2:net", "lost_motion:j3:net"} <= set(terms["net"])
    assert "lost_motion:j2" in terms["superposed"] and "lost_motion:j2" not in terms["net"]
    r = run("calibrate", cell / "cell" / "campaign.toml", "--out", tmp_path / "bad",
            "--lost-motion-flank", "gross", "--quiet")
    assert r.exit_code == 2 and "--lost-motion-flank" in r.output
    assert not (tmp_path / "bad").exists()
