"""``dbbcal compensate --program`` with controller programs: outputs, names, --details,
--json, and what is refused."""

from __future__ import annotations

import csv
import io
import json
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

import dbbcal
from dbbcal.cli import main

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "examples" / "programs"
sys.path.insert(0, str(ROOT / "tests" / "compensation"))

from program_helpers import calibrated_from  # noqa: E402

KUKA = str(EXAMPLES / "kuka-kr6-r900.toml")
pytestmark = pytest.mark.xdist_group("cli-compensate_programs")
"""Keeps this module on one xdist worker: its ``krl_corrected`` and ``spel_corrected``
are computed once."""


def _model(tmp_path, robot, kinds=None) -> Path:
    path = tmp_path / "cal" / "calibrated_robot.toml"
    path.parent.mkdir(exist_ok=True)
    calibrated_from(dbbcal.load_robot(robot), 5, kinds).to_toml(path)
    return path


def _run(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


def _krl_copy(tmp_path) -> Path:
    folder = tmp_path / "krl"
    shutil.copytree(EXAMPLES / "krl", folder)
    return folder


def _krl_args(tmp_path) -> tuple[list, Path]:
    """``compensate`` of a copy of the example KRL pair with the seed-5 calibrated KUKA,
    without --out, and the copy's folder."""
    folder = _krl_copy(tmp_path)
    return (["compensate", "--model", _model(tmp_path, KUKA), "--nominal", KUKA, "--program",
             folder / "weld_seam.src", "--frames", folder / "$config.dat"], folder)


@pytest.fixture(scope="module")
def krl_corrected(tmp_path_factory) -> Path:
    """The example KRL pair (weld_seam.src with the example's $config.dat) compensated
    once with the seed-5 calibrated KUKA: the folder ``corrected`` it was written to.
    Read-only: the tests that compare with this first run read it or copy it (the model
    file of every test holds the same seeded robot, so their runs are comparable)."""
    base = tmp_path_factory.mktemp("krl-run")
    args, _ = _krl_args(base)
    r = _run(*args, "--out", base / "corrected")
    assert r.exit_code == 0, r.output
    return base / "corrected"


@pytest.fixture(scope="module")
def spel_corrected(tmp_path_factory) -> Path:
    """The example SPEL+ program (dbb_cell.prg, loading dbb_cell.pts) compensated once with
    the seed-5 calibrated EPSON: its output folder. Read-only."""
    base = tmp_path_factory.mktemp("spel-run")
    r = _run("compensate", "--model", _model(base, "epson-c4-a901"), "--nominal",
             "epson-c4-a901", "--program", EXAMPLES / "spel" / "dbb_cell.prg", "--out",
             base / "spel")
    assert r.exit_code == 0, r.output
    return base / "spel"


def test_krl_pair_is_written_under_its_module_names(tmp_path, krl_corrected):
    model = _model(tmp_path, KUKA)
    folder = _krl_copy(tmp_path)
    frames = folder / "$config.dat"
    assert sorted(p.name for p in krl_corrected.iterdir()) == ["weld_seam.dat",
                                                               "weld_seam.src"]
    # the .dat given instead of the .src: the same pair, the same bytes
    r2 = _run("compensate", "--model", model, "--nominal", KUKA, "--program",
              folder / "weld_seam.dat", "--frames", frames, "--out", tmp_path / "c2")
    assert r2.exit_code == 0, r2.output
    for name in ("weld_seam.src", "weld_seam.dat"):
        assert (tmp_path / "c2" / name).read_bytes() == (krl_corrected / name).read_bytes()
    # --out naming the .src puts both beside it; another name is refused
    r3 = _run("compensate", "--model", model, "--nominal", KUKA, "--program",
              folder / "weld_seam.src", "--frames", frames, "--out",
              tmp_path / "c3" / "weld_seam.src")
    assert r3.exit_code == 0 and (tmp_path / "c3" / "weld_seam.dat").exists()
    r4 = _run("compensate", "--model", model, "--nominal", KUKA, "--program",
              folder / "weld_seam.src", "--frames", frames, "--out",
              tmp_path / "c4" / "weld_corrected.src")
    assert r4.exit_code == 2 and "names its files require" in r4.output
    assert not (tmp_path / "c4").exists()


def test_nothing_the_user_had_is_overwritten(tmp_path, krl_corrected):
    """An input file is never an output; an earlier run's files (a copy of
    ``krl_corrected``, the run of these arguments) are replaced only with --force."""
    args, folder = _krl_args(tmp_path)
    r = _run(*args, "--out", folder)
    assert r.exit_code == 2 and "an input file" in r.output
    out = tmp_path / "o"
    shutil.copytree(krl_corrected, out)
    before = (out / "weld_seam.dat").read_bytes()
    r = _run(*args, "--out", out)
    assert r.exit_code == 2 and "--force" in r.output
    assert _run(*args, "--out", out, "--force").exit_code == 0
    assert (out / "weld_seam.dat").read_bytes() == before


def test_outputs_are_refused_before_the_correction_is_computed(tmp_path, krl_corrected,
                                                               monkeypatch):
    """An existing --out (without --force), an input as --out and --details on an output
    are refused once the program is read, before the correction's work."""
    import dbbcal.workflow.program_compensation as flow

    def no_correction(*args, **kwargs):
        raise AssertionError("the correction ran before the outputs were checked")

    monkeypatch.setattr(flow, "correct_program", no_correction)
    args, folder = _krl_args(tmp_path)
    r = _run(*args, "--out", folder)
    assert r.exit_code == 2 and "an input file" in r.output
    out = tmp_path / "o"
    shutil.copytree(krl_corrected, out)
    r = _run(*args, "--out", out)
    assert r.exit_code == 2 and "--force" in r.output
    r = _run(*args, "--out", tmp_path / "new", "--details", folder / "weld_seam.dat")
    assert r.exit_code == 2 and "--details" in r.output and not (tmp_path / "new").exists()


def test_details_list_every_target_and_json_summary(tmp_path):
    model = _model(tmp_path, "ur5e", kinds=["dbb"])
    details = tmp_path / "d.csv"
    r = _run("compensate", "--model", model, "--nominal", "ur5e", "--program",
             EXAMPLES / "urscript" / "weld_seam.script", "--out", tmp_path / "w.script",
             "--details", details, "--json")
    assert r.exit_code == 0, r.output
    summary = json.loads(r.output)
    assert summary["language"] == "URScript" and summary["position_only"]
    assert summary["targets"] == 8 and summary["corrected"] == 8
    assert summary["joint_targets"] == 2 and summary["cartesian_targets"] == 6
    assert summary["out"] == [str(tmp_path / "w.script")]
    assert summary["reread"]["max_cartesian_pos_err_mm"] < 1e-3
    rows = list(csv.DictReader(io.StringIO(details.read_text())))
    assert len(rows) == 8 and {r["ok"] for r in rows} == {"1"}
    assert {r["kind"] for r in rows} == {"joints", "cartesian"}
    assert all(r["file"] == "weld_seam.script" and int(r["line"]) > 0 for r in rows)
    dq = np.array([[float(r[f"dq{k}_deg"]) for k in range(1, 7)] for r in rows])
    assert 1e-4 < np.abs(dq).max() < 0.5
    shifts = np.array([[float(r[c]) for c in ("dx_mm", "dy_mm", "dz_mm")] for r in rows])
    assert np.all(np.linalg.norm(shifts, axis=1) > 0.01)


def test_spel_point_files_follow_the_program(tmp_path, spel_corrected):
    model = _model(tmp_path, "epson-c4-a901")
    assert sorted(p.name for p in spel_corrected.iterdir()) == ["dbb_cell.prg",
                                                                "dbb_cell.pts"]
    r = _run("compensate", "--model", model, "--nominal", "epson-c4-a901", "--program",
             EXAMPLES / "spel" / "dbb_cell.pts", "--out", tmp_path / "x")
    assert r.exit_code == 2 and "give the .prg that loads it" in r.output


def test_unknown_file_type_and_frames_with_csv(tmp_path):
    model = _model(tmp_path, "ur5e")
    prog = tmp_path / "p.txt"
    prog.write_text("hello\n")
    r = _run("compensate", "--model", model, "--nominal", "ur5e", "--program", prog,
             "--out", tmp_path / "o.txt")
    assert r.exit_code == 2 and ".txt is not a program type" in r.output
    csv_prog = tmp_path / "p.csv"
    csv_prog.write_text("q1,q2,q3,q4,q5,q6\n0,-90,90,-90,-90,0\n")
    r = _run("compensate", "--model", model, "--nominal", "ur5e", "--program", csv_prog,
             "--out", tmp_path / "o.csv", "--frames", prog)
    assert r.exit_code == 2 and "--frames goes with a controller program" in r.output


def test_points_that_cannot_be_corrected_write_nothing(tmp_path):
    """A correction above --max-correction-deg: exit 1, named, nothing written."""
    model = _model(tmp_path, "ur5e")
    r = _run("compensate", "--model", model, "--nominal", "ur5e", "--program",
             EXAMPLES / "urscript" / "weld_seam.script", "--out", tmp_path / "w.script",
             "--max-correction-deg", "0.001")
    assert r.exit_code == 1, r.output
    assert "cannot be corrected" in r.output and "weld_seam.script line" in r.output
    assert not (tmp_path / "w.script").exists()


def test_tools_and_frames_from_another_file(tmp_path, spel_corrected):
    """RAPID tooldata/wobjdata declared in another module, SPEL+ TLSet given apart: the
    same corrected targets as when the program declares them (for SPEL+, the example's
    own run, ``spel_corrected``)."""
    abb = str(EXAMPLES / "abb-irb120.toml")
    model = _model(tmp_path, abb)
    text = (EXAMPLES / "rapid" / "PickPlace.mod").read_bytes().decode()
    decl = [ln for ln in text.split("\r\n") if "tooldata" in ln or "wobjdata" in ln]
    program = tmp_path / "PickPlace.mod"
    program.write_bytes("\r\n".join(ln for ln in text.split("\r\n")
                                    if ln not in decl).encode())
    frames = tmp_path / "CellData.mod"
    frames.write_bytes(("MODULE CellData\r\n" + "\r\n".join(decl) + "\r\nENDMODULE\r\n").encode())
    base = ["compensate", "--model", model, "--nominal", abb]
    assert _run(*base, "--program", EXAMPLES / "rapid" / "PickPlace.mod", "--out",
                tmp_path / "a.mod").exit_code == 0
    r = _run(*base, "--program", program, "--frames", frames, "--out", tmp_path / "b.mod")
    assert r.exit_code == 0, r.output
    a = (tmp_path / "a.mod").read_bytes().decode().split("\r\n")
    b = (tmp_path / "b.mod").read_bytes().decode().split("\r\n")
    assert [ln for ln in a if ln not in decl] == b
    r = _run(*base, "--program", program, "--out", tmp_path / "c.mod")
    assert r.exit_code == 2 and "pass the module that declares it with --frames" in r.output

    model = _model(tmp_path, "epson-c4-a901")
    folder = tmp_path / "spel"
    shutil.copytree(EXAMPLES / "spel", folder)
    prg = (folder / "dbb_cell.prg").read_bytes().decode().split("\r\n")
    tlset = [ln for ln in prg if ln.strip().startswith("TLSet")]
    (folder / "dbb_cell.prg").write_bytes("\r\n".join(ln for ln in prg
                                                      if ln not in tlset).encode())
    (tmp_path / "tools.prg").write_bytes(("\r\n".join(tlset) + "\r\n").encode())
    base = ["compensate", "--model", model, "--nominal", "epson-c4-a901"]
    r = _run(*base, "--program", folder / "dbb_cell.prg", "--frames", tmp_path / "tools.prg",
             "--out", tmp_path / "s2")
    assert r.exit_code == 0, r.output
    assert (spel_corrected / "dbb_cell.pts").read_bytes() == \
        (tmp_path / "s2" / "dbb_cell.pts").read_bytes()
