"""The front door (issue 23, item 4): every verb takes --quiet and --json (``dbbcal
design`` had no --quiet); joints say their unit in the API's argument names (``compensate``
took radians while every file is in degrees); the guide's files ship in examples/."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import click
import numpy as np
import pytest
from click.testing import CliRunner

import dbbcal
from dbbcal.cli import main
from dbbcal.errors import InputError

ROOT = Path(__file__).resolve().parents[2]
GOLDEN = ROOT / "tests" / "data" / "golden-campaign"


def _verbs() -> dict[str, click.Command]:
    ctx = click.Context(main)
    out = {}

    def walk(cmd, path):
        if isinstance(cmd, click.Group):
            for name in cmd.list_commands(ctx):
                walk(cmd.get_command(ctx, name), [*path, name])
        else:
            out[" ".join(path)] = cmd

    walk(main, [])
    return out


def test_every_verb_has_quiet_and_json():
    verbs = _verbs()
    assert {"design", "identifiability", "circle evaluate", "robot fk"} <= set(verbs)
    missing = {name: sorted({"--quiet", "--json"} - {o for p in cmd.params for o in p.opts})
               for name, cmd in verbs.items()}
    assert not {k: v for k, v in missing.items() if v}, missing


def _runner() -> CliRunner:
    try:
        return CliRunner(mix_stderr=False)
    except TypeError:
        return CliRunner()


QUIET_RUNS = [
    ["robot", "list"],
    ["robot", "show", "epson-c4-a901"],
    ["robot", "fk", "epson-c4-a901", "--q", "0,-30,60,0,60,0"],
    ["robot", "export", "epson-c4-a901", "--toml", "{tmp}/r.toml"],
    ["identifiability", str(GOLDEN / "campaign.toml")],
    ["circle", "evaluate", str(GOLDEN / "P01-ccw.csv")],
]


@pytest.mark.parametrize("args", QUIET_RUNS, ids=lambda a: " ".join(a[:2]))
def test_quiet_prints_nothing_and_json_prints_json(args, tmp_path):
    args = [a.replace("{tmp}", str(tmp_path)) for a in args]
    loud = _runner().invoke(main, args)
    assert loud.exit_code == 0 and loud.stdout.strip(), loud.output
    if "export" in args:
        (tmp_path / "r.toml").unlink()
    quiet = _runner().invoke(main, [*args, "--quiet"])
    assert quiet.exit_code == 0 and quiet.stdout == "", quiet.output
    if "export" in args:
        (tmp_path / "r.toml").unlink()
    as_json = _runner().invoke(main, [*args, "--quiet", "--json"])
    assert as_json.exit_code == 0
    json.loads(as_json.stdout)


@pytest.mark.slow
def test_design_is_quiet_with_quiet(tmp_path):
    r = _runner().invoke(main, ["design", "epson-c4-a901", "--out", str(tmp_path / "d"),
                                "--quiet"])
    assert r.exit_code == 0 and r.stdout == "" and (tmp_path / "d" / "design.json").exists()


def test_joints_say_their_unit_and_the_old_name_still_means_radians():
    model = dbbcal.load_robot("epson-c4-a901")
    deg = np.array([[0.0, -30.0, 60.0, 0.0, 60.0, 0.0], [10.0, -20.0, 45.0, 5.0, 30.0, 90.0]])
    rad = np.radians(deg)
    ref = model.fk(rad)
    assert np.array_equal(model.fk(q_rad=rad), ref)
    assert np.allclose(model.fk(q_deg=deg), ref, rtol=0, atol=1e-12)
    for method in ("fk_positions", "param_jacobian", "pose_param_jacobian", "joint_jacobian"):
        f = getattr(model, method)
        assert np.allclose(f(q_deg=deg), f(rad), rtol=0, atol=1e-9), method
    with pytest.warns(DeprecationWarning, match=r"q= is deprecated: it means radians"):
        old = model.fk(q=rad)
    assert np.array_equal(old, ref)
    with pytest.raises(InputError, match="exactly one of q_rad"):
        model.fk(rad, q_deg=deg)
    with pytest.raises(InputError, match="exactly one of q_rad"):
        model.fk()
    sol = model.ik(ref[0], q0_deg=deg[0] + 1.0)
    assert np.allclose(np.degrees(sol), deg[0], atol=1e-6)
    with pytest.warns(DeprecationWarning, match="q0= is deprecated"):
        model.ik(ref[0], q0=rad[0])


def test_a_prismatic_joint_stays_in_mm_under_q_deg():
    from dbbcal.arguments import joints_argument

    q = joints_argument("t", [False, True], q_deg=[90.0, 25.0])
    assert q[0] == pytest.approx(np.pi / 2) and q[1] == 25.0


def test_compensate_takes_degrees_or_radians_by_name(tmp_path):
    cal_model = dbbcal.load_robot("epson-c4-a901").perturbed({"a2": 0.1, "d4": -0.05})
    nominal = dbbcal.load_robot("epson-c4-a901")
    deg = np.array([[0.0, -30.0, 60.0, 0.0, 60.0, 0.0], [10.0, -20.0, 45.0, 5.0, 30.0, 90.0]])
    by_deg = dbbcal.compensate(cal_model, q_deg=deg, nominal=nominal)
    by_rad = dbbcal.compensate(cal_model, q_rad=np.radians(deg), nominal=nominal)
    assert np.allclose(by_deg.program.q_rad, by_rad.program.q_rad, rtol=0, atol=1e-12)
    with pytest.warns(DeprecationWarning, match="say so with q_rad="):
        old = dbbcal.compensate(cal_model, np.radians(deg), nominal=nominal)
    assert np.array_equal(old.program.q_rad, by_rad.program.q_rad)
    with pytest.raises(InputError, match="not both"):
        dbbcal.compensate(cal_model, ROOT / "examples" / "weld_path.csv", nominal=nominal,
                          q_deg=deg)
    # the guide's program ships in examples/ and reads as the degrees it holds
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        from_file = dbbcal.compensate(cal_model, ROOT / "examples" / "weld_path.csv",
                                      nominal=nominal)
    rows = np.loadtxt(ROOT / "examples" / "weld_path.csv", delimiter=",", skiprows=1,
                      usecols=range(1, 7))
    same = dbbcal.compensate(cal_model, q_deg=rows, nominal=nominal)
    assert np.allclose(from_file.program.q_rad, same.program.q_rad, rtol=0, atol=1e-12)


def test_the_guides_files_ship_in_examples():
    import re

    guide = (ROOT / "docs" / "user-guide.md").read_text(encoding="utf-8")
    blocks = "\n".join(re.findall(r"```bash\n(.*?)```", guide, re.S))
    for path in re.findall(r"(examples/[\w./$-]+)", blocks):
        assert (ROOT / path.rstrip(".")).exists(), path
    assert "--program examples/weld_path.csv" in blocks
