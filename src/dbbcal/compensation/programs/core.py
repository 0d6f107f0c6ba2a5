"""Targets in a text with byte spans: what every program filter shares.

A robot program is read as text (UTF-8 with ``surrogateescape``, so that any byte
sequence decodes and encodes back to the identical bytes; line endings are never
translated). A language module finds in it

* the **targets**: the literal numbers that say where the robot goes (a RAPID
  ``robtarget``, a KRL ``E6POS``, a URScript ``p[...]``, a SPEL+ point), each number
  with its span ``[start, end)`` in its file;
* the **uses**: the motion instructions that move to a target, with the tool and the
  work object / base frame active there.

The filter then replaces the numbers of each target, and nothing else: every byte
outside those spans is kept (:func:`apply_edits`). What a language cannot interpret is
collected as a refusal (:class:`Refusals`) naming the file and line; a program with any
refusal is bad input (exit 2) and nothing is written.
"""

from __future__ import annotations

import math
import os
import re
from bisect import bisect_right
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dbbcal.compensation.programs.poses import euler_zyx_deg
from dbbcal.errors import InputError

__all__ = ["IDENTITY", "NUMBER", "Edit", "Frame", "Number", "ParsedProgram", "Refusals",
           "SourceFile", "Target", "Use", "aggregate", "apply_edits", "closing",
           "fixed_joint_texts", "fixed_pose_texts", "format_fixed",
           "leaf_numbers", "literal_number", "mask_code", "read_source",
           "split_top"]

NUMBER = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
"""A decimal number as all four languages write it (sign, digits, optional exponent)."""

MAX_PROGRAM_BYTES = 50_000_000
"""Largest program file read (a program is text; beyond this it is not one)."""


@dataclass
class SourceFile:
    """One program file as text: ``text`` decodes ``raw`` exactly (``encode`` gives the
    same bytes back)."""

    path: Path
    raw: bytes
    text: str = field(init=False)
    _line_starts: list[int] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self.text = self.raw.decode("utf-8", errors="surrogateescape")
        starts = [0]
        for m in re.finditer(r"\r\n|\r|\n", self.text):
            starts.append(m.end())
        self._line_starts = starts

    @property
    def name(self) -> str:
        return str(self.path)

    def line_at(self, pos: int) -> int:
        """1-based line number of character ``pos``."""
        return bisect_right(self._line_starts, pos)

    def where(self, pos: int) -> str:
        return f"{self.name} line {self.line_at(pos)}"

    def encode(self, text: str) -> bytes:
        """``text`` as bytes, the inverse of the decoding of :attr:`raw`."""
        return text.encode("utf-8", errors="surrogateescape")


def read_source(path: str | os.PathLike, what: str) -> SourceFile:
    """Read a program file (InputError naming it if it is missing or not a file)."""
    p = Path(path)
    if not p.is_file():
        raise InputError(f"{p}: no such {what}; give the path of the file")
    size = p.stat().st_size
    if size > MAX_PROGRAM_BYTES:
        raise InputError(f"{p}: {size} bytes is not a robot program ({what}); give the "
                         "program file")
    raw = p.read_bytes()
    if b"\x00" in raw:
        raise InputError(f"{p}: holds NUL bytes, so it is not a text {what} (a binary or "
                         "UTF-16 file?); export the program as text")
    return SourceFile(p, raw)


@dataclass(frozen=True)
class Number:
    """One literal number of a target: its file (index into the program's sources), span
    and value as written (in the language's unit)."""

    source: int
    start: int
    end: int
    value: float


@dataclass(frozen=True)
class Frame:
    """A tool (TCP relative to the flange) or a frame (work object / base relative to the
    world), as a 4x4 transform in mm, with the name the program gives it."""

    key: str
    matrix: np.ndarray

    def same_as(self, other: Frame, tol: float = 1e-9) -> bool:
        return bool(np.allclose(self.matrix, other.matrix, rtol=0.0, atol=tol))


IDENTITY = Frame("world", np.eye(4))


@dataclass
class Target:
    """A target's literal numbers and what they mean.

    ``kind`` is ``"joints"`` (``values`` the controller's joint values, rad or mm) or
    ``"pose"`` (``values`` a 4x4 transform of the TCP in the target's frame, mm).
    ``numbers`` are the literals to replace, in the order the language's writer expects;
    ``config`` the configuration data the target carries (a tuple, language-defined) or
    None; ``name`` is how messages call it (``robtarget p10``, ``E6POS XP1``).
    """

    key: str
    name: str
    kind: str
    source: int
    line: int
    numbers: list[Number]
    values: np.ndarray
    config: tuple | None = None
    extra: dict = field(default_factory=dict)


@dataclass(frozen=True)
class Use:
    """A motion to a target: where, the instruction, and the tool and frame active."""

    key: str
    source: int
    line: int
    instruction: str
    tool: Frame
    frame: Frame


@dataclass
class ParsedProgram:
    """What a language module read: its files, targets (by key, in file order), uses (in
    program order) and refusals."""

    language: str
    sources: list[SourceFile]
    targets: dict[str, Target]
    uses: list[Use]
    refusals: Refusals
    outputs: list[str] = field(default_factory=list)
    """File names (no folder) the program's files must have when written, per source."""
    blocked: set[str] = field(default_factory=set)
    """Targets moved to where the tool or frame could not be read (already refused
    there): not reported again as unused."""


class Refusals:
    """What the filter cannot interpret, each with its file and line."""

    def __init__(self) -> None:
        self.items: list[tuple[str, int, str]] = []

    def add(self, src: SourceFile, pos_or_line: int, text: str, *, is_line: bool = False
            ) -> None:
        line = pos_or_line if is_line else src.line_at(pos_or_line)
        self.items.append((src.name, line, text))

    def __bool__(self) -> bool:
        return bool(self.items)

    def raise_if_any(self, what: str = "the program") -> None:
        """InputError listing the refusals (up to 10), each ``FILE line L: why``."""
        if not self.items:
            return
        # by file, line and text: two refusals of one line in the same order every run
        items = sorted(set(self.items), key=lambda t: (t[0], t[1], t[2]))
        shown = "; ".join(f"{f} line {ln}: {why}" for f, ln, why in items[:10])
        more = "" if len(items) <= 10 else f"; and {len(items) - 10} more"
        raise InputError(f"{len(items)} place(s) in {what} cannot be compensated: {shown}"
                         f"{more}. Nothing was written; give targets as literal data (the "
                         "formats are in docs/formats.md) or compensate those moves by hand")


@dataclass(frozen=True)
class Edit:
    """Replace ``text[start:end]`` of a source by ``new``."""

    start: int
    end: int
    new: str


def apply_edits(text: str, edits: list[Edit]) -> str:
    """``text`` with the edits applied (they must not overlap); every other character is
    kept."""
    out, pos = [], 0
    for e in sorted(edits, key=lambda e: e.start):
        if e.start < pos:
            raise ValueError(f"overlapping edits at {e.start}")
        out.append(text[pos:e.start])
        out.append(e.new)
        pos = e.end
    out.append(text[pos:])
    return "".join(out)


def format_fixed(value: float, decimals: int, original: str | None = None) -> str:
    """``value`` with ``decimals`` decimals; the ``original`` text is kept when it already
    says the value to that precision (a number the correction did not move keeps its
    bytes), and a negative zero is written without its sign."""
    if original is not None:
        try:
            if abs(float(original) - value) <= 0.5 * 10.0 ** -decimals * (1 - 1e-9):
                return original
        except ValueError:
            pass
    text = f"{value:.{decimals}f}"
    if float(text) == 0.0:
        text = text.lstrip("-")
    return text


def fixed_joint_texts(joints_rad, originals, decimals: int) -> list[str]:
    """The joints (n,) rad as degrees with ``decimals`` decimals, each keeping its
    ``originals`` text where that already says the value (:func:`format_fixed`)."""
    return [format_fixed(v, decimals, o)
            for v, o in zip(np.degrees(joints_rad), originals, strict=True)]


def fixed_pose_texts(t: np.ndarray, originals, near_deg, position_decimals: int,
                     angle_decimals: int) -> list[str]:
    """X, Y, Z (mm) and the Z-Y-X Euler angles (deg, the solution nearest ``near_deg``) of
    the pose ``t`` (4, 4), each as :func:`format_fixed` of its ``originals`` text (six, in
    that order): the point format KRL (A, B, C) and SPEL+ (U, V, W) share."""
    angles = euler_zyx_deg(t[:3, :3], near=near_deg)
    out = [format_fixed(v, position_decimals, o)
           for v, o in zip(t[:3, 3], originals[:3], strict=True)]
    return out + [format_fixed(v, angle_decimals, o)
                  for v, o in zip(angles, originals[3:], strict=True)]


def mask_code(text: str, line_comment: str | tuple[str, ...] = (), quote: str = '"',
              comment_word: str | None = None) -> str:
    """``text`` with comments and string literals replaced by spaces (line breaks kept),
    so that patterns run on code only while every position stays the same.

    ``line_comment``: the character(s) that start a comment to the end of the line;
    ``comment_word``: a keyword that does the same at the start of a statement (SPEL+'s
    ``Rem``).
    """
    starts = (line_comment,) if isinstance(line_comment, str) else tuple(line_comment)
    out = list(text)
    i, n = 0, len(text)
    word = re.compile(rf"(?i)(?<![\w$]){comment_word}(?![\w$])") if comment_word else None
    while i < n:
        ch = text[i]
        if quote and ch == quote:
            j = text.find(quote, i + 1)
            eol = _line_end(text, i)
            j = eol if j < 0 or j > eol else j + 1
            for k in range(i + 1, max(i + 1, j - 1)):
                if text[k] not in "\r\n":
                    out[k] = " "
            i = j
            continue
        if any(text.startswith(s, i) for s in starts) or (word and word.match(text, i)):
            j = _line_end(text, i)
            for k in range(i, j):
                out[k] = " "
            i = j
            continue
        i += 1
    return "".join(out)


def _line_end(text: str, i: int) -> int:
    m = re.compile(r"\r|\n").search(text, i)
    return m.start() if m else len(text)


_OPEN, _CLOSE = "([{", ")]}"


def closing(code: str, start: int) -> int:
    """Position just after the bracket that closes the one at ``start`` in masked
    ``code`` (-1 if it is never closed)."""
    depth = 0
    for i in range(start, len(code)):
        ch = code[i]
        if ch in _OPEN:
            depth += 1
        elif ch in _CLOSE:
            depth -= 1
            if depth == 0:
                return i + 1
    return -1


def split_top(code: str, start: int, end: int, sep: str = ",") -> list[tuple[int, int]]:
    """Spans of the ``sep``-separated parts of ``code[start:end]`` at bracket depth 0,
    each stripped of surrounding white space."""
    parts, depth, last = [], 0, start
    for i in range(start, end):
        ch = code[i]
        if ch in _OPEN:
            depth += 1
        elif ch in _CLOSE:
            depth -= 1
        elif ch == sep and depth == 0:
            parts.append((last, i))
            last = i + 1
    parts.append((last, end))
    out = []
    for a, b in parts:
        while a < b and code[a].isspace():
            a += 1
        while b > a and code[b - 1].isspace():
            b -= 1
        out.append((a, b))
    return out


_NUMBER_RE = re.compile(rf"\s*({NUMBER})\s*$")


def literal_number(code: str, a: int, b: int) -> tuple[int, int, float] | None:
    """``(start, end, value)`` if ``code[a:b]`` is one finite literal number, else None
    (``1e999`` is not a number a controller holds)."""
    m = _NUMBER_RE.match(code, a, b)
    if m is None or m.end() != b:
        return None
    value = float(m.group(1))
    if not math.isfinite(value):
        return None
    return m.start(1), m.end(1), value


def aggregate(code: str, start: int, open_ch: str = "[") -> tuple[list, int] | None:
    """The nested lists of the aggregate whose bracket is at ``start`` in masked ``code``:
    each element a sub-list or a leaf span ``(a, b)``; and the end position. None if the
    bracket is never closed."""
    end = closing(code, start)
    if end < 0:
        return None
    items: list = []
    for a, b in split_top(code, start + 1, end - 1):
        if a < b and code[a] == open_ch and closing(code, a) == b:
            sub = aggregate(code, a, open_ch)
            items.append(sub[0] if sub else (a, b))
        else:
            items.append((a, b))
    return items, end


def leaf_numbers(code: str, items, source: int) -> list[Number] | None:
    """The items (leaf spans) as literal numbers, or None if one is not a literal."""
    out = []
    for it in items:
        if not isinstance(it, tuple):
            return None
        lit = literal_number(code, it[0], it[1])
        if lit is None:
            return None
        out.append(Number(source, lit[0], lit[1], lit[2]))
    return out
