"""dbbcal simulate campaign."""

from click.testing import CliRunner

import dbbcal.cli
from dbbcal.campaign import read_campaign


def test_simulate_campaign_writes_a_readable_campaign(tmp_path):
    out = tmp_path / "vc"
    r = CliRunner().invoke(dbbcal.cli.main, ["simulate", "campaign", "--out", str(out),
                                             "--planes", "1-2,9", "--samples", "60",
                                             "--no-lines", "--seed", "3"])
    assert r.exit_code == 0, r.output
    camp = read_campaign(out / "campaign.toml")
    assert [c.name for c in camp.circles] == ["P01-ccw", "P01-cw", "P02-ccw", "P02-cw",
                                              "P09-ccw", "P09-cw"]
    assert camp.lines == []
    # an existing non-empty folder is refused without --force (exit 2), accepted with it
    r = CliRunner().invoke(dbbcal.cli.main, ["simulate", "campaign", "--out", str(out),
                                             "--planes", "1", "--quiet"])
    assert r.exit_code == 2 and "--force" in r.output
    r = CliRunner().invoke(dbbcal.cli.main, ["simulate", "campaign", "--out", str(out),
                                             "--planes", "1", "--samples", "30", "--quiet",
                                             "--no-lines", "--force"])
    assert r.exit_code == 0, r.output


def test_simulate_campaign_bad_input(tmp_path):
    for args, msg in ((["--planes", "0-3"], "outside 1..30"), (["--planes", "a"], "not a plane"),
                      (["--samples", "3"], "--samples"), (["--feed", "0"], "--feed")):
        r = CliRunner().invoke(dbbcal.cli.main, ["simulate", "campaign", "--out",
                                                 str(tmp_path / "z"), *args])
        assert r.exit_code == 2, (args, r.output)
        assert msg in r.output


def test_help_has_an_example():
    r = CliRunner().invoke(dbbcal.cli.main, ["simulate", "campaign", "--help"])
    assert r.exit_code == 0 and "dbbcal simulate campaign --out" in r.output


def test_feed_rate_sets_the_circle_duration(tmp_path):
    import numpy as np

    times = {}
    for feed in ("50", "200"):
        out = tmp_path / feed
        r = CliRunner().invoke(dbbcal.cli.main, ["simulate", "campaign", "--out", str(out),
                                                 "--planes", "1", "--samples", "40",
                                                 "--no-lines", "--quiet", "--feed", feed])
        assert r.exit_code == 0, r.output
        c = read_campaign(out / "campaign.toml").circles[0]
        times[feed] = float(np.ptp(c.data.time_s))
    # one turn of a 150 mm circle: 2 pi 150 / feed seconds (minus the last decimated step)
    assert abs(times["50"] - 2 * np.pi * 150 / 50) < 0.5
    assert abs(times["200"] - 2 * np.pi * 150 / 200) < 0.2


def test_simulate_pose_campaign(tmp_path):
    import json
    import tomllib

    out = tmp_path / "trk"
    r = CliRunner().invoke(dbbcal.cli.main, ["simulate", "campaign", "--kind", "poses",
                                             "--out", str(out), "--poses", "8", "--stations",
                                             "2", "--seed", "4", "--json"])
    assert r.exit_code == 0, r.output
    info = json.loads(r.output)
    assert info["kind"] == "poses" and info["poses"] == 8 and info["stations"] == 2
    doc = tomllib.loads((out / "campaign.toml").read_text())
    assert doc["poses"][0]["frame"] == "instrument" and set(doc["tool_points"]) == {
        "SMR1", "SMR2", "SMR3"}
    assert (out / "true_robot.toml").exists() and (out / "dbbcal-manifest.json").exists()
    for args, msg in ((["--planes", "1"], "--planes"), (["--raw"], "--raw"),
                      (["--stations", "2", "--frame", "base"], "--stations")):
        r = CliRunner().invoke(dbbcal.cli.main, ["simulate", "campaign", "--kind", "poses",
                                                 "--out", str(tmp_path / "z"), *args])
        assert r.exit_code == 2 and msg in r.output, (args, r.output)
        assert not (tmp_path / "z").exists()
