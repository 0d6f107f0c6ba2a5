"""Every verb's --help shows an example, and docs/cli.md documents every verb."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import click
import pytest
from click.testing import CliRunner

from dbbcal.cli import _SHORT_HELP, _VERBS, main

DOCS = Path(__file__).resolve().parents[2] / "docs" / "cli.md"


def _commands():
    """(path, command) of every verb and sub-command, e.g. ("robot fk", <Command>)."""
    ctx = click.Context(main)
    out = []
    for name in main.list_commands(ctx):
        cmd = main.get_command(ctx, name)
        if isinstance(cmd, click.Group):
            for sub in cmd.list_commands(ctx):
                out.append((f"{name} {sub}", cmd.get_command(ctx, sub)))
        else:
            out.append((name, cmd))
    return out


@pytest.mark.parametrize("path", [p for p, _ in _commands()])
def test_help_has_an_example(path):
    r = CliRunner().invoke(main, [*path.split(), "--help"])
    assert r.exit_code == 0, r.output
    assert "Example" in r.output, f"dbbcal {path} --help shows no example"
    assert f"dbbcal {path}" in r.output, f"dbbcal {path} --help: the example does not run it"


def test_docs_cli_lists_every_verb():
    text = DOCS.read_text(encoding="utf-8")
    for verb in _VERBS:
        assert f"## {verb}" in text or f"`{verb}" in text, f"docs/cli.md misses {verb}"
    for path, _ in _commands():
        assert f"dbbcal {path}" in text, f"docs/cli.md has no example of dbbcal {path}"


def test_listed_short_help_is_each_verbs_own():
    """``dbbcal --help`` lists _SHORT_HELP without importing the verbs: it must say what
    each verb's own docstring says."""
    ctx = click.Context(main)
    assert set(_SHORT_HELP) == set(_VERBS)
    for name in _VERBS:
        assert _SHORT_HELP[name] == main.get_command(ctx, name).get_short_help_str(1000), name


def test_top_level_help_imports_no_verb():
    code = ("import sys; from click.testing import CliRunner; from dbbcal.cli import main; "
            "r = CliRunner().invoke(main, ['--help']); assert r.exit_code == 0, r.output; "
            "print(sorted(m for m in sys.modules if m.startswith('dbbcal.cli.')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    assert out.strip() == "[]", out
    for name in _VERBS:
        assert name in CliRunner().invoke(main, ["--help"]).output


def test_top_level_help_mentions_completion():
    r = CliRunner().invoke(main, ["--help"])
    assert "_DBBCAL_COMPLETE=bash_source dbbcal" in r.output


def test_bash_completion_script_is_generated():
    r = CliRunner().invoke(main, [], env={"_DBBCAL_COMPLETE": "bash_source"},
                           prog_name="dbbcal")
    assert r.output.startswith("_dbbcal_completion()")
    assert "_DBBCAL_COMPLETE=bash_complete" in r.output


def test_completion_completes_verbs():
    r = CliRunner().invoke(main, [], prog_name="dbbcal",
                           env={"_DBBCAL_COMPLETE": "bash_complete", "COMP_WORDS": "dbbcal ca",
                                "COMP_CWORD": "1"})
    assert "plain,calibrate" in r.output.splitlines()
