"""``dbbcal identifiability``: text and JSON output, exit codes."""

from __future__ import annotations

import json

import pytest
from click.testing import CliRunner

import dbbcal
import dbbcal.cli
from dbbcal.campaign import write_campaign
from dbbcal.campaign.paper_campaign import paper_campaign


@pytest.fixture(scope="module")
def campaign_file(tmp_path_factory):
    d = tmp_path_factory.mktemp("camp")
    camp = paper_campaign(robot=dbbcal.load_robot("epson-c4-a901"), samples=24, kind="dbb")
    return write_campaign(d / "campaign.toml", camp)


def test_json(campaign_file):
    out = CliRunner().invoke(dbbcal.cli.main, ["identifiability", str(campaign_file), "--json"])
    assert out.exit_code == 0, out.output
    d = json.loads(out.output)
    assert {"rank", "identifiable", "unidentifiable", "condition_number", "nuisance"} <= set(d)
    assert d["rank"] == len(d["identifiable"]) == 9
    assert len(d["identifiable"]) + len(d["unidentifiable"]) == 24
    assert len(d["nuisance"]) == 90 and "P01:cz" in d["nuisance_unidentifiable"]
    assert d["considered"] == "joint parameters"


def test_text_and_options(campaign_file):
    out = CliRunner().invoke(dbbcal.cli.main, ["identifiability", str(campaign_file)])
    assert out.exit_code == 0, out.output
    assert "structural rank 9" in out.output and "unrecognised" in out.output
    assert "theta1" in out.output
    out = CliRunner().invoke(dbbcal.cli.main, ["identifiability", str(campaign_file),
                                               "--base-tool", "--json"])
    d = json.loads(out.output)
    assert len(d["identifiable"]) + len(d["unidentifiable"]) == 36
    assert "base" in d["considered"]
    out = CliRunner().invoke(dbbcal.cli.main, ["identifiability", str(campaign_file), "--json",
                                               "--noise", "0.01", "--max-std", "0.001"])
    assert out.exit_code == 0 and json.loads(out.output)["rank"] < 9


def test_bad_input(tmp_path, campaign_file):
    out = CliRunner().invoke(dbbcal.cli.main, ["identifiability", str(tmp_path / "no.toml")])
    assert out.exit_code == 2 and "no such campaign file" in out.output
    out = CliRunner().invoke(dbbcal.cli.main, ["identifiability", str(campaign_file),
                                               "--noise", "0.01"])
    assert out.exit_code == 2 and "--max-std" in out.output
