"""docs/api.md runs: its session is a doctest, executed in an empty temporary folder."""

from __future__ import annotations

import doctest
from pathlib import Path

DOC = Path(__file__).resolve().parents[2] / "docs" / "api.md"


def test_api_doc_session_runs(tmp_path):
    res = doctest.testfile(str(DOC), module_relative=False, globs={"folder": tmp_path},
                           optionflags=doctest.ELLIPSIS, raise_on_error=False, verbose=False)
    assert res.attempted > 20, "the session of docs/api.md was not found"
    assert res.failed == 0, f"{res.failed} example(s) of docs/api.md failed (output above)"
