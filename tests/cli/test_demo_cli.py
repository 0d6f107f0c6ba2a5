"""dbbcal demo: one real run (the whole 30-plane experiment: README.md's ``dbbcal demo
--out demo-run``), and ``--json`` on a three-plane experiment."""

import json

import pytest
from click.testing import CliRunner

import dbbcal.cli
from docs_runs import README_BLOCKS, README_GROUPS, check_blocks, readme_block_run

DEMO = 0
"""README.md's block (0-based) that runs ``dbbcal demo --out demo-run`` (seed 0, the
default)."""
pytestmark = pytest.mark.xdist_group(README_GROUPS[DEMO])
"""Keeps this module on the xdist worker of README.md's demo: its ``demo_run`` is that run
(tests/docs_runs.py), made once for this module and tests/cli/test_docs_commands.py."""

PLANE_KEYS = {"name", "centre_mm", "re_before_mm", "re_after_mm"}
SUMMARY_KEYS = {"re_mean_before_mm", "re_std_before_mm", "re_mean_after_mm", "re_std_after_mm",
                "change_pct", "re_std_change_pct", "improvement_pct"}
LINE_KEYS = {"range_before_mm", "std_before_mm", "range_after_mm", "std_after_mm"}


def _runner() -> CliRunner:
    try:                                   # click < 8.2 mixes stderr into stdout by default
        return CliRunner(mix_stderr=False)
    except TypeError:                      # click >= 8.2 keeps them apart
        return CliRunner()


@pytest.fixture(scope="module")
def demo_run(tmp_path_factory):
    """README.md's demo: its output folder and what it printed (stdout, then stderr)."""
    assert README_BLOCKS[DEMO] == "dbbcal demo --out demo-run"
    run = readme_block_run(DEMO, tmp_path_factory)
    check_blocks(run, 1)
    return run.folder / "demo-run", run.blocks[0].stdout + run.blocks[0].stderr


def test_json_prints_exactly_results_json_and_the_summary_to_stderr(tmp_path, monkeypatch):
    """--json: stdout is exactly results.json; the summary and progress go to stderr. On
    three planes of Table 4 with one off-plane circle pair (the same code path as the
    30 planes, in a tenth of the time)."""
    import dbbcal.cli.demo as demo_cli
    from dbbcal.campaign.paper_campaign import PAPER_CENTRES_MM
    from dbbcal.simulate.experiment import ExperimentConfig

    def three_planes(**options):
        return ExperimentConfig(centres_mm=PAPER_CENTRES_MM[[0, 15, 29]], **options)

    monkeypatch.setattr(demo_cli, "ExperimentConfig", three_planes)
    monkeypatch.setattr(demo_cli, "DEMO_OFFPLANE", {"offplane_dz_mm": (50.0,),
                                                    "offplane_planes": (1,)})
    out = tmp_path / "run"
    r = _runner().invoke(dbbcal.cli.main, ["demo", "--out", str(out), "--json"])
    assert r.exit_code == 0, r.output
    assert json.loads(r.stdout) == json.loads((out / "results.json").read_text())
    assert len(json.loads(r.stdout)["planes"]) == 3
    assert "roundness error over 3 planes" in r.stderr


@pytest.mark.slow
def test_demo_results_json_has_design_keys(demo_run):
    out, text = demo_run
    d = json.loads((out / "results.json").read_text())
    assert len(d["planes"]) == 30
    for p in d["planes"]:
        assert PLANE_KEYS <= set(p) and len(p["centre_mm"]) == 3
    assert SUMMARY_KEYS <= set(d["summary"])
    assert set(d["interferometer"]) == {"x", "y"}
    for ax in ("x", "y"):
        assert LINE_KEYS <= set(d["interferometer"][ax])
    s = d["summary"]
    b = [p["re_before_mm"] for p in d["planes"]]
    a = [p["re_after_mm"] for p in d["planes"]]
    assert abs(s["re_mean_before_mm"] - sum(b) / 30) < 1e-12
    assert abs(s["change_pct"] - 100 * (sum(a) / sum(b) - 1)) < 1e-9
    assert s["improvement_pct"] == pytest.approx(-s["change_pct"])    # deprecated form
    assert -70 < s["change_pct"] < -10     # a fall of tens of percent, as in the paper
    for name in ("report.html", "roundness_map.png", "plane_bars.png", "interferometer_x.png",
                 "interferometer_y.png"):
        assert (out / name).stat().st_size > 1000, name
    assert "roundness error over 30 planes" in text
    off = d["held_out"]["off_plane"]
    assert off["planes"] == 12 and off["re_mean_after_mm"] < off["re_mean_before_mm"]
    from dbbcal.metrology.interferometer import paper_range_std, read_positioning_csv

    for ax in ("x", "y"):
        for when in ("before", "after"):
            data = read_positioning_csv(out / f"interferometer_{ax}_{when}.csv")
            assert data.target_mm.size == 12 * 2 * 5     # 12 targets, both ways, 5 runs
            rng_, std_ = paper_range_std(data)
            assert abs(rng_ - d["interferometer"][ax][f"range_{when}_mm"]) < 1e-12
            assert abs(std_ - d["interferometer"][ax][f"std_{when}_mm"]) < 1e-12


@pytest.mark.slow
def test_demo_refuses_an_existing_non_empty_folder(demo_run):
    out, _ = demo_run
    r = CliRunner().invoke(dbbcal.cli.main, ["demo", "--out", str(out), "--quiet"])
    assert r.exit_code == 2
    assert "--force" in r.output


def test_default_out_is_a_new_timestamped_folder():
    import re

    from dbbcal.cli.demo import default_out

    assert re.fullmatch(r"dbbcal-demo-\d{8}-\d{6}", default_out())


def test_demo_help():
    r = CliRunner().invoke(dbbcal.cli.main, ["demo", "--help"])
    assert r.exit_code == 0 and "dbbcal demo --out" in r.output


@pytest.mark.parametrize("args", [["--fit-planes", "0-3"], ["--feed", "-5"]])
def test_demo_bad_options_exit_2(tmp_path, args):
    r = CliRunner().invoke(dbbcal.cli.main, ["demo", "--out", str(tmp_path / "d"), *args,
                                             "--quiet"])
    assert r.exit_code == 2 and args[0] in r.output
    assert not (tmp_path / "d").exists()      # refused before anything is written


@pytest.mark.slow
def test_demo_says_where_its_seed_lies_among_the_documented_draws(demo_run):
    """The statement is there (stderr, results.json, report), and the documented table is
    still what this code computes for seed 0 (a changed experiment must redo the table)."""
    from dbbcal.simulate.draws import DOCUMENTED_DRAWS

    out, text = demo_run
    d = json.loads((out / "results.json").read_text())
    where = d["seed_among_draws"]
    assert "documented draws" in where["text"] and where["text"] in text
    assert where["rank"] == 1 and where["of"] == 8   # seed 0 is the largest gain
    assert "Seed 0: mean RE" in (out / "report.html").read_text()
    (seed, before, after, pct, improved) = DOCUMENTED_DRAWS[0]
    s = d["summary"]
    assert seed == 0 and improved == s["planes_improved"]
    assert abs(s["improvement_pct"] - pct) < 0.05
    assert abs(s["re_mean_before_mm"] - before) < 5e-4
    assert abs(s["re_mean_after_mm"] - after) < 5e-4
    mean = sum(r[3] for r in DOCUMENTED_DRAWS) / len(DOCUMENTED_DRAWS)
    assert abs(where["mean_pct"] - mean) < 1e-12 and abs(mean - 16.2) < 0.05
    # docs/virtual-cell.md: averaged over the eight draws the mean RE goes -19.7 %
    assert abs(where["pooled_pct"] - 19.7) < 0.05


@pytest.mark.slow
def test_demo_signs_every_change_one_way_and_flags_what_got_worse(demo_run):
    """Issue 23: the demo printed "range --0.7 to -47.3 %", "improvement (47.3 %)" beside
    "-47.3 %", and its std of RE got worse (0.0222 -> 0.0339 mm) with no flag."""
    import re

    from dbbcal.workflow.verdict import CHANGE_SIGN_NOTE

    out, text = demo_run
    d = json.loads((out / "results.json").read_text())
    report = (out / "report.html").read_text()
    assert not re.search(r"(--|\+-|-\+)[\d.]+ ?%", text + report)  # no doubled signs
    assert "improvement" not in text and "improvement (" not in report
    s = d["summary"]
    mean_change = f"{s['change_pct']:+.1f} %"
    assert f"({mean_change})" in text and f"mean RE {mean_change}" in text
    assert text.count(CHANGE_SIGN_NOTE) == 1
    assert d["seed_among_draws"]["change_pct"] == pytest.approx(s["change_pct"])
    for ax in ("x", "y"):
        e = d["interferometer"][ax]
        assert e["range_change_pct"] == pytest.approx(
            100 * (e["range_after_mm"] / e["range_before_mm"] - 1))
    # the std of RE over the planes grew: a warning in stderr, results.json and the report
    assert s["re_std_after_mm"] > s["re_std_before_mm"] and s["re_std_change_pct"] > 0
    std_warnings = [w for w in d["warnings"] if w.startswith("std of RE")]
    assert len(std_warnings) == 1 and f"warning: {std_warnings[0]}" in text
    assert "std of RE of planes got worse" in report
    assert f"<td>{s['re_std_change_pct']:+.1f}</td>" in report
    judged = {(c["figure"], c["scope"]): c for c in d["judged"]}
    assert judged[("std of RE", "planes")]["worse"]


def test_seed_among_draws_signs_its_changes():
    """A reduction is -x % throughout the sentence (it read "range --0.7 to -47.3 %")."""
    from dbbcal.simulate.draws import DOCUMENTED_DRAWS, seed_among_draws

    where = seed_among_draws(0, 47.3)
    assert "--" not in where["text"] and "mean RE -47.3 %" in where["text"]
    gains = [r[3] for r in DOCUMENTED_DRAWS]       # the largest reduction reads first, -x %
    assert f"from {-max(gains):+.1f} to {-min(gains):+.1f} %" in where["text"]
    assert max(gains) > 0 > min(gains)            # the table has both signs: the test can fail
    assert where["change_pct"] == -47.3
    assert where["min_change_pct"] == -max(r[3] for r in DOCUMENTED_DRAWS)
    assert where["mean_change_pct"] == pytest.approx(-where["mean_pct"])
