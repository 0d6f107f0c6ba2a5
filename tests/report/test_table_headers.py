"""Every column of every report table has a header a reader can name (issue 24: the
demo's Table 5 and identification table, and the selection table, had a blank one).
Read from the report modules' ``add_table`` calls (:mod:`ast`): a header list written
out in the call must not hold an empty string."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import dbbcal.report

REPORT = Path(dbbcal.report.__file__).resolve().parent


def _blank_headers(path: Path) -> list[int]:
    """Line numbers of ``add_table([...], ...)`` calls whose header list has a ""."""
    out = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if not (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
                and node.func.attr == "add_table" and node.args):
            continue
        head = node.args[0]
        if isinstance(head, ast.List) and any(
                isinstance(e, ast.Constant) and isinstance(e.value, str) and not e.value.strip()
                for e in head.elts):
            out.append(node.lineno)
    return out


@pytest.mark.parametrize("path", sorted(REPORT.glob("*.py")), ids=lambda p: p.name)
def test_no_table_has_a_blank_header(path):
    assert not _blank_headers(path), f"{path.name}: blank table header at lines " \
        f"{_blank_headers(path)}"


def test_the_check_sees_a_blank_header(tmp_path):
    f = tmp_path / "page.py"
    f.write_text('rep.add_table(["parameter", ""], rows)\nrep.add_table(["a", "b"], rows)\n')
    assert _blank_headers(f) == [1]
