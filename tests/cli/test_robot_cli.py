"""``dbbcal robot list|show|check|fk``: success and bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner

import dbbcal
from dbbcal.cli import main


def run(*args):
    return CliRunner().invoke(main, list(args), catch_exceptions=False)


def test_list_json_and_text():
    r = run("robot", "list", "--json")
    assert r.exit_code == 0
    assert json.loads(r.output) == dbbcal.list_presets()
    r = run("robot", "list")
    assert "epson-c4-a901" in r.output and "EPSON C4-A901" in r.output
    lines = r.output.splitlines()            # one preset a line, in list order
    assert [ln.split()[0] for ln in lines] == dbbcal.list_presets()
    assert len(dbbcal.list_presets()) >= 10


def test_show_prints_velocities_and_the_controller_table():
    s = json.loads(run("robot", "show", "fanuc-lrmate200id", "--json").output)
    assert s["joints"][0]["velocity_deg_s"] == pytest.approx(450.0, rel=1e-15)
    assert "velocity_deg_s" not in s["joints"][2]
    assert s["controller"] == {"sign": [1, 1, -1, -1, -1, -1],
                               "coupling": [{"joint": 3, "from": 2, "factor": -1.0}]}
    text = run("robot", "show", "fanuc-lrmate200id").output
    assert "q3 += -1 * c2" in text and "1000" in text
    assert json.loads(run("robot", "show", "ur5e", "--json").output)["controller"] is None


def test_show_json_matches_model():
    r = run("robot", "show", "epson-c4-a901", "--json")
    assert r.exit_code == 0
    s = json.loads(r.output)
    model = dbbcal.load_robot("epson-c4-a901")
    assert s["n_joints"] == 6 and s["n_params"] == len(model.param_names)
    assert [p["name"] for p in s["params"]] == model.param_names
    assert s["joints"][1]["convention"] == "hayati" and "beta_deg" in s["joints"][1]
    assert s["tool_at_zero"]["xyz_mm"] == pytest.approx([0.0, 650.13, 720.0], abs=1e-9)
    d1 = next(p for p in s["params"] if p["name"] == "d1")
    assert d1 == {"name": "d1", "value": 320.0, "unit": "mm"}


def test_show_text():
    r = run("robot", "show", "puma560-mdh")
    assert r.exit_code == 0 and "mdh" in r.output and "tool point at q = 0" in r.output


def test_fk_matches_library_in_degrees_and_radians():
    model = dbbcal.load_robot("epson-c4-a901")
    q = np.array([10.0, 20.0, -30.0, 5.0, 45.0, 60.0])
    r = run("robot", "fk", "epson-c4-a901", "--q", ",".join(map(str, q)), "--json")
    assert r.exit_code == 0
    out = json.loads(r.output)
    T = model.fk(np.radians(q))
    assert np.allclose(out["matrix"], T, atol=1e-12)
    assert out["xyz_mm"] == pytest.approx(T[:3, 3].tolist(), abs=1e-12)
    r2 = run("robot", "fk", "epson-c4-a901", "--rad", "--q", ",".join(map(str, np.radians(q))),
             "--q", "0,0,0,0,0,0", "--json")
    both = json.loads(r2.output)
    assert len(both) == 2 and np.allclose(both[0]["matrix"], T, atol=1e-12)
    assert both[1]["xyz_mm"] == pytest.approx([0.0, 650.13, 720.0], abs=1e-9)


def test_check_file_roundtrip(tmp_path):
    p = tmp_path / "r.toml"
    dbbcal.load_robot("ur5e").perturbed({"a2": 0.123}).to_toml(p)
    r = run("robot", "check", str(p), "--json")
    assert r.exit_code == 0
    out = json.loads(r.output)
    assert out["ok"] and out["roundtrip_identical"] and out["n_joints"] == 6
    assert run("robot", "check", str(p), "--quiet").output == ""


@pytest.mark.parametrize("verb", ["show", "check"])
def test_unknown_robot_exit_2(verb):
    r = CliRunner().invoke(main, ["robot", verb, "no-such-robot"])
    assert r.exit_code == 2
    assert "no-such-robot" in r.output and "presets" in r.output


def test_bad_robot_file_names_key_and_fix(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text('angle_unit = "deg"\n[[joints]]\nconvention = "dh"\ntheta = 0.0\n'
                 'a = 1.0\nalpha = 0.0\nd = 0.0\nlenght = 3\n')
    r = CliRunner().invoke(main, ["robot", "check", str(p)])
    assert r.exit_code == 2
    assert str(p) in r.output and "lenght" in r.output and "joint 1" in r.output


@pytest.mark.parametrize("q", ["1,2,3", "a,b,c,d,e,f", "0,0,0,0,0,nan"])
def test_fk_bad_joint_vector_exit_2(q):
    r = CliRunner().invoke(main, ["robot", "fk", "epson-c4-a901", "--q", q])
    assert r.exit_code == 2
    assert "--q" in r.output and "6 comma-separated" in r.output


def test_help_has_examples():
    for verb in ("list", "show", "check", "fk"):
        r = run("robot", verb, "--help")
        assert r.exit_code == 0 and "dbbcal robot" in r.output and "Example" in r.output


def test_fk_of_a_program(tmp_path):
    from dbbcal.compensation.joint_correction import JointProgram, write_program_csv

    model = dbbcal.load_robot("epson-c4-a901")
    q = np.radians([[0, -30, 60, 0, 60, 0], [10, -20, 50, 5, 40, 10]])
    prog = tmp_path / "p.csv"
    write_program_csv(prog, JointProgram(q, names=["a", "b"]))
    r = run("robot", "fk", "epson-c4-a901", "--program", str(prog))
    assert r.exit_code == 0
    lines = r.output.splitlines()
    assert lines[0] == "name,x_mm,y_mm,z_mm,roll_deg,pitch_deg,yaw_deg"
    row = lines[2].split(",")
    assert row[0] == "b"
    assert [float(v) for v in row[1:4]] == pytest.approx(model.fk(q[1])[:3, 3].tolist(),
                                                         abs=1e-9)
    out = tmp_path / "poses.csv"
    assert run("robot", "fk", "epson-c4-a901", "--program", str(prog), "--out",
               str(out)).exit_code == 0
    assert out.read_text() == r.output
    again = CliRunner().invoke(main, ["robot", "fk", "epson-c4-a901", "--program", str(prog),
                                      "--out", str(out)])
    assert again.exit_code == 2 and "--force" in again.output
    js = json.loads(run("robot", "fk", "epson-c4-a901", "--program", str(prog),
                        "--json").output)
    assert [p["name"] for p in js] == ["a", "b"]
    both = CliRunner().invoke(main, ["robot", "fk", "epson-c4-a901", "--program", str(prog),
                                     "--q", "0,0,0,0,0,0"])
    assert both.exit_code == 2
    none = CliRunner().invoke(main, ["robot", "fk", "epson-c4-a901"])
    assert none.exit_code == 2 and "--q" in none.output


def test_fk_of_a_named_tool_point(tmp_path):
    from dbbcal.compensation.joint_correction import JointProgram, write_program_csv

    model = dbbcal.load_robot("epson-c4-a901").with_tool_points({"SMR1": [0.0, 40.0, -25.0]})
    model.to_toml(tmp_path / "r.toml")
    q = np.radians([[0, -30, 60, 0, 60, 0], [10, -20, 50, 5, 40, 10]])
    prog = tmp_path / "p.csv"
    write_program_csv(prog, JointProgram(q, names=["a", "b"]))
    js = json.loads(run("robot", "fk", str(tmp_path / "r.toml"), "--program", str(prog),
                        "--point", "SMR1", "--json").output)
    t = model.fk(q)
    want = np.einsum("nij,j->ni", t[:, :3, :3], [0.0, 40.0, -25.0]) + t[:, :3, 3]
    np.testing.assert_allclose([p["xyz_mm"] for p in js], want, atol=1e-9)
    tool = json.loads(run("robot", "fk", str(tmp_path / "r.toml"), "--program", str(prog),
                          "--json").output)
    assert np.abs(np.array(tool[0]["xyz_mm"]) - want[0]).max() > 10.0
    bad = CliRunner().invoke(main, ["robot", "fk", str(tmp_path / "r.toml"), "--q",
                                    "0,0,0,0,0,0", "--point", "SMR9"])
    assert bad.exit_code == 2 and "SMR9" in bad.output and "SMR1" in bad.output
