"""dbbcal reproduce: the paper's figures and tables beside ours (one real run: README.md's
quick start, which ends with ``dbbcal reproduce --out paper --draws 2``: 120 readings per
Fig. 5 circle and Table 5 over 2 virtual robots; tests/docs_runs.py runs it once for this
module and tests/cli/test_docs_commands.py)."""

import json

import pytest
from click.testing import CliRunner

import dbbcal.cli
from docs_runs import README_BLOCKS, README_GROUPS, check_blocks, readme_block_run

QUICK_START = 1
"""README.md's block (0-based) that runs ``dbbcal reproduce --out paper``."""
DRAWS = 2
"""The quick start's number of virtual robots for Table 5 (``--draws 2``)."""


@pytest.mark.slow
@pytest.mark.xdist_group(README_GROUPS[QUICK_START])
def test_reproduce_prints_paper_beside_ours(tmp_path_factory):
    assert README_BLOCKS[QUICK_START].splitlines()[-1].startswith(
        f"dbbcal reproduce --out paper --draws {DRAWS} ")
    run = readme_block_run(QUICK_START, tmp_path_factory)
    check_blocks(run, 1)
    out = run.folder / "paper"
    stdout = run.blocks[0].stdout
    output = stdout[stdout.index("Fig. 5: mean error modulus"):]   # reproduce's own lines
    d = json.loads((out / "results.json").read_text())
    runs = {(f["level"], f["angle_unit"]): f for f in d["fig5"]}
    assert len(runs) == 12 and len(d["fig5"]) == 13
    assert d["fig5"][-1]["eps"] is None and d["fig5"][-1]["iterations_to_nm"] <= 5
    for lv in ("A1-1", "A1-2", "A1-3", "A2-1", "A2-2", "A2-3"):
        rad, deg = runs[lv, "rad"], runs[lv, "deg"]
        # docs/paper.md section 3: only the radian reading reaches the published start
        assert abs(rad["mean_modulus_start_mm"] / rad["paper_start_mm"] - 1) < 0.15, lv
        assert deg["mean_modulus_start_mm"] < 0.3 * deg["paper_start_mm"], lv
        assert deg["iterations_to_nm"] is not None and deg["iterations_to_nm"] <= 5, lv
    for lv in ("A1-1", "A1-2", "A1-3", "A2-1", "A2-2"):
        assert runs[lv, "rad"]["iterations_to_nm"] <= 5, lv
    assert d["paper"]["table5"]["re_mean_before_mm"] == 0.4637
    draws = d["table5_draws"]
    assert [x["seed"] for x in draws["per_seed"]] == list(range(DRAWS))
    assert draws["per_seed"][0]["re_mean_before_mm"] == d["summary"]["re_mean_before_mm"]
    mean_b = sum(x["re_mean_before_mm"] for x in draws["per_seed"]) / DRAWS
    assert abs(draws["average"]["re_mean_before_mm"] - mean_b) < 1e-12
    assert f"Table 5 over {DRAWS} virtual robots" in output
    # changes signed one way (issue 23): the paper's -21.4 %, this run's and the average's
    avg = draws["average"]
    assert avg["change_pct"] == pytest.approx(
        100 * (avg["re_mean_after_mm"] / avg["re_mean_before_mm"] - 1))
    assert "-21.4" in output and f"{avg['change_pct']:+.1f}" in output
    assert "improvement" not in output
    from dbbcal.workflow.verdict import CHANGE_SIGN_NOTE

    assert output.count(CHANGE_SIGN_NOTE) == 1
    assert all(f"warning: {w}" in output for w in d["warnings"])
    for table in ("Fig. 5", "Table 5", "Table 6"):
        assert table in output
    assert "0.4637" in output and "0.4251" in output
    html = (out / "report.html").read_text()
    assert "Fig. 5" in html and "Table 5" in html and html.count("<img") >= 7
    for name in ("fig5_convergence_rad.png", "fig5_convergence_deg.png", "roundness_map.png"):
        assert (out / name).exists()


def test_reproduce_refuses_non_empty_out(tmp_path):
    (tmp_path / "f").write_text("x")
    r = CliRunner().invoke(dbbcal.cli.main, ["reproduce", "--out", str(tmp_path), "--quiet"])
    assert r.exit_code == 2
