"""Nothing in the code, its output or the docs refers to a file outside the repository:
no design notes or paper notes that a user does not have, no absolute paths of a work
machine, and every ``docs/*.md`` named in the code and every relative link of the docs
and README exists."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TEXT_SUFFIXES = {".py", ".md", ".toml", ".txt", ".html", ".cfg", ".ini", ".json"}

OUTSIDE = re.compile(r"DESIGN\.md|PAPER_NOTES|HELPERS\.md|STYLE\.md|/work/|shared/seed"
                     r"|seed/000_")
"""Names of files that live outside the repository (the project's planning notes and
the machine it was written on)."""
DOC_NAME = re.compile(r"docs/([A-Za-z0-9_.-]+\.md)")
MD_LINK = re.compile(r"\]\(([^)#\s]+)(?:#[^)]*)?\)")


def _files(*parts: str):
    for part in parts:
        p = ROOT / part
        if p.is_file():
            yield p
        elif p.is_dir():
            for f in sorted(p.rglob("*")):
                if f.is_file() and f.suffix in TEXT_SUFFIXES and "__pycache__" not in f.parts:
                    yield f


def _hits(pattern: re.Pattern, files) -> list[str]:
    out = []
    for f in files:
        for k, line in enumerate(f.read_text(encoding="utf-8").splitlines(), 1):
            if pattern.search(line):
                out.append(f"{f.relative_to(ROOT)}:{k}: {line.strip()[:100]}")
    return out


def test_no_reference_to_files_outside_the_repository():
    hits = _hits(OUTSIDE, _files("src", "docs", "README.md", "examples", "benchmarks",
                                 "pyproject.toml"))
    assert not hits, "references to files outside the repository:\n" + "\n".join(hits)


def test_docs_named_in_the_code_exist():
    missing = []
    for f in _files("src", "benchmarks", "tests"):
        for k, line in enumerate(f.read_text(encoding="utf-8").splitlines(), 1):
            for name in DOC_NAME.findall(line):
                if not (ROOT / "docs" / name).is_file():
                    missing.append(f"{f.relative_to(ROOT)}:{k}: docs/{name}")
    assert not missing, "docs named in the code that do not exist:\n" + "\n".join(missing)


@pytest.mark.parametrize("md", sorted(p.relative_to(ROOT).as_posix() for p in
                                      [ROOT / "README.md", *(ROOT / "docs").glob("*.md"),
                                       *(ROOT / "examples").rglob("*.md")]))
def test_relative_links_of_the_docs_exist(md):
    f = ROOT / md
    broken = []
    for target in MD_LINK.findall(f.read_text(encoding="utf-8")):
        if re.match(r"^[a-z]+:", target):  # http:, https:, mailto:
            continue
        p = (f.parent / target).resolve()
        if not p.exists() or ROOT not in p.parents:
            broken.append(target)
    assert not broken, f"{md}: links to missing or outside files: {broken}"


def test_the_check_sees_a_reference():
    """The patterns match what they must (so the tests above can fail)."""
    assert OUTSIDE.search("see DESIGN.md") and OUTSIDE.search("PAPER_NOTES section 3")
    assert OUTSIDE.search("/work/shared/x") and not OUTSIDE.search("docs/formats.md")
    assert DOC_NAME.findall("(docs/formats.md, docs/paper.md)") == ["formats.md", "paper.md"]
    assert MD_LINK.findall("[a](formats.md#x) [b](https://x.org)") == ["formats.md",
                                                                       "https://x.org"]
