"""Checks of the arguments a public function receives, at its entry.

Every public function of dbbcal (the front door ``dbbcal.read_campaign`` ...
``dbbcal.verify``, the file readers) checks its arguments with these before it does any
work, so a wrong argument is an :class:`~dbbcal.errors.InputError` naming the argument
and what it takes, never a ``TypeError`` or ``AttributeError`` from deep inside:

* a wrong type raises :class:`~dbbcal.errors.InputTypeError` (also a ``TypeError``);
* a wrong value (NaN, out of range, a wrong shape, a NUL byte in a path) raises
  :class:`~dbbcal.errors.InputError` (also a ``ValueError``).
"""

from __future__ import annotations

import math
import numbers
import os
import warnings
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from dbbcal.errors import InputError, InputTypeError

__all__ = ["MAX_JOINTS", "NOT_GIVEN", "array_argument", "choice_argument", "flag_argument",
           "int_argument", "joints_argument", "number_argument", "path_argument", "type_name"]

MAX_JOINTS = 64
"""Most joints of a serial arm dbbcal accepts (industrial arms have 4 to 7)."""


def type_name(value) -> str:
    """The type of ``value`` for a message (``'NoneType'``, ``'list'``, ``'bytes'``)."""
    return type(value).__name__


def path_argument(value, name: str) -> Path:
    """``value`` as a Path: a ``str`` or ``os.PathLike`` naming a file (not bytes, not
    empty, no NUL byte).

    Raises
    ------
    InputTypeError
        Not a str or os.PathLike (``None``, a number, bytes).
    InputError
        Empty, or a NUL byte in it (no file system has such a name).
    """
    if isinstance(value, str | os.PathLike):
        text = os.fspath(value)
    else:
        text = value
    if isinstance(text, bytes) or not isinstance(text, str):
        raise InputTypeError(f"{name}: expected a file path (a str or pathlib.Path), got "
                             f"{type_name(value)}.")
    if not text.strip():
        raise InputError(f"{name}: the path is empty; give the file's path.")
    if "\0" in text:
        raise InputError(f"{name}: {text!r} contains a NUL byte (\\0), which no file name "
                         "can hold; check where the path was built.")
    return Path(text)


def flag_argument(value, name: str) -> bool:
    """``value`` as a bool: ``True``/``False`` (numpy's too); InputTypeError otherwise (a
    string ``"no"`` would be true)."""
    if isinstance(value, bool | np.bool_):
        return bool(value)
    raise InputTypeError(f"{name}: expected True or False, got {type_name(value)} "
                         f"{value!r:.40}.")


def number_argument(value, name: str, *, lo: float | None = None, hi: float | None = None,
                    lo_open: bool = False, unit: str = "") -> float:
    """``value`` as a finite float in ``[lo, hi]`` (``(lo, hi]`` with ``lo_open``).

    Raises
    ------
    InputTypeError
        Not a real number (bools are refused: ``True`` is no length).
    InputError
        NaN, infinite, or outside the range.
    """
    if isinstance(value, bool | np.bool_) or not isinstance(value, numbers.Real):
        raise InputTypeError(f"{name}: expected a number{f' ({unit})' if unit else ''}, got "
                             f"{type_name(value)}.")
    v = float(value)
    below = lo is not None and (v <= lo if lo_open else v < lo)
    if not math.isfinite(v) or below or (hi is not None and v > hi):
        left = "(" if lo_open else "["
        rng = f"{left}{'-inf' if lo is None else f'{lo:g}'}, {'inf' if hi is None else f'{hi:g}'}]"
        raise InputError(f"{name}: {v!r} is not a finite number in {rng}"
                         f"{f' {unit}' if unit else ''}.")
    return v


def int_argument(value, name: str, *, lo: int | None = None, hi: int | None = None) -> int:
    """``value`` as an int in ``[lo, hi]`` (numpy integers accepted, bools and floats not)."""
    if isinstance(value, bool | np.bool_) or not isinstance(value, numbers.Integral):
        raise InputTypeError(f"{name}: expected a whole number, got {type_name(value)}.")
    v = int(value)
    if (lo is not None and v < lo) or (hi is not None and v > hi):
        raise InputError(f"{name}: {v} is outside [{'-inf' if lo is None else lo}, "
                         f"{'inf' if hi is None else hi}].")
    return v


def choice_argument(value, name: str, choices: Sequence[str]) -> str:
    """``value`` if it is one of the strings ``choices``."""
    if not isinstance(value, str):
        raise InputTypeError(f"{name}: expected one of {', '.join(map(repr, choices))}, got "
                             f"{type_name(value)}.")
    if value not in choices:
        raise InputError(f"{name}: {value!r} is not one of {', '.join(map(repr, choices))}.")
    return value


def array_argument(value, name: str, *, ndim: Sequence[int] = (1, 2),
                   columns: int | None = None, unit: str = "",
                   bound: float | None = None) -> np.ndarray:
    """``value`` as a finite float array of ``ndim`` dimensions (a 1-D array is one row
    when 2 is allowed), with ``columns`` entries per row when given, at least one row, and
    entries of magnitude at most ``bound``.

    Raises
    ------
    InputTypeError
        Not numbers (strings, None, objects), or a ragged nesting.
    InputError
        Wrong dimensions or column count, no rows, NaN/infinity, beyond ``bound``.
    """
    what = f"{name}: expected an array of numbers{f' ({unit})' if unit else ''}"
    if isinstance(value, str | bytes | dict) or value is None:
        raise InputTypeError(f"{what}, got {type_name(value)}.")
    try:
        a = np.asarray(value)
    except (TypeError, ValueError):
        raise InputTypeError(f"{what}, got {type_name(value)} (ragged or not numbers)."
                             ) from None
    if a.dtype == object or not (np.issubdtype(a.dtype, np.number)
                                 or np.issubdtype(a.dtype, np.bool_)):
        raise InputTypeError(f"{what}, got {type_name(value)} of {a.dtype} values.")
    if np.iscomplexobj(a):
        raise InputTypeError(f"{what}, got complex numbers.")
    a = a.astype(float)
    if a.ndim == 1 and 2 in ndim and 1 not in ndim:
        a = a[None, :]
    if a.ndim not in ndim:
        raise InputError(f"{what} of {' or '.join(map(str, ndim))} dimension(s), got shape "
                         f"{a.shape}.")
    if columns is not None and a.ndim == 2 and a.shape[1] != columns:
        raise InputError(f"{name}: {a.shape[1]} values per row; give {columns} (one per "
                         f"joint), shape (N, {columns}).")
    if a.size == 0:
        raise InputError(f"{name}: empty; give at least one row.")
    if not np.all(np.isfinite(a)):
        raise InputError(f"{name}: holds NaN or infinite values; give finite numbers.")
    if bound is not None and np.abs(a).max() > bound:
        raise InputError(f"{name}: {np.abs(a).max():g} is beyond the plausible range "
                         f"+-{bound:g}{f' {unit}' if unit else ''}.")
    return a


NOT_GIVEN = object()
"""The default of a deprecated argument: tells "not given" from any value, None included."""


def joints_argument(where: str, prismatic, *, q_rad=None, q_deg=None, q=NOT_GIVEN,
                    old: str = "q", stacklevel: int = 3):
    """Joint values in the library's units (rad; mm for a prismatic joint) from exactly
    one of ``q_rad`` (as they are), ``q_deg`` (degrees; mm for a prismatic joint) or the
    deprecated unit-less name ``old`` (``q``: radians, as before, with a
    :class:`DeprecationWarning` pointing ``stacklevel`` frames up: the caller of the
    function that calls this). ``prismatic``: (n,) bool of the robot's joints.
    Shapes are left to the caller's own checks ((n,) or (N, n)).

    Raises
    ------
    InputError
        None or more than one of them given.
    """
    given = [name for name, v in (("q_rad", q_rad), ("q_deg", q_deg)) if v is not None]
    if q is not NOT_GIVEN:
        given.append(old)
    if len(given) != 1:
        raise InputError(f"{where}: give the joints as exactly one of q_rad= (radians) or "
                         f"q_deg= (degrees){'; got ' + ', '.join(given) if given else ''}")
    if q is not NOT_GIVEN:
        warnings.warn(f"{where}: the argument {old}= is deprecated: it means radians, as "
                      f"before; say so with {old}_rad= (or give degrees with {old}_deg=)",
                      DeprecationWarning, stacklevel=stacklevel)
        return q
    if q_rad is not None:
        return q_rad
    try:
        deg = np.asarray(q_deg, dtype=float)
    except (TypeError, ValueError):
        raise InputTypeError(f"{where}: q_deg= takes joint values in degrees (numbers, "
                             f"(n,) or (N, n)), got {type_name(q_deg)}") from None
    return np.where(np.asarray(prismatic, bool), deg, np.radians(deg))
