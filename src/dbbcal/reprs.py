"""Short reprs: every public object of dbbcal reads on one line of under
:data:`MAX_REPR` characters (scipy's ``OptimizeResult`` style), whatever data it holds.

:func:`compact_repr` is the repr of a data class that has no better one of its own:
``Name(field=value, ...)`` with arrays shown by their shape, long sequences and mappings
by their length, long strings cut, nested objects by their own (short) repr, and the
fields that do not fit left out with a count. Classes assign it: ``__repr__ =
compact_repr``; a class may list the fields worth showing in ``_repr_fields``.
"""

from __future__ import annotations

import dataclasses
import numbers

import numpy as np

__all__ = ["MAX_REPR", "compact_repr", "short_value"]

MAX_REPR = 300
"""Longest repr of a public object (characters): a line or two of a terminal."""
_NESTED = 80
"""A nested object's own repr is shown when it is at most this long."""


def short_value(v, budget: int = _NESTED) -> str:
    """``v`` in at most about ``budget`` characters."""
    if v is None or isinstance(v, bool):
        return repr(v)
    if isinstance(v, numbers.Integral):
        return str(int(v))
    if isinstance(v, numbers.Real):
        return f"{float(v):.6g}"
    if isinstance(v, str):
        return repr(v) if len(v) <= 40 else repr(v[:37] + "...")
    if isinstance(v, np.ndarray):
        if v.size <= 4 and v.ndim <= 1 and v.dtype.kind in "biuf":
            return "[" + ", ".join(short_value(x) for x in v.tolist()) + "]"
        return f"array{tuple(v.shape)}"
    if isinstance(v, list | tuple):
        if not v:
            return "[]" if isinstance(v, list) else "()"
        if len(v) <= 3:
            parts = [short_value(x, budget // 3) for x in v]
            text = ", ".join(parts)
            if len(text) <= budget:
                return ("[" + text + "]") if isinstance(v, list) else ("(" + text + ")")
        return f"[{len(v)} {type(v[0]).__name__}]"
    if isinstance(v, dict):
        if len(v) <= 2:
            text = ", ".join(f"{k!r}: {short_value(x, budget // 2)}" for k, x in v.items())
            if len(text) <= budget:
                return "{" + text + "}"
        return f"{{{len(v)} keys}}"
    try:
        text = repr(v)
    except Exception:                      # a repr must never fail
        text = ""
    if text and len(text) <= budget and "\n" not in text:
        return text
    return f"{type(v).__name__}(...)"


def _fields(obj) -> list[str]:
    names = getattr(obj, "_repr_fields", None)
    if names is not None:
        return list(names)
    if dataclasses.is_dataclass(obj):
        return [f.name for f in dataclasses.fields(obj) if f.repr]
    return [k for k in vars(obj) if not k.startswith("_")]


def compact_repr(obj) -> str:
    """``Name(field=value, ...)`` under :data:`MAX_REPR` characters (module docstring)."""
    head = type(obj).__name__ + "("
    parts, left = [], 0
    names = _fields(obj)
    for i, name in enumerate(names):
        try:
            value = short_value(getattr(obj, name))
        except Exception:
            value = "?"
        part = f"{name}={value}"
        more = len(names) - i - 1
        tail = f", ... {more} more" if more else ""
        if len(head) + len(", ".join([*parts, part])) + len(tail) + 1 > MAX_REPR:
            left = len(names) - i
            break
        parts.append(part)
    text = head + ", ".join(parts)
    if left:
        text += f", ... {left} more"
    return text + ")"
