"""The shared wiring of the verbs (dbbcal.cli.common)."""

from __future__ import annotations

import click
import pytest
from click.testing import CliRunner

from dbbcal.cli.common import (
    force_option,
    json_option,
    noise_options,
    out_option,
    plane_indices,
    progress_reporter,
    seed_option,
)
from dbbcal.errors import InputError


def test_plane_indices_parses_lists_and_ranges_and_names_the_option():
    assert plane_indices(None, 30) is None
    assert plane_indices("3,1-2,2", 30) == [0, 1, 2]
    with pytest.raises(InputError, match=r"--fit-planes: \[31\] outside 1..30"):
        plane_indices("1,31", 30, "--fit-planes")
    with pytest.raises(InputError, match="'x' is not a plane number"):
        plane_indices("x", 30)


def test_progress_reporter_in_a_log_prints_few_lines_and_every_text_line(capsys):
    """stderr is not a terminal under pytest: a counted step prints its first unit, each
    tenth and its end; a line of text (total None) is printed as it is; quiet prints
    nothing."""
    from dbbcal.progress import note, track

    with progress_reporter(False, "measuring") as progress:
        assert list(track(range(30), "circles", progress)) == list(range(30))
        note(progress, "LM iteration 1: ||r|| 0.5")
    err = capsys.readouterr().err.splitlines()
    counted = [ln for ln in err if ln.startswith("measuring: [")]
    assert [ln.split("]")[0] for ln in counted] == [
        f"measuring: [{k}/30" for k in (1, 3, 6, 9, 12, 15, 18, 21, 24, 27, 30)]
    assert err[-1] == "LM iteration 1: ||r|| 0.5"
    with progress_reporter(True) as progress:
        list(track(range(3), "circles", progress))
        note(progress, "text")
    assert capsys.readouterr().err == ""


def test_shared_options_keep_their_names_defaults_and_order():
    @click.command()
    @out_option("where", required=True)
    @noise_options("noise", "max std", noise_mm=0.5, max_std_mm=0.01)
    @seed_option("seed", non_negative=True)
    @force_option()
    @json_option("print")
    def cmd(**kw):
        click.echo(repr(sorted(kw.items())))

    r = CliRunner().invoke(cmd, ["--out", "x"])
    assert r.exit_code == 0, r.output
    assert r.output.strip() == repr(sorted({"out_dir": "x", "noise_mm": 0.5,
                                            "max_std_mm": 0.01, "seed": 0, "force": False,
                                            "as_json": False}.items()))
    names = [p.name for p in cmd.params]
    assert names == ["out_dir", "noise_mm", "max_std_mm", "seed", "force", "as_json"]
    assert CliRunner().invoke(cmd, ["--out", "x", "--seed", "-1"]).exit_code == 2
    assert CliRunner().invoke(cmd, []).exit_code == 2          # --out is required
