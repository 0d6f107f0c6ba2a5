"""Fleet runs: 4 virtual-cell campaigns (different seeds, one broken, two folders of one
name) calibrated with 2 local workers and on a Dask LocalCluster equal the 4 single runs,
file for file (apart from run ids and dates), and fleet.csv says so; bad fleet input,
--force, --list and a campaign's own priors.

4 campaigns, the fewest that hold every case the checks look at: a broken campaign
between good ones (r00, r01 broken, r02), a name met twice (line1/r02 and line2/r02,
named r02 and r02-2), and twice as many campaigns as workers, so that a worker runs a
campaign after another (what a worker carries from one campaign to the next would show
in the later one's files). Every campaign is compared file for file with its single run,
so a larger plant would repeat the same comparison, not add one.

The campaigns are small (3 set-ups of the paper's grid, 16 readings per circle; most of a
run's CPU goes to the report's figures); the single runs run two at a time in their own
processes. The method is the same at any size.
"""

from __future__ import annotations

import csv
import json
import re
from pathlib import Path

import pytest
from click.testing import CliRunner

from dbbcal.cli import main
from dbbcal.run_folder import check_run_folder
from pool_helpers import single_runs

pytestmark = pytest.mark.xdist_group("workflow-fleet")
"""Keeps this module on one xdist worker: its ``plant`` fixture is built once."""

N_ROBOTS = 4                     # r00..r02 in line1/, the last is line2/r02
BROKEN = 1                       # the robot whose campaign is damaged: between good ones
TWICE = N_ROBOTS - 2             # the robot whose folder name the last one repeats
NAME_TWICE = f"r{TWICE:02d}"
SAMPLES = 16
DATE = re.compile(rb"\d{4}-\d\d-\d\d[T ]\d\d:\d\d(:\d\d)?Z?( UTC)?")


def invoke(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


def _campaign(folder: Path, seed: int) -> Path:
    from dbbcal.campaign.paper_campaign import PAPER_CENTRES_MM
    from dbbcal.simulate import ExperimentConfig
    from dbbcal.simulate.campaign import write_virtual_campaign

    # the axis lines' poses give the selection its folds: three set-ups alone are too few
    cell = ExperimentConfig(seed=seed, centres_mm=PAPER_CENTRES_MM[[0, 15, 29]],
                            interferometer=True)
    return write_virtual_campaign(folder, cell, samples=SAMPLES)


@pytest.fixture(scope="module")
def plant(tmp_path_factory):
    """N_ROBOTS campaigns in line1/rNN/ and line2/rNN/ (two folders called NAME_TWICE: names
    r04 and r04-2), robot BROKEN with a damaged CSV; and each one's single run."""
    base = tmp_path_factory.mktemp("plant")
    paths = []
    for k in range(N_ROBOTS):
        line = "line2" if k == N_ROBOTS - 1 else "line1"
        robot = NAME_TWICE if k == N_ROBOTS - 1 else f"r{k:02d}"
        paths.append(_campaign(base / line / robot, seed=100 + k))
    bad_csv = paths[BROKEN].parent / "P02-cw.csv"
    bad_csv.write_text(bad_csv.read_text() + "9.9,10.0,not-a-number" + ",0.0" * 6 + "\n")
    outs = [base / "single" / f"{k:02d}" for k in range(N_ROBOTS)]
    runs = single_runs([("calibrate", str(p), "--out", str(o), "--quiet")
                        for p, o in zip(paths, outs, strict=True)])
    return base, paths, list(zip(outs, runs, strict=True))


def _fleet_csv(folder: Path) -> list[dict]:
    with open(folder / "fleet.csv", newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


def _expected_row(results: dict) -> dict:
    """A fleet.csv row as docs/formats.md defines it, read from a single run's results.json."""
    trust = results.get("trust") or {}
    held = (trust.get("cross_validation") or {}).get("held_out_rms_mm") or {}
    state = results["status"]["state"]
    return {"state": "not-applied" if state in ("not-applied", "refused") else state,
            "fitted_combinations": str(trust.get("fitted_combinations")),
            "held_out_before_mm": repr(held["before"]), "held_out_after_mm": repr(held["after"]),
            "warnings": " | ".join(results["status"]["warnings"]),
            "error": results["status"].get("why_no_model", ""), "robot": results["robot"]}


def _same_bytes_apart_from_dates(a: Path, b: Path) -> None:
    files_a = sorted(p.relative_to(a).as_posix() for p in a.rglob("*") if p.is_file())
    files_b = sorted(p.relative_to(b).as_posix() for p in b.rglob("*") if p.is_file())
    assert files_a == files_b
    for f in files_a:
        x, y = (a / f).read_bytes(), (b / f).read_bytes()
        if f == "dbbcal-manifest.json":      # run id, date; the sha256 of dated files
            mx, my = json.loads(x), json.loads(y)
            assert [e["path"] for e in mx["files"]] == [e["path"] for e in my["files"]]
            assert mx["verb"] == my["verb"] == "calibrate"
            continue
        assert DATE.sub(b"DATE", x) == DATE.sub(b"DATE", y), f


def _check_fleet(base: Path, paths, singles, out: Path) -> None:
    rows = _fleet_csv(out)
    assert [r["campaign"] for r in rows] == [str(p) for p in paths]
    names = [r["name"] for r in rows]
    assert names[-1] == f"{NAME_TWICE}-2" and names[TWICE] == NAME_TWICE
    assert len(set(names)) == N_ROBOTS
    states = [r["state"] for r in rows]
    assert states.count("calibrated") == N_ROBOTS - 1 and states[BROKEN] == "failed"
    bad = rows[BROKEN]
    assert "P02-cw.csv" in bad["error"] and not (out / bad["name"]).exists()
    code, output = singles[BROKEN][1]
    assert code == 2 and bad["error"] in output
    for k, (row, (single, (code, output))) in enumerate(zip(rows, singles, strict=True)):
        if k == BROKEN:
            continue
        assert code == 0, output
        expected = _expected_row(json.loads((single / "results.json").read_text()))
        assert {key: row[key] for key in expected} == expected
        _same_bytes_apart_from_dates(single, out / row["name"])
        assert check_run_folder(out / row["name"]) == []
    assert check_run_folder(out) == []
    html = (out / "fleet.html").read_text(encoding="utf-8")
    assert f"{NAME_TWICE}-2/report.html" in html and bad["error"][:40] in html


def test_fleet_with_two_workers_equals_the_single_runs(plant, tmp_path):
    base, paths, singles = plant
    out = tmp_path / "fleet"
    r = invoke("calibrate", *paths, "--out", out, "--workers", 2, "--quiet")
    assert r.exit_code == 1, r.output                 # one robot was not calibrated
    assert f"1 of {N_ROBOTS} robots not calibrated: r{BROKEN:02d}" in r.output
    _check_fleet(base, paths, singles, out)


def test_fleet_on_a_dask_local_cluster_equals_the_single_runs(plant, tmp_path):
    distributed = pytest.importorskip("dask.distributed")
    base, paths, singles = plant
    listing = tmp_path / "robots.txt"
    listing.write_text("# the plant\n\n" + "\n".join(str(p) for p in paths) + "\n")
    out = tmp_path / "fleet"
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        r = invoke("calibrate", "--list", listing, "--out", out, "--scheduler",
                   cluster.scheduler_address, "--quiet")
    assert r.exit_code == 1, r.output
    _check_fleet(base, paths, singles, out)


def test_bad_fleet_input_exits_2_and_writes_nothing(plant, tmp_path):
    _, paths, _ = plant
    out = tmp_path / "never"
    cases = [(("calibrate", paths[0], tmp_path / "missing.toml"), "missing.toml: does not "
              "exist"),
             (("calibrate", paths[0], paths[0]), "listed twice"),
             (("calibrate", "--list", tmp_path / "none.txt"), "no such fleet list")]
    empty = tmp_path / "empty.txt"
    empty.write_text("# nothing\n\n")
    cases.append((("calibrate", "--list", empty), "lists no campaign"))
    cases.append((("calibrate", paths[0], "--workers", 2), "are for a fleet"))
    for args, message in cases:
        r = invoke(*args, "--out", out)
        assert r.exit_code == 2, (args, r.output)
        assert message in r.output, (args, r.output)
        assert not out.exists()


def test_a_campaigns_own_priors_apply_to_it_alone_and_force_replaces_the_fleet(plant, tmp_path):
    _, paths, _ = plant
    own = tmp_path / "own" / "campaign.toml"
    own.parent.mkdir()
    for f in paths[0].parent.iterdir():
        (own.parent / f.name).write_bytes(f.read_bytes())
    (own.parent / "priors.toml").write_text("[default]\nlength_sigma_mm = 0.5\n"
                                            "angle_sigma_deg = 0.05\n")
    own.write_text('priors = "priors.toml"\n' + own.read_text())
    out = tmp_path / "fleet"
    r = invoke("calibrate", own, paths[2], "--out", out, "--workers", 1, "--quiet")
    assert r.exit_code == 0, r.output
    with_priors = json.loads((out / "own" / "results.json").read_text())
    without = json.loads((out / "r02" / "results.json").read_text())
    assert with_priors["options"]["priors"].endswith("priors.toml")
    assert with_priors["trust"]["priors"] and not without["trust"]["priors"]
    assert without["options"]["priors"] is None
    single = tmp_path / "single-own"
    assert invoke("calibrate", own, "--out", single, "--quiet").exit_code == 0
    _same_bytes_apart_from_dates(single, out / "own")
    # the fleet folder is one run: refused without --force, replaced whole with it (a
    # fleet of one, by --list)
    one = tmp_path / "one.txt"
    one.write_text(f"{paths[0]}\n")
    r = invoke("calibrate", "--list", one, "--out", out, "--quiet")
    assert r.exit_code == 2 and "not empty" in r.output
    r = invoke("calibrate", "--list", one, "--out", out, "--quiet", "--force")
    assert r.exit_code == 0, r.output
    assert sorted(p.name for p in out.iterdir()) == ["dbbcal-manifest.json", "fleet.csv",
                                                     "fleet.html", "fleet.json", "r00"]
    assert check_run_folder(out) == [] and check_run_folder(out / "r00") == []
    fleet = json.loads((out / "fleet.json").read_text())
    assert fleet["ok"] and fleet["counts"] == {"calibrated": 1, "not-applied": 0, "failed": 0}


def test_a_campaigns_priors_key_is_checked(tmp_path):
    """The key names an existing file inside the campaign's folder, and needs the default
    rule: otherwise the campaign is bad input (exit 2, nothing written)."""
    toml = _campaign(tmp_path / "c", seed=3)
    text = toml.read_text()
    toml.write_text('priors = "missing.toml"\n' + text)
    r = invoke("calibrate", toml, "--out", tmp_path / "o1")
    assert r.exit_code == 2 and "priors: file" in r.output and "missing.toml" in r.output
    (tmp_path / "p.toml").write_text("[default]\nlength_sigma_mm = 0.5\n")
    toml.write_text('priors = "../p.toml"\n' + text)
    r = invoke("calibrate", toml, "--out", tmp_path / "o2")
    assert r.exit_code == 2 and "outside the campaign's folder" in r.output
    (toml.parent / "p.toml").write_text("[default]\nlength_sigma_mm = 0.5\n"
                                        "angle_sigma_deg = 0.05\n")
    toml.write_text('priors = "p.toml"\n' + text)
    r = invoke("calibrate", toml, "--out", tmp_path / "o3", "--method", "paper")
    assert r.exit_code == 2 and "default rule only" in r.output
    assert not any((tmp_path / f"o{k}").exists() for k in (1, 2, 3))
