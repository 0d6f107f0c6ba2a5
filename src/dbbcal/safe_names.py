"""User text in figures and file names: circle and line names are the user's (``$$``,
``$\\foo$``, 300 characters, ``P 1`` beside ``P_1``); neither may break a figure or make
two figures share a file."""

from __future__ import annotations

import hashlib

MAX_STEM = 60
"""Longest sanitized part of a figure file name (characters; a hash keeps it unique)."""


def safe_file_stem(name: str) -> str:
    """``name`` as a file-name part: letters, digits, ``-_.`` kept, others ``_``, at most
    :data:`MAX_STEM` characters. When anything was changed, 8 hex digits of the name's
    SHA-256 are appended, so that different names never share a file (``P 1`` ->
    ``P_1-3b1c9e0a``, ``P_1`` -> ``P_1``)."""
    keep = "".join(ch if (ch.isascii() and ch.isalnum()) or ch in "-_." else "_"
                   for ch in name)
    keep = keep.strip(".") or "unnamed"
    if keep == name and len(keep) <= MAX_STEM:
        return keep
    digest = hashlib.sha256(name.encode("utf-8", "surrogatepass")).hexdigest()[:8]
    return f"{keep[:MAX_STEM]}-{digest}"


def literal_text(fig) -> None:
    """Show every text of ``fig`` literally: a ``$`` in a user's name is not matplotlib
    mathtext (``$$`` or ``$\\foo$`` made savefig raise). Titles, labels, legends and
    annotations stop parsing math; fixed tick labels (names on a category axis) get their
    ``$`` escaped. Tick labels matplotlib generates itself (log axes) are untouched."""
    from matplotlib.text import Text
    from matplotlib.ticker import FixedFormatter

    for t in fig.findobj(Text):
        if "$" in t.get_text():
            t.set_parse_math(False)
    for ax in fig.axes:
        for axis in (ax.xaxis, ax.yaxis):
            fmt = axis.get_major_formatter()
            if isinstance(fmt, FixedFormatter):
                fmt.seq = [s.replace("$", r"\$") if "\\$" not in s else s for s in fmt.seq]
