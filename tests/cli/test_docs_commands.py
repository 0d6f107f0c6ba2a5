"""Every command of README.md and docs/user-guide.md runs as written.

The ```bash blocks of each document run in order, in one temporary folder, through a
real shell (loops, redirections and `cp` included) with `dbbcal` on the PATH pointing at
this source tree. The only thing provided is the repository's `examples/` folder: every
file a document uses ships there (the guide's robot program is
`examples/weld_path.csv`). Lines that install packages (`pip install`),
set up shell completion (`eval`, `_DBBCAL_COMPLETE`) or run the test suite are not run.
Each block must exit 0 without a traceback.

README.md's blocks are each self-contained (they use only `examples/` and what they write
themselves), so each runs as a test of its own in its own folder: the demo and the
quick-start block then run on different xdist workers. That is stricter than running them
in one folder (a block that came to need an earlier block's files would fail here), and
:func:`test_readme_blocks_write_apart` checks that no two of them write the same `--out`,
the one thing a shared folder could make fail that separate folders would not.

The runs are made by tests/docs_runs.py, once per worker: the tests that check the same
commands' outputs in detail (the example campaign's calibration, the demo, the
reproduction) read these runs' folders instead of running the commands again.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from docs_runs import (
    README_BLOCKS,
    README_GROUPS,
    USER_GUIDE,
    USER_GUIDE_GROUP,
    bash_blocks,
    check_blocks,
    readme_block_run,
    user_guide_run,
)

ROOT = Path(__file__).resolve().parents[2]


def test_blocks_are_found():
    guide = bash_blocks(ROOT / "docs" / "user-guide.md")
    assert any("dbbcal import ballbar" in b for b in guide)
    assert any("dbbcal simulate measure" in b for b in guide)
    assert any("--program examples/programs/krl/weld_seam.src" in b for b in guide)
    assert any("--program examples/weld_path.csv" in b for b in guide)
    assert any("dbbcal verify" in b and "--calibration cal" in b for b in guide)
    assert not any("pip install" in b for b in guide)
    readme = bash_blocks(ROOT / "README.md")
    assert any(b.startswith("dbbcal demo") for b in readme)


@pytest.mark.slow
@pytest.mark.xdist_group(USER_GUIDE_GROUP)
def test_user_guide_runs_as_written(tmp_path_factory):
    run = user_guide_run(tmp_path_factory)
    check_blocks(run, len(bash_blocks(USER_GUIDE)))
    folder = run.folder
    # the walk-through produced what it says: imported circles, a calibrated robot in
    # degrees with provenance, a compensated program, an after campaign, ISO 9283 figures
    import json
    import tomllib

    rec = json.loads((folder / "campaign" / "P01-ccw.import.json").read_text())
    truth = json.loads((folder / "virtual-cell" / "truth.json").read_text())
    assert abs(rec["clock"]["offset_s"] - truth["raw_records"]["offset_s"]) < 1e-3
    cal = tomllib.loads((folder / "cal" / "calibrated_robot.toml").read_text())
    assert cal["angle_unit"] == "deg" and "provenance" in cal["calibration"]
    assert (folder / "weld_path_corrected.csv").exists()
    assert (folder / "verify-report" / "report.html").exists()
    ver = json.loads((folder / "verify.json").read_text())     # verify --calibration
    assert ver["verdict"] in {"as predicted", "did not deliver", "better than predicted"}
    assert all(c["re_predicted_std_mm"] > 0 for c in ver["circles"])
    after = json.loads((folder / "weld_after.json").read_text())["iso9283"]
    assert len(after["poses"]) == 12
    # step 9: the four controller programs, written under the names they require
    for name in ("spel/dbb_cell.prg", "spel/dbb_cell.pts", "weld_seam.script",
                 "PickPlace.mod", "krl/weld_seam.src", "krl/weld_seam.dat"):
        assert (folder / "controller" / name).is_file(), name
    krl = json.loads((folder / "controller" / "krl.json").read_text())
    assert krl["corrected"] == krl["targets"] == 8 and krl["position_only"]
    assert krl["reread"]["max_cartesian_pos_err_mm"] < 1e-3


def test_the_readmes_timings_say_how_they_were_measured():
    """A time the README states comes with the benchmark that measures it (it said
    "about 20 s" for a demo that took 8)."""
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    for m in re.finditer(r"about \d+(\.\d+)? s\b", text):
        assert "benchmarks/cli.py" in text[m.start():m.start() + 300], m.group(0)
    assert re.search(r"about \d+ s of CPU time", text)


README_WRITES = {"dbbcal demo --out demo-run": "demo-run/report.html",
                 "--out cal\n": "cal/report.html"}
"""A command of README.md's blocks and the file it must have written."""


def test_readme_blocks_write_apart():
    """No two README blocks write the same --out (so running them in separate folders hides
    no clash), and each checked command is in a block."""
    outs = [m for b in README_BLOCKS for m in re.findall(r"--out\s+(\S+)", b)]
    assert outs and len(outs) == len(set(outs)), outs
    for command in README_WRITES:
        assert sum(command in b + "\n" for b in README_BLOCKS) == 1, command


def _readme_param(index: int):
    group = README_GROUPS.get(index)
    marks = [pytest.mark.xdist_group(group)] if group else []
    return pytest.param(index, marks=marks, id=f"block{index + 1}")


@pytest.mark.slow
@pytest.mark.parametrize("index", [_readme_param(i) for i in range(len(README_BLOCKS))])
def test_readme_runs_as_written(index, tmp_path_factory):
    """Each block in its own folder; the runs other tests read (tests/docs_runs.py) are
    made once."""
    run = readme_block_run(index, tmp_path_factory)
    check_blocks(run, 1)
    for command, written in README_WRITES.items():
        if command in README_BLOCKS[index] + "\n":
            assert (run.folder / written).exists(), written
