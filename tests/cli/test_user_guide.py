"""The code in docs/user-guide.md runs and does what the guide says."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

GUIDE = Path(__file__).resolve().parents[2] / "docs" / "user-guide.md"


def _table_fragments() -> list[str]:
    text = GUIDE.read_text(encoding="utf-8")
    table = text[text.index("| message says | what to do |"):]
    return re.findall(r"^\| `([^`]*)`", table, re.M)


def test_troubleshooting_table_quotes_real_messages(tmp_path):
    """Each message the guide's table quotes is what dbbcal really says."""
    from click.testing import CliRunner

    import dbbcal
    from dbbcal.campaign import Campaign, CircleTest, write_campaign
    from dbbcal.cli import main
    from dbbcal.metrology.circle_io import CircleData

    def run(*args):
        return CliRunner().invoke(main, [str(a) for a in args]).output

    seen = {}
    ang = np.arange(0.0, 360.0, 30.0)
    camp = Campaign(robot=dbbcal.load_robot("epson-c4-a901"), bar_length_mm=150.0,
                    circles=[CircleTest(name="P07", centre_mm=[105.0, 511.0, 120.0],
                                        data=CircleData(ang, 0.01 * np.cos(np.radians(ang))))],
                    robot_ref="epson-c4-a901")
    toml = write_campaign(tmp_path / "c" / "campaign.toml", camp, write_joints=False)
    good = toml.read_text()
    toml.write_text(good.replace("length = 150.0", "lenght = 150.0"))
    seen["key"] = run("calibrate", toml, "--out", tmp_path / "o1")
    csv = toml.parent / "P07.csv"
    toml.write_text(good.replace("centre = [105.0, 511.0, 120.0]",
                                 "centre = [1105.0, 511.0, 120.0]"))
    _with_meta(toml, csv, "# centre_mm: 1105.0, 511.0, 120.0")
    seen["reach"] = run("calibrate", toml, "--out", tmp_path / "o2")
    toml.write_text(good)
    _with_meta(toml, csv, "# centre_mm: 105.0, 511.0, 120.0")
    seen["length"] = run("identifiability", _with_meta(toml, csv, "# nominal_length_mm: 100.0"))
    bad = tmp_path / "bad.csv"
    bad.write_text("angle_deg,deviaton_mm\n0,0.01\n120,0.0\n240,0.01\n")
    seen["column"] = run("circle", "evaluate", bad, "--length", "150")
    bad.write_text("angle_deg,deviation_mm\n0,150.01\n120,150.0\n240,150.01\n")
    seen["range"] = run("circle", "evaluate", bad, "--length", "150")
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "x.txt").write_text("x")
    seen["folder"] = run("calibrate", toml, "--out", tmp_path / "full")
    seen["own folder"] = run("calibrate", toml, "--out", tmp_path / "full", "--force")
    seen["input folder"] = run("calibrate", toml, "--out", toml.parent, "--force")
    three = Campaign(robot=camp.robot, bar_length_mm=150.0,
                     circles=[CircleTest(name="P01", centre_mm=[35.0, 571.0, 120.0],
                                         data=CircleData(np.array([-90.0, 30.0, 150.0]),
                                                         np.array([0.01, -0.02, 0.015])))],
                     robot_ref="epson-c4-a901")
    t3 = write_campaign(tmp_path / "t3" / "campaign.toml", three)
    seen["nothing"] = run("calibrate", t3, "--out", tmp_path / "o3", "--bar-offset")
    seen.update(_pose_messages(tmp_path / "poses", run))
    everything = "\n".join(seen.values())
    fragments = _table_fragments()
    assert len(fragments) == 13
    for frag in fragments:
        if frag == "implausibly large parameter changes":
            # the warning itself is tested in tests/report/test_calibration_report.py
            from dbbcal.workflow import plausibility

            assert frag in Path(plausibility.__file__).read_text()
            continue
        parts = [p for p in frag.split("...") if p.strip()]
        assert all(p.strip() in everything for p in parts), (frag, seen)


def _pose_messages(folder: Path, run) -> dict[str, str]:
    """What ``dbbcal calibrate`` says about a pose CSV with an unknown point, a pose whose
    rows disagree on the joints, and a station column in the base frame."""
    run("simulate", "campaign", "--kind", "poses", "--out", folder, "--poses", 3, "--quiet")
    toml, csv = folder / "campaign.toml", folder / "tracker.csv"
    good_toml, good = toml.read_text(), csv.read_text().splitlines()
    out = {}

    def cell(line, j, value):
        cells = line.split(",")
        cells[j] = value
        return ",".join(cells)

    for key, rows in (("point", [good[0], cell(good[1], 9, "SMR9"), *good[2:]]),
                      ("pose", [good[0], good[1], cell(good[2], 0, "1.5"), *good[3:]])):
        csv.write_text("\n".join(rows) + "\n")
        out[key] = run("calibrate", toml, "--out", folder.parent / f"o-{key}")
    csv.write_text("\n".join(good) + "\n")
    toml.write_text(good_toml.replace('frame = "instrument"', 'frame = "base"'))
    out["station"] = run("calibrate", toml, "--out", folder.parent / "o-station")
    return out


def _with_meta(toml: Path, csv: Path, line: str) -> Path:
    """The campaign after setting one metadata line of its CSV."""
    key = line.split(":")[0]
    rows = [r for r in csv.read_text().splitlines() if not r.startswith(key + ":")]
    csv.write_text(line + "\n" + "\n".join(rows) + "\n")
    return toml
