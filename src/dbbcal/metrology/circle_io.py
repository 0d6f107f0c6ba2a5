"""Circle-test data (the circle CSV of docs/formats.md): read, validate, write.

File format
-----------
Optional metadata lines first, each ``# key: value`` with keys ``name``, ``centre_mm``
(three numbers, comma separated, base frame), ``nominal_length_mm``, ``plane``
(``xy`` | ``yz`` | ``zx``) and ``direction`` (``cw`` | ``ccw``), and the optional test
conditions of :data:`CONDITION_KEYS` (``setup``, ``date``, ``instrument``, ``feed_mm_s``,
``temperature_air_c``, ``temperature_machine_c``, ``temperature_bar_c``); other ``#``
lines are comments. Then a header row and one row per sample, comma separated:

* ``angle_deg`` (required): bar angle in the circle plane, degrees;
* ``deviation_mm``: bar length minus nominal length, mm (DBB data), and/or
  ``x_mm, y_mm[, z_mm]``: full tool-ball position, mm (simulation, laser tracker);
  at least one of the two is required;
* ``time_s`` (optional): sample time, seconds, strictly increasing;
* ``q1 .. qN`` (optional): joint angles as logged by the controller, degrees.

The rules all dbbcal CSVs share (encoding, comments, separator, strict numbers, the row
limit ``DBBCAL_MAX_ROWS``) are those of :mod:`dbbcal.csv_core`; every error is an
:class:`~dbbcal.errors.InputError` naming the file, the line and column and the
fix. An arc that does not close emits :class:`OpenArcWarning` with its coverage in degrees.
"""

from __future__ import annotations

import math
import os
import warnings
from pathlib import Path

import numpy as np

from dbbcal.arguments import int_argument, number_argument, path_argument
from dbbcal.csv_core import (
    DEFAULT_MAX_ROWS,
    MAX_ROWS_ENV,
    CsvHead,
    check_increasing,
    check_plausible,
    max_rows_limit,
    read_head,
    read_numeric,
    suggest,
)
from dbbcal.errors import InputError
from dbbcal.fileio import MAX_LENGTH_MM, atomic_write_text, parse_number
from dbbcal.metrology.circle_data import (
    CONDITION_KEYS,
    DEFAULT_RANGE_MM,
    CircleData,
    CircleMeta,
    OpenArcWarning,
    _check_closure,
    arc_coverage_deg,
    check_same_circle,
    infer_direction,
    plane_axes,
)

__all__ = [
    "CONDITION_KEYS",
    "DEFAULT_MAX_ROWS",
    "DEFAULT_RANGE_MM",
    "MAX_ROWS_ENV",
    "CircleData",
    "CircleMeta",
    "OpenArcWarning",
    "arc_coverage_deg",
    "check_same_circle",
    "circle_metadata",
    "infer_direction",
    "max_rows_limit",
    "plane_axes",
    "read_circle_csv",
    "write_circle_csv",
]

# plausible magnitudes per column (a larger value is a unit or column mistake)
_PLAUSIBLE = {"time_s": (1e7, "s"), "angle_deg": (1e5, "deg"), "x_mm": (MAX_LENGTH_MM, "mm"),
              "y_mm": (MAX_LENGTH_MM, "mm"), "z_mm": (MAX_LENGTH_MM, "mm"),
              "deviation_mm": (MAX_LENGTH_MM, "mm")}
_PLAUSIBLE_JOINT_DEG = 1e5

_FIXED_COLUMNS = ("time_s", "angle_deg", "deviation_mm", "x_mm", "y_mm", "z_mm")
_META_KEYS = ("name", "centre_mm", "nominal_length_mm", "plane", "direction")
_EXAMPLE_HEADER = "angle_deg,deviation_mm"


# ------------------------------------------------------------------------------- reading


def _parse_meta(key: str, value: str, path: str, lineno: int) -> str | float | np.ndarray:
    where = f"{path}: line {lineno}, metadata {key!r}"
    if key == "name":
        return value
    if key in ("plane", "direction"):
        return value.lower()
    nums = [parse_number(x) for x in value.replace(";", ",").split(",") if x.strip()]
    if key == "nominal_length_mm":
        if len(nums) != 1 or nums[0] is None or not 0 < nums[0] <= MAX_LENGTH_MM:
            raise InputError(f"{where}: {value!r} must be one length in mm, in "
                             f"(0, {MAX_LENGTH_MM:g}]; write e.g. '# nominal_length_mm: 150'.")
        return nums[0]
    if None in nums or not nums:
        raise InputError(f"{where}: {value!r} is not a number list; write e.g. "
                         "'# centre_mm: 35.0, 571.0, 120.0'.")
    if len(nums) != 3:
        raise InputError(f"{where}: needs 3 numbers (x, y, z in mm); got {len(nums)}.")
    return np.array(nums)


def _parse_condition(key: str, value: str, path: str, lineno: int) -> str | float:
    where = f"{path}: line {lineno}, metadata {key!r}"
    if not CONDITION_KEYS[key]:
        if not value:
            raise InputError(f"{where}: empty; give a value or leave the line out.")
        return value
    try:
        v = float(value)
    except ValueError:
        v = float("nan")
    lo, hi = (0.0, 1e4) if key == "feed_mm_s" else (-50.0, 100.0)
    if not (math.isfinite(v) and lo <= v <= hi and (key != "feed_mm_s" or v > 0)):
        raise InputError(f"{where}: {value!r} is not a number in ({lo:g}, {hi:g}] "
                         f"{CONDITION_KEYS[key]}; write e.g. '# {key}: "
                         f"{'100' if key == 'feed_mm_s' else '20.5'}'.")
    return v



def circle_metadata(head: CsvHead) -> dict[str, object]:
    """The circle keys of the ``# key: value`` lines above a CSV's header, parsed: the
    :class:`CircleMeta` keywords (``conditions`` a dict), only the keys the file states.
    Other keys are comments, except a near-miss of a known key (InputError with the
    key it resembles)."""
    src = head.source
    meta_kw: dict[str, object] = {}
    for k, key, value in head.metadata():
        if key in CONDITION_KEYS:
            meta_kw.setdefault("conditions", {})[key] = _parse_condition(key, value, src, k)
        elif key in _META_KEYS:
            meta_kw[key] = _parse_meta(key, value, src, k)
        elif hint := suggest(key, _META_KEYS, cutoff=0.8):
            best = hint.split("'")[1]
            raise InputError(f"{src}: line {k}: unknown metadata key {key!r}; did you mean "
                             f"{best!r}? Valid keys: {', '.join(_META_KEYS)}.")
    return meta_kw


def _circle_columns(head: CsvHead) -> tuple[dict[str, int], list[int]]:
    """(fixed column -> position, joint positions q1..qN) of a circle CSV header, with its
    checks: unknown columns (a near-miss is an error, others are ignored with a warning),
    angle_deg required, deviation_mm and/or x_mm, y_mm[, z_mm]."""
    where = head.where()
    col = head.columns(_FIXED_COLUMNS)
    qcols = head.joint_columns()
    for j, h in enumerate(head.header):
        if h in col or j in qcols:
            continue
        if not h or suggest(h, [*_FIXED_COLUMNS, "q1"]):
            raise head.unknown(j, f"{', '.join(_FIXED_COLUMNS)}, q1..qN",
                               [*_FIXED_COLUMNS, "q1"])
        warnings.warn(f"{head.source}: column {h!r} is not a circle-CSV column; ignored.",
                      stacklevel=3)
    if "angle_deg" not in col:
        raise head.missing("angle_deg", rename=", in degrees")
    has_xy = "x_mm" in col or "y_mm" in col
    if has_xy and not ("x_mm" in col and "y_mm" in col):
        missing = "y_mm" if "x_mm" in col else "x_mm"
        raise InputError(f"{where}: position data needs both x_mm and y_mm; {missing!r} is "
                         "missing.")
    if "z_mm" in col and not has_xy:
        raise InputError(f"{where}: z_mm without x_mm and y_mm.")
    if "deviation_mm" not in col and not has_xy:
        raise InputError(f"{where}: required column 'deviation_mm' is missing (or give "
                         "positions as x_mm, y_mm[, z_mm]). Columns found: "
                         + ", ".join(head.header) + ".")
    return col, qcols


def read_circle_csv(
    path: str | os.PathLike,
    *,
    range_mm: float | None = DEFAULT_RANGE_MM,
    max_rows: int | None = None,
) -> CircleData:
    """Read and validate a circle CSV (format in the module docstring).

    Parameters
    ----------
    path:
        The CSV file.
    range_mm:
        Instrument measuring range, +-mm: a ``deviation_mm`` beyond it is an error
        (None disables the check).
    max_rows:
        Most data rows accepted (default :func:`max_rows_limit`: the environment variable
        ``DBBCAL_MAX_ROWS``, else :data:`DEFAULT_MAX_ROWS`); a longer file is refused.

    Returns
    -------
    CircleData
        With ``source`` = the path and ``meta`` from the ``#`` lines (None if there
        are none).

    Raises
    ------
    InputError
        Missing or misnamed columns (with the closest valid name), a cell that is not
        a finite number (its line and column), a ragged row, ``time_s`` not strictly
        increasing, a reading outside the range, fewer than 3 samples.
    """
    p = path_argument(path, "read_circle_csv: path")
    if range_mm is not None:
        number_argument(range_mm, "read_circle_csv: range_mm", lo=0, lo_open=True, unit="mm")
    limit = max_rows_limit() if max_rows is None else int_argument(
        max_rows, "read_circle_csv: max_rows", lo=3)
    head = read_head(p, "circle CSV", _EXAMPLE_HEADER)
    src = head.source
    meta_kw = circle_metadata(head)
    col, qcols = _circle_columns(head)
    arr, lines = _read_rows(head, col, qcols, limit)

    def get(name):
        return arr[:, col[name]].copy() if name in col else None

    t = get("time_s")
    if t is not None:
        check_increasing(head, t, lines)
    dev = get("deviation_mm")
    if dev is not None and range_mm is not None:
        _check_range(head, dev, lines, range_mm)
    xyz = None
    if "x_mm" in col:
        names = ["x_mm", "y_mm"] + (["z_mm"] if "z_mm" in col else [])
        xyz = arr[:, [col[c] for c in names]]
    joints = arr[:, qcols] if qcols else None
    data = CircleData(
        angle_deg=get("angle_deg"),
        deviation_mm=dev,
        time_s=t,
        joints_deg=joints,
        xyz_mm=xyz,
        source=src,
        meta=_circle_meta(meta_kw, src),
    )
    _check_closure(data.angle_deg, src)
    return data


def _read_rows(head: CsvHead, col: dict[str, int], qcols: list[int], limit: int):
    """The data rows (R, columns) as floats and their file line numbers (R,), at least 3
    rows and every value plausible (the fixed columns' bounds; joints in deg)."""
    arr, lines = read_numeric(head, limit)
    if arr.shape[0] < 3:
        raise InputError(
            f"{head.source}: {arr.shape[0]} data row(s); a circle test needs at least 3 "
            "samples (normally hundreds or thousands)."
        )
    bounds = {name: _PLAUSIBLE.get(name, (_PLAUSIBLE_JOINT_DEG, "deg"))
              for name in [*col, *(head.header[j] for j in qcols)]}
    check_plausible(head, arr, lines, bounds)
    return arr, lines


def _check_range(head: CsvHead, dev: np.ndarray, lines, range_mm: float) -> None:
    """InputError naming the first row whose ``deviation_mm`` (mm) lies outside the
    instrument range +-``range_mm``."""
    bad = np.flatnonzero(np.abs(dev) > range_mm)
    if bad.size:
        k = int(bad[0])
        raise InputError(
            f"{head.where(lines[k], 'deviation_mm')}: reading {float(dev[k]):g} mm is "
            f"outside the instrument range +-{range_mm:g} mm ({bad.size} such rows). "
            "Check that the file holds deviations (bar length minus nominal length), not bar "
            "lengths, and the set-up; or allow a wider range (--range)."
        )


def _circle_meta(meta_kw: dict[str, object], src: str) -> CircleMeta | None:
    """The :class:`CircleMeta` of the parsed ``#`` lines (None without any); its errors
    name the file."""
    if not meta_kw:
        return None
    try:
        return CircleMeta(**meta_kw, written=frozenset(meta_kw))
    except InputError as exc:
        raise InputError(f"{src}: {exc}") from None


# ------------------------------------------------------------------------------- writing


def _fmt(v: float) -> str:
    return repr(float(v))


def write_circle_csv(
    path: str | os.PathLike,
    data: CircleData,
    force: bool = False,
    meta: CircleMeta | None = None,
) -> Path:
    """Write ``data`` as a circle CSV that :func:`read_circle_csv` reads back exactly.

    Columns: ``time_s`` (if any), ``angle_deg``, ``deviation_mm`` (if any),
    ``x_mm, y_mm[, z_mm]`` (if any), ``q1..qN`` (if any); floats in shortest
    round-trip form. ``meta`` (default ``data.meta``) is written as ``#`` lines.
    The write is atomic; an existing file is refused unless ``force``.
    """
    meta = meta if meta is not None else data.meta
    out: list[str] = []
    if meta is not None:
        out.append(f"# name: {meta.name}")
        out.append("# centre_mm: " + ", ".join(_fmt(v) for v in meta.centre_mm))
        if meta.nominal_length_mm is not None:
            out.append(f"# nominal_length_mm: {_fmt(meta.nominal_length_mm)}")
        out.append(f"# plane: {meta.plane}")
        out.append(f"# direction: {meta.direction}")
        for key, v in meta.conditions.items():
            out.append(f"# {key}: {_fmt(v) if CONDITION_KEYS.get(key) else v}")
    cols: list[tuple[str, np.ndarray]] = []
    if data.time_s is not None:
        cols.append(("time_s", data.time_s))
    cols.append(("angle_deg", data.angle_deg))
    if data.deviation_mm is not None:
        cols.append(("deviation_mm", data.deviation_mm))
    if data.xyz_mm is not None:
        for j, name in enumerate(("x_mm", "y_mm", "z_mm")[: data.xyz_mm.shape[1]]):
            cols.append((name, data.xyz_mm[:, j]))
    if data.joints_deg is not None:
        for j in range(data.joints_deg.shape[1]):
            cols.append((f"q{j + 1}", data.joints_deg[:, j]))
    for name, v in cols:
        if not np.all(np.isfinite(v)):
            k = int(np.flatnonzero(~np.isfinite(v))[0])
            raise InputError(
                f"{path}: refusing to write a non-finite {name} at sample {k}; the reader "
                "would reject the file."
            )
    out.append(",".join(name for name, _ in cols))
    mat = np.column_stack([v for _, v in cols])
    out.extend(",".join(_fmt(v) for v in row) for row in mat)
    return atomic_write_text(path, "\n".join(out) + "\n", force=force)
