"""Functions stay under 80 lines; the few longer ones are listed, each with its reason, in
docs/architecture.md ("Long functions"), and there are at most ten of them (issue 27)."""

from __future__ import annotations

import ast
import re
from pathlib import Path

from source_ast import parsed

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "src" / "dbbcal"
DOC = ROOT / "docs" / "architecture.md"
MAX_LINES = 80
MAX_LONG = 10


def _long_functions() -> dict[str, int]:
    """``{"folder/module.py name": length}`` of every function over :data:`MAX_LINES`."""
    out = {}
    for path in sorted(PKG.rglob("*.py")):
        tree = parsed(path)
        for node in ast.walk(tree):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                length = node.end_lineno - node.lineno + 1
                if length > MAX_LINES:
                    out[f"{path.relative_to(PKG).as_posix()} {node.name}"] = length
    return out


def _documented() -> set[str]:
    section = DOC.read_text(encoding="utf-8").split("## Long functions", 1)[1]
    return {f"{m[0]} {m[1]}" for m in re.findall(r"^\| `([\w/]+\.py)` `(\w+)` \|", section,
                                                  flags=re.M)}


def test_every_long_function_has_its_stated_reason():
    long = _long_functions()
    undocumented = sorted(set(long) - _documented())
    assert not undocumented, (f"over {MAX_LINES} lines without a reason in docs/architecture.md "
                              f"(split it, or state why not): {undocumented}")


def test_at_most_ten_long_functions_and_the_table_is_current():
    long, listed = _long_functions(), _documented()
    assert len(listed) <= MAX_LONG
    assert listed <= set(long), f"listed but no longer long: {sorted(listed - set(long))}"
