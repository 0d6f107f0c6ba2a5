"""The two raw files of a real circle test: the ball bar's time series and the robot
controller's joint log (read, validate, write). ``dbbcal import ballbar`` turns them into
a circle CSV (:mod:`dbbcal.metrology.ballbar_import`).

Ball-bar time series
--------------------
Optional ``# key: value`` lines first (the keys of the circle CSV: ``name``,
``centre_mm``, ``nominal_length_mm``, ``plane``, ``direction``; the import needs
``centre_mm`` and ``nominal_length_mm``), then the header ``time_s,deviation_mm`` and
one row per sample: the bar's clock in s (strictly increasing) and the reading (bar
length minus nominal length) in mm. The whole record is wanted: the rest before the
feed-in move, the feed-in, the arcs, the feed-out and the rest after it.

Joint log
---------
``#`` lines are comments; the header ``time_s,q1,...,qN`` and one row per sample: the
controller's clock in s (strictly increasing; its own zero and rate) and the joint
positions in degrees (mm for a prismatic joint), as the controller reports them.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dbbcal.errors import InputError
from dbbcal.fileio import atomic_write_text
from dbbcal.metrology.circle_io import CircleMeta

__all__ = ["BallbarSeries", "read_ballbar_series", "read_joint_log", "write_ballbar_series",
           "write_joint_log"]

_META_KEYS = ("name", "centre_mm", "nominal_length_mm", "plane", "direction")


@dataclass
class BallbarSeries:
    """A ball-bar time series: ``time_s`` (M,) s, ``deviation_mm`` (M,) mm, ``meta``,
    ``source`` (the file) and ``given`` (the metadata keys the file states)."""

    time_s: np.ndarray
    deviation_mm: np.ndarray
    meta: CircleMeta
    source: str = "<memory>"
    given: tuple[str, ...] = ()


def _rows(src: str, lines: list[tuple[int, str]], header: list[str]) -> np.ndarray:
    ncol = len(header)
    out = np.empty((len(lines), ncol))
    for r, (k, s) in enumerate(lines):
        cells = s.split(",")
        if len(cells) != ncol:
            raise InputError(f"{src}: line {k}: {len(cells)} values for {ncol} columns "
                             f"({','.join(header)}).")
        for j, c in enumerate(cells):
            try:
                v = float(c)
            except ValueError:
                v = math.nan
            if not math.isfinite(v):
                raise InputError(f"{src}: line {k}, column {header[j]!r}: {c.strip()!r} is "
                                 "not a finite number; fix or delete that row.")
            out[r, j] = v
    return out


def _check_times(src: str, t: np.ndarray, lines: list[tuple[int, str]]) -> None:
    bad = np.flatnonzero(np.diff(t) <= 0)
    if bad.size:
        k = int(bad[0]) + 1
        raise InputError(f"{src}: line {lines[k][0]}, column 'time_s': {t[k]:g} s does not "
                         f"increase (previous {t[k - 1]:g} s); times must be strictly "
                         "increasing.")


def _split(path) -> tuple[str, list[tuple[int, str]], list[tuple[int, str]]]:
    """(source, meta lines, data lines incl. header) with 1-based line numbers."""
    p = Path(path)
    src = str(p)
    try:
        text = p.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise InputError(f"{src}: no such file; check the path.") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{src}: cannot be read as UTF-8 text ({exc}).") from None
    meta, data = [], []
    for k, raw in enumerate(text.splitlines(), start=1):
        s = raw.strip()
        if not s:
            continue
        (meta if s.startswith("#") else data).append((k, s))
    return src, meta, data


def read_ballbar_series(path: str | os.PathLike) -> BallbarSeries:
    """Read a ball-bar time series (format in the module docstring).

    Raises InputError (file, line, column and fix) on a wrong header, a cell that is not
    a finite number, times that do not increase, missing ``centre_mm`` or
    ``nominal_length_mm`` metadata, fewer than 100 samples.
    """
    src, meta_lines, lines = _split(path)
    kw: dict = {}
    for k, s in meta_lines:
        body = s[1:].strip()
        if ":" not in body:
            continue
        key, value = (x.strip() for x in body.split(":", 1))
        if key not in _META_KEYS:
            continue
        where = f"{src}: line {k}, metadata {key!r}"
        if key in ("name", "plane", "direction"):
            kw[key] = value if key == "name" else value.lower()
            continue
        try:
            nums = [float(x) for x in value.split(",") if x.strip()]
        except ValueError:
            raise InputError(f"{where}: {value!r} is not a number (list).") from None
        want = 3 if key == "centre_mm" else 1
        if len(nums) != want:
            raise InputError(f"{where}: needs {want} number(s); got {len(nums)}.")
        kw[key] = np.array(nums) if want == 3 else nums[0]
    for key, example in (("centre_mm", "35.0, 571.0, 120.0"), ("nominal_length_mm", "150.0")):
        if key not in kw:
            raise InputError(f"{src}: missing metadata line '# {key}: ...'; add e.g. "
                             f"'# {key}: {example}' before the header (the import needs "
                             "the centre-ball position and the bar length).")
    try:
        meta = CircleMeta(**kw)
    except InputError as exc:
        raise InputError(f"{src}: {exc}") from None
    if not lines:
        raise InputError(f"{src}: no header row 'time_s,deviation_mm'.")
    header = [h.strip() for h in lines[0][1].split(",")]
    if header != ["time_s", "deviation_mm"]:
        raise InputError(f"{src}: line {lines[0][0]}: header {','.join(header)!r}; a ball-bar "
                         "time series has the columns time_s,deviation_mm (s, mm) in that order.")
    arr = _rows(src, lines[1:], header)
    if arr.shape[0] < 100:
        raise InputError(f"{src}: {arr.shape[0]} samples; a ball-bar record of a circle test "
                         "has thousands (the whole test at the bar's rate).")
    _check_times(src, arr[:, 0], lines[1:])
    return BallbarSeries(arr[:, 0].copy(), arr[:, 1].copy(), meta, src, tuple(kw))


def read_joint_log(path: str | os.PathLike, n_joints: int | None = None
                   ) -> tuple[np.ndarray, np.ndarray, str]:
    """Read a controller joint log: ``(time_s (K,), joints (K, n) deg, source)``.

    ``n_joints`` (the robot's) is checked when given.
    """
    src, _, lines = _split(path)
    if not lines:
        raise InputError(f"{src}: no header row 'time_s,q1,...,qN'.")
    header = [h.strip() for h in lines[0][1].split(",")]
    n = len(header) - 1
    want = ["time_s"] + [f"q{k}" for k in range(1, n + 1)]
    if n < 1 or header != want:
        raise InputError(f"{src}: line {lines[0][0]}: header {','.join(header)!r}; a joint "
                         f"log has the columns {','.join(want if n >= 1 else ['time_s', 'q1'])}"
                         " (s, then degrees) in that order.")
    if n_joints is not None and n != n_joints:
        raise InputError(f"{src}: {n} joint columns but the robot has {n_joints} joints.")
    arr = _rows(src, lines[1:], header)
    if arr.shape[0] < 4:
        raise InputError(f"{src}: {arr.shape[0]} samples; the log must cover the whole test.")
    _check_times(src, arr[:, 0], lines[1:])
    return arr[:, 0].copy(), arr[:, 1:].copy(), src


def _f(v: float) -> str:
    return repr(float(v))


def write_ballbar_series(path: str | os.PathLike, time_s, deviation_mm, meta: CircleMeta,
                         force: bool = False) -> Path:
    """Write a ball-bar time series that :func:`read_ballbar_series` reads back exactly."""
    out = [f"# name: {meta.name}", "# centre_mm: " + ", ".join(_f(v) for v in meta.centre_mm)]
    if meta.nominal_length_mm is not None:
        out.append(f"# nominal_length_mm: {_f(meta.nominal_length_mm)}")
    out += [f"# plane: {meta.plane}", f"# direction: {meta.direction}", "time_s,deviation_mm"]
    out += [f"{_f(t)},{_f(d)}" for t, d in zip(np.asarray(time_s), np.asarray(deviation_mm),
                                                strict=True)]
    return atomic_write_text(path, "\n".join(out) + "\n", force=force)


def write_joint_log(path: str | os.PathLike, time_s, joints_deg, force: bool = False) -> Path:
    """Write a joint log that :func:`read_joint_log` reads back exactly."""
    q = np.asarray(joints_deg, dtype=float)
    out = ["time_s," + ",".join(f"q{k}" for k in range(1, q.shape[1] + 1))]
    out += [",".join([_f(t), *(_f(v) for v in row)]) for t, row in zip(np.asarray(time_s), q,
                                                                     strict=True)]
    return atomic_write_text(path, "\n".join(out) + "\n", force=force)
