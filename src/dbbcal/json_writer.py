"""Indented strict JSON in one pass, character for character what
``json.dumps(json_safe(obj), indent=n, allow_nan=False)`` writes.

The standard library writes indented JSON with its pure-Python encoder (its C encoder
takes only ``indent=None``), one generator step per value; :func:`indented_json` builds
the same text with a list of its parts, converting numpy values on the way
(:func:`dbbcal.fileio.json_safe`'s rules: numpy scalars and arrays to numbers and lists,
non-finite floats to ``null``, every key through ``str``) and writing each list of plain
numbers with one ``join``. Floats are written with ``float.__repr__`` and strings with
the standard library's own ASCII escaping, as ``json.dumps`` does. Anything the rules do
not cover (an object that is not a dict, list, tuple, array, string, number, bool or
None) makes it return None, and the caller takes the standard path, which raises its
usual ``TypeError``.
"""

from __future__ import annotations

import math
from json.encoder import encode_basestring_ascii

import numpy as np

__all__ = ["indented_json"]

_FLOAT_REPR = float.__repr__
_INT_REPR = int.__repr__


class _Unsupported(Exception):
    """A value the one-pass writer leaves to ``json.dumps``."""


def indented_json(obj, indent: int) -> str | None:
    """``obj`` as indented strict JSON (``indent`` spaces a level), or None when it holds
    a value the writer leaves to the standard path (module docstring)."""
    parts: list[str] = []
    try:
        _write(obj, parts, "\n", " " * indent)
    except _Unsupported:
        return None
    return "".join(parts)


def _scalar(o) -> str:
    """The JSON of a leaf value (json_safe's conversion, then json's spelling)."""
    if isinstance(o, str):
        return encode_basestring_ascii(o)
    if o is None:
        return "null"
    if isinstance(o, bool | np.bool_):
        return "true" if o else "false"
    if isinstance(o, int | np.integer):
        return _INT_REPR(int(o))
    if isinstance(o, float | np.floating):
        return _FLOAT_REPR(float(o)) if math.isfinite(o) else "null"
    raise _Unsupported


def _number_list(items: list) -> list[str] | None:
    """The JSON of every item of a list of plain Python floats and ints (no bools), or
    None when it holds anything else."""
    out = []
    for v in items:
        t = type(v)
        if t is float:
            out.append(_FLOAT_REPR(v) if math.isfinite(v) else "null")
        elif t is int:
            out.append(_INT_REPR(v))
        else:
            return None
    return out


def _leaf(v) -> str | None:
    """The JSON of a plain Python leaf (exact type str, float, int, bool or None), or None
    for anything else (containers, numpy values, subclasses: :func:`_write` takes them)."""
    t = type(v)
    if t is float:
        return _FLOAT_REPR(v) if math.isfinite(v) else "null"
    if t is str:
        return encode_basestring_ascii(v)
    if t is int:
        return _INT_REPR(v)
    if v is None:
        return "null"
    if t is bool:
        return "true" if v else "false"
    return None


def _write(o, parts: list[str], newline: str, step: str) -> None:
    """Append the JSON of ``o`` to ``parts``; ``newline`` is the line break and
    indentation of ``o``'s own level."""
    if isinstance(o, np.ndarray):
        o = o.tolist()
        if not isinstance(o, list):
            parts.append(_scalar(o))
            return
    if isinstance(o, dict):
        if not o:
            parts.append("{}")
            return
        if not all(type(k) is str for k in o):
            o = {str(k): v for k, v in o.items()}       # json_safe's keys, its order
        inner = newline + step
        sep = "{" + inner
        for k, v in o.items():
            leaf = _leaf(v)
            if leaf is not None:
                parts.append(sep + encode_basestring_ascii(k) + ": " + leaf)
            else:
                parts.append(sep + encode_basestring_ascii(k) + ": ")
                _write(v, parts, inner, step)
            sep = "," + inner
        parts.append(newline + "}")
        return
    if isinstance(o, list | tuple):
        if not o:
            parts.append("[]")
            return
        inner = newline + step
        numbers = _number_list(o)
        if numbers is not None:
            parts.append("[" + inner + ("," + inner).join(numbers) + newline + "]")
            return
        sep = "[" + inner
        for v in o:
            leaf = _leaf(v)
            if leaf is not None:
                parts.append(sep + leaf)
            else:
                parts.append(sep)
                _write(v, parts, inner, step)
            sep = "," + inner
        parts.append(newline + "]")
        return
    parts.append(_scalar(o))
