"""dbbcal simulate campaign."""

from click.testing import CliRunner

import dbbcal.cli
from dbbcal.calibration.campaign import read_campaign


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
                      (["--samples", "3"], "--samples")):
        r = CliRunner().invoke(dbbcal.cli.main, ["simulate", "campaign", "--out",
                                                 str(tmp_path / "z"), *args])
        assert r.exit_code == 2, (args, r.output)
        assert msg in r.output


def test_help_has_an_example():
    r = CliRunner().invoke(dbbcal.cli.main, ["simulate", "campaign", "--help"])
    assert r.exit_code == 0 and "dbbcal simulate campaign --out" in r.output
