"""The one progress protocol (dbbcal.progress): ``progress(label, done, total)``."""

from __future__ import annotations

import ast
from pathlib import Path

from dbbcal.progress import note, track
from source_ast import parsed

SRC = Path(__file__).resolve().parents[1] / "src" / "dbbcal"


def test_track_reports_after_each_item_and_note_a_line():
    calls = []
    assert list(track("abc", "letters", lambda *a: calls.append(a))) == ["a", "b", "c"]
    assert calls == [("letters", 1, 3), ("letters", 2, 3), ("letters", 3, 3)]
    assert list(track([1, 2], "silent", None)) == [1, 2]
    note(lambda *a: calls.append(a), "a line")
    assert calls[-1] == ("a line", 0, None)
    note(None, "nobody listens")                     # no error


def test_no_other_progress_protocol_in_the_library():
    """No function of the library takes the old callbacks (``say(text)``, ``wrap(iterable,
    label)``): long work reports through a ``progress`` parameter only."""
    old = {"say", "wrap"}
    found = []
    for path in SRC.rglob("*.py"):
        for node in ast.walk(parsed(path)):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                args = node.args.args + node.args.kwonlyargs
                found += [f"{path.relative_to(SRC)}:{node.name}({a.arg})" for a in args
                          if a.arg in old]
    assert not found, found
