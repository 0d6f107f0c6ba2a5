"""The library's sources parsed once per test process.

tests/test_layering.py, test_import_graph.py, test_function_length.py and
test_progress.py read the structure of every module of src/dbbcal; parsing them all costs
about a second, and each of those tests would parse them all again. The trees are
shared between the tests of one process: read them, never change them.
"""

from __future__ import annotations

import ast
import functools
from pathlib import Path


@functools.cache
def _parse(text: str) -> ast.Module:
    return ast.parse(text)


def parsed(path: Path) -> ast.Module:
    """The syntax tree of the UTF-8 file ``path``, parsed once per distinct text (so a
    file a test rewrites is parsed again)."""
    return _parse(path.read_text(encoding="utf-8"))
