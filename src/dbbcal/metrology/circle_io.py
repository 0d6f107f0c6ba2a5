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

Every error is an :class:`~dbbcal.errors.InputError` naming the file, the line and
column and the fix. An arc that does not close emits :class:`OpenArcWarning` with its
coverage in degrees.
"""

from __future__ import annotations

import difflib
import math
import os
import re
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dbbcal.errors import InputError
from dbbcal.fileio import MAX_LENGTH_MM, atomic_write_text, number_hint, parse_number

__all__ = [
    "CONDITION_KEYS",
    "DEFAULT_RANGE_MM",
    "CircleData",
    "CircleMeta",
    "OpenArcWarning",
    "arc_coverage_deg",
    "check_same_circle",
    "infer_direction",
    "plane_axes",
    "read_circle_csv",
    "write_circle_csv",
]

DEFAULT_RANGE_MM = 1.0
"""Default DBB measuring range, +-mm (docs/paper.md section 4)."""

DEFAULT_MAX_ROWS = 2_000_000
"""Default most data rows of one circle CSV: admits a raw 1 kHz record of 33 minutes
(a ten-minute record is 600,000 rows); parsing 1,000,000 rows takes 0.5-1.4 s of CPU and
at most 2.5x the file's size in memory. Change it with the environment variable
``DBBCAL_MAX_ROWS``."""

MAX_ROWS_ENV = "DBBCAL_MAX_ROWS"

# plausible magnitudes per column (a larger value is a unit or column mistake)
_PLAUSIBLE = {"time_s": (1e7, "s"), "angle_deg": (1e5, "deg"), "x_mm": (MAX_LENGTH_MM, "mm"),
              "y_mm": (MAX_LENGTH_MM, "mm"), "z_mm": (MAX_LENGTH_MM, "mm"),
              "deviation_mm": (MAX_LENGTH_MM, "mm")}
_PLAUSIBLE_JOINT_DEG = 1e5

_FIXED_COLUMNS = ("time_s", "angle_deg", "deviation_mm", "x_mm", "y_mm", "z_mm")
_Q_RE = re.compile(r"^q([1-9][0-9]*)$")
_PLANES = {"xy": (0, 1, 2), "yz": (1, 2, 0), "zx": (2, 0, 1)}
_META_KEYS = ("name", "centre_mm", "nominal_length_mm", "plane", "direction")
CONDITION_KEYS = {"setup": "", "date": "", "instrument": "", "feed_mm_s": "mm/s",
                  "temperature_air_c": "°C", "temperature_machine_c": "°C",
                  "temperature_bar_c": "°C"}
"""Optional test-condition header keys -> unit ("" for text); kept in
``CircleMeta.conditions`` and shown on the report's set-up pages."""


class OpenArcWarning(UserWarning):
    """The samples do not go all the way round the circle."""


def plane_axes(plane: str) -> tuple[int, int, int]:
    """Indices (u, v, normal) of the base-frame axes of a circle plane ``xy``/``yz``/``zx``.

    The bar angle is measured from the u axis towards the v axis.
    """
    try:
        return _PLANES[plane]
    except KeyError:
        raise InputError(
            f"plane {plane!r} is not one of {sorted(_PLANES)}; use 'xy' for a horizontal circle."
        ) from None


@dataclass(frozen=True)
class CircleMeta:
    """What a circle test was: name, centre ball (3,) mm, bar length mm, plane, direction."""

    name: str = ""
    centre_mm: np.ndarray = field(default_factory=lambda: np.zeros(3))
    nominal_length_mm: float | None = None
    plane: str = "xy"
    direction: str = "ccw"
    written: frozenset = frozenset()
    """The keys the file actually had (the others are defaults)."""
    conditions: dict = field(default_factory=dict)
    """Test conditions from the optional header keys (:data:`CONDITION_KEYS`): text, or
    a float for the keys with a unit."""

    def __post_init__(self) -> None:
        c = np.asarray(self.centre_mm, dtype=float).reshape(-1)
        if c.shape != (3,) or not np.all(np.isfinite(c)):
            raise InputError(f"circle metadata: centre_mm must be 3 finite numbers; got {c!r}.")
        object.__setattr__(self, "centre_mm", c)
        unknown = sorted(set(self.conditions) - set(CONDITION_KEYS))
        if unknown:
            raise InputError(f"circle metadata: unknown condition(s) {unknown}; known: "
                             f"{', '.join(CONDITION_KEYS)}.")
        plane_axes(self.plane)
        if self.direction not in ("cw", "ccw"):
            raise InputError(
                f"circle metadata: direction {self.direction!r} must be 'cw' or 'ccw'."
            )
        if self.nominal_length_mm is not None:
            L = float(self.nominal_length_mm)
            if not (math.isfinite(L) and L > 0):
                raise InputError(
                    f"circle metadata: nominal_length_mm must be a positive number; got {L!r}."
                )
            object.__setattr__(self, "nominal_length_mm", L)


@dataclass
class CircleData:
    """One circle test, as arrays.

    Attributes
    ----------
    angle_deg:
        (N,) bar angle in the circle plane, degrees.
    deviation_mm:
        (N,) DBB reading (bar length minus nominal length), mm, or None.
    time_s:
        (N,) sample times, s, strictly increasing, or None.
    joints_deg:
        (N, n) joint angles, degrees, or None.
    xyz_mm:
        (N, 2) or (N, 3) tool-ball positions, mm, or None.
    source:
        Where the data came from (file path), used in messages.
    meta:
        Optional :class:`CircleMeta`.
    """

    angle_deg: np.ndarray
    deviation_mm: np.ndarray | None = None
    time_s: np.ndarray | None = None
    joints_deg: np.ndarray | None = None
    xyz_mm: np.ndarray | None = None
    source: str = "<memory>"
    meta: CircleMeta | None = None

    def __post_init__(self) -> None:
        src = self.source
        a = np.asarray(self.angle_deg, dtype=float)
        if a.ndim != 1 or a.size == 0:
            raise InputError(f"{src}: angle_deg must be a non-empty 1-D array; got {a.shape}.")
        n = a.size
        self.angle_deg = a

        def vec(name, v, cols=None):
            if v is None:
                return None
            v = np.asarray(v, dtype=float)
            want = (n,) if cols is None else None
            ok = v.shape == want if cols is None else (v.ndim == 2 and v.shape[0] == n)
            if cols is not None and ok:
                ok = v.shape[1] in cols
            if not ok:
                raise InputError(
                    f"{src}: {name} has shape {v.shape}; expected "
                    + (f"({n},)" if cols is None else f"({n}, k), k in {min(cols)}..{max(cols)}")
                    + " to match angle_deg."
                )
            return v

        self.deviation_mm = vec("deviation_mm", self.deviation_mm)
        self.time_s = vec("time_s", self.time_s)
        self.joints_deg = vec("joints_deg", self.joints_deg, cols=range(1, 100))
        self.xyz_mm = vec("xyz_mm", self.xyz_mm, cols=(2, 3))
        if self.deviation_mm is None and self.xyz_mm is None:
            raise InputError(
                f"{src}: neither deviation_mm nor xyz_mm given; a circle test needs one of them."
            )

    @property
    def n_samples(self) -> int:
        """Number of samples N."""
        return int(self.angle_deg.size)

    def profile(
        self,
        nominal_length_mm: float | None = None,
        centre_mm=None,
        plane: str | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """The measured profile about the nominal centre: (angle_rad (N,), radius_mm (N,)).

        DBB data: angle = ``angle_deg`` in radians, radius = nominal length + deviation
        (``nominal_length_mm`` or ``meta.nominal_length_mm`` required). Position data
        (only when there is no ``deviation_mm``): the positions minus the centre
        (``centre_mm`` or ``meta.centre_mm``; for 2-column positions its first two
        components), projected on the plane (``plane`` or ``meta.plane``, default xy);
        angle and radius are those of the actual point.
        """
        meta = self.meta or CircleMeta()
        if self.deviation_mm is not None:
            L = nominal_length_mm if nominal_length_mm is not None else meta.nominal_length_mm
            if L is None:
                raise InputError(
                    f"{self.source}: the nominal bar length is needed to turn deviations into "
                    "radii; pass --length MM (or add '# nominal_length_mm: ...' to the file)."
                )
            if not (math.isfinite(float(L)) and float(L) > 0):
                raise InputError(
                    f"{self.source}: nominal length {float(L):g} must be positive, in mm."
                )
            return np.radians(self.angle_deg), float(L) + self.deviation_mm
        c = np.asarray(centre_mm if centre_mm is not None else meta.centre_mm, dtype=float)
        p = self.xyz_mm
        if p.shape[1] == 2:
            d = p - c.reshape(-1)[:2]
            u, v = d[:, 0], d[:, 1]
        else:
            iu, iv, _ = plane_axes(plane or meta.plane)
            d = p - c.reshape(3)
            u, v = d[:, iu], d[:, iv]
        return np.arctan2(v, u), np.hypot(u, v)

    def coverage_deg(self) -> float:
        """Angular coverage of the samples, degrees (360 minus the largest angular gap)."""
        return arc_coverage_deg(self.angle_deg)


def check_same_circle(a: CircleData, b: CircleData) -> None:
    """InputError unless two runs can be the same circle test: the centre, plane and bar
    length their files state (when both state them) agree. Names may differ by design
    (``P01-ccw``, ``P01-cw``)."""
    ma, mb = a.meta, b.meta
    if ma is None or mb is None:
        return
    both = ma.written & mb.written
    if "centre_mm" in both and float(np.abs(ma.centre_mm - mb.centre_mm).max()) > 1e-6:
        raise InputError(f"{b.source}: centre {mb.centre_mm.tolist()} mm, but {a.source} has "
                         f"{ma.centre_mm.tolist()} mm: not the same circle.")
    for key in ("plane", "nominal_length_mm"):
        if key in both and getattr(ma, key) != getattr(mb, key):
            raise InputError(f"{b.source}: {key} {getattr(mb, key)!r}, but {a.source} has "
                             f"{getattr(ma, key)!r}: not the same circle.")


def infer_direction(angle_deg) -> str:
    """``"ccw"`` if the angles mostly increase in time order, else ``"cw"``.

    Angles in degrees, (N,), in the order they were recorded; steps are unwrapped so a
    pass through 360/0 counts as a small step.
    """
    a = np.radians(np.asarray(angle_deg, dtype=float))
    return "ccw" if float(np.sum(np.diff(np.unwrap(a)))) >= 0 else "cw"


def arc_coverage_deg(angle_deg) -> float:
    """360 degrees minus the largest gap between angularly adjacent samples, degrees."""
    a = np.sort(np.mod(np.asarray(angle_deg, dtype=float), 360.0))
    if a.size < 2:
        return 0.0
    gaps = np.diff(np.r_[a, a[0] + 360.0])
    return float(360.0 - gaps.max())


def _check_closure(angle_deg: np.ndarray, source: str) -> None:
    a = np.sort(np.mod(angle_deg, 360.0))
    if a.size < 2:
        return
    gaps = np.diff(np.r_[a, a[0] + 360.0])
    typical = float(np.median(gaps))
    largest = float(gaps.max())
    if largest > max(3.0 * typical, 1.0):
        warnings.warn(
            f"{source}: the arc does not close: the samples cover {360.0 - largest:.1f} deg of "
            f"360 (largest gap {largest:.1f} deg, typical step {typical:.3g} deg). Roundness "
            "figures of an open arc are not those of a full circle; record a full turn.",
            OpenArcWarning,
            stacklevel=3,
        )


# ------------------------------------------------------------------------------- reading


def _suggest(name: str) -> str:
    known = [*_FIXED_COLUMNS, "q1"]
    m = difflib.get_close_matches(name.lower(), known, n=1, cutoff=0.6)
    return f" Did you mean {m[0]!r}?" if m else ""


def _parse_meta(key: str, value: str, path: str, lineno: int) -> object:
    where = f"{path}: line {lineno}, metadata {key!r}"
    if key == "name":
        return value
    if key in ("plane", "direction"):
        return value.lower()
    try:
        nums = [parse_number(x) for x in value.replace(";", ",").split(",") if x.strip()]
        if None in nums or not nums:
            raise ValueError
        if key == "nominal_length_mm":
            if len(nums) != 1 or not 0 < nums[0] <= MAX_LENGTH_MM:
                raise InputError(f"{where}: {value!r} must be one length in mm, in "
                                 f"(0, {MAX_LENGTH_MM:g}].")
            return nums[0]
    except ValueError:
        raise InputError(
            f"{where}: {value!r} is not a number list; "
            "write e.g. '# centre_mm: 35.0, 571.0, 120.0'."
        ) from None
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
    p = Path(path)
    src = str(p)
    limit = max_rows_limit() if max_rows is None else int(max_rows)
    lines, header_line = _read_head(p, src)
    meta_kw: dict[str, object] = {}
    for i, raw in enumerate(lines[:header_line]):
        s = raw.strip()
        if not s:
            continue
        if s.startswith("#"):
            body = s[1:].strip()
            if ":" in body:
                key, value = (x.strip() for x in body.split(":", 1))
                if key in CONDITION_KEYS:
                    meta_kw.setdefault("conditions", {})[key] = _parse_condition(
                        key, value, src, i + 1)
                elif key in _META_KEYS:
                    meta_kw[key] = _parse_meta(key, value, src, i + 1)
                elif difflib.get_close_matches(key, _META_KEYS, n=1, cutoff=0.8):
                    best = difflib.get_close_matches(key, _META_KEYS, n=1, cutoff=0.8)[0]
                    raise InputError(
                        f"{src}: line {i + 1}: unknown metadata key {key!r}; did you mean "
                        f"{best!r}? Valid keys: {', '.join(_META_KEYS)}."
                    )
    header = [h.strip() for h in lines[header_line].split(",")]
    if len(header) == 1 and (";" in header[0] or "\t" in header[0]):
        raise InputError(
            f"{src}: line {header_line + 1}: the header has no commas; the circle CSV is comma "
            "separated (found ';' or tabs). Save it with ',' as the separator."
        )
    col: dict[str, int] = {}
    qcols: dict[int, int] = {}
    for j, h in enumerate(header):
        if h in col or (h.startswith("q") and _Q_RE.match(h) and int(h[1:]) in qcols):
            raise InputError(f"{src}: line {header_line + 1}: column {h!r} appears twice.")
        if h in _FIXED_COLUMNS:
            col[h] = j
            continue
        m = _Q_RE.match(h)
        if m:
            qcols[int(m.group(1))] = j
            continue
        hint = _suggest(h)
        if hint or not h:
            raise InputError(
                f"{src}: line {header_line + 1}, column {j + 1}: unknown column {h!r}.{hint} "
                f"Valid columns: {', '.join(_FIXED_COLUMNS)}, q1..qN."
            )
        warnings.warn(f"{src}: column {h!r} is not a circle-CSV column; ignored.", stacklevel=2)
    if "angle_deg" not in col:
        near = [h for h in header if difflib.get_close_matches(h.lower(), ["angle_deg"], 1, 0.5)]
        hint = f" (found {near[0]!r}: rename it to 'angle_deg', in degrees)" if near else ""
        raise InputError(
            f"{src}: line {header_line + 1}: required column 'angle_deg' is missing{hint}."
        )
    has_xy = "x_mm" in col or "y_mm" in col
    if has_xy and not ("x_mm" in col and "y_mm" in col):
        missing = "y_mm" if "x_mm" in col else "x_mm"
        raise InputError(
            f"{src}: line {header_line + 1}: position data needs both x_mm and y_mm; "
            f"{missing!r} is missing."
        )
    if "z_mm" in col and not has_xy:
        raise InputError(f"{src}: line {header_line + 1}: z_mm without x_mm and y_mm.")
    if "deviation_mm" not in col and not has_xy:
        raise InputError(
            f"{src}: line {header_line + 1}: required column 'deviation_mm' is missing (or "
            "give positions as x_mm, y_mm[, z_mm]). Columns found: " + ", ".join(header) + "."
        )
    if qcols and sorted(qcols) != list(range(1, len(qcols) + 1)):
        gap = next(k for k in range(1, len(qcols) + 2) if k not in qcols)
        raise InputError(
            f"{src}: line {header_line + 1}: joint columns must be q1..qN without gaps; "
            f"'q{gap}' is missing."
        )

    arr = _parse_rows(p, src, header_line, header, limit)
    if arr.shape[0] < 3:
        raise InputError(
            f"{src}: {arr.shape[0]} data row(s); a circle test needs at least 3 samples "
            "(normally hundreds or thousands)."
        )
    lines_arr = _LineNumbers(p, header_line)
    for name, j in [*col.items(), *((f"q{k}", j) for k, j in qcols.items())]:
        bound, unit = _PLAUSIBLE.get(name, (_PLAUSIBLE_JOINT_DEG, "deg"))
        big = np.flatnonzero(np.abs(arr[:, j]) > bound)
        if big.size:
            k = int(big[0])
            raise InputError(
                f"{src}: line {lines_arr[k]}, column {name!r}: {arr[k, j]:g} {unit} is beyond "
                f"the plausible range +-{bound:g} {unit}; check the units and the columns.")

    def get(name):
        return arr[:, col[name]].copy() if name in col else None

    t = get("time_s")
    if t is not None:
        bad = np.flatnonzero(np.diff(t) <= 0)
        if bad.size:
            k = int(bad[0]) + 1
            raise InputError(
                f"{src}: line {lines_arr[k]}, column 'time_s': {float(t[k]):g} s does not "
                f"increase (previous sample {float(t[k - 1]):g} s); times must be strictly "
                "increasing. Sort the rows by time or remove duplicated samples."
            )
    dev = get("deviation_mm")
    if dev is not None and range_mm is not None:
        bad = np.flatnonzero(np.abs(dev) > range_mm)
        if bad.size:
            k = int(bad[0])
            raise InputError(
                f"{src}: line {lines_arr[k]}, column 'deviation_mm': reading {float(dev[k]):g} "
                f"mm is outside the instrument range +-{range_mm:g} mm ({bad.size} such rows). "
                "Check that the file holds deviations (bar length minus nominal length), not bar "
                "lengths, and the set-up; or allow a wider range (--range)."
            )
    xyz = None
    if has_xy:
        names = ["x_mm", "y_mm"] + (["z_mm"] if "z_mm" in col else [])
        xyz = arr[:, [col[c] for c in names]]
    joints = arr[:, [qcols[k] for k in sorted(qcols)]] if qcols else None
    meta = None
    if meta_kw:
        try:
            meta = CircleMeta(**meta_kw, written=frozenset(meta_kw))
        except InputError as exc:
            raise InputError(f"{src}: {exc}") from None
    data = CircleData(
        angle_deg=get("angle_deg"),
        deviation_mm=dev,
        time_s=t,
        joints_deg=joints,
        xyz_mm=xyz,
        source=src,
        meta=meta,
    )
    _check_closure(data.angle_deg, src)
    return data


def max_rows_limit() -> int:
    """The row limit of a circle CSV: ``DBBCAL_MAX_ROWS`` if set, else
    :data:`DEFAULT_MAX_ROWS`."""
    text = os.environ.get(MAX_ROWS_ENV, "").strip()
    if not text:
        return DEFAULT_MAX_ROWS
    if not text.isdigit() or int(text) < 3:
        raise InputError(f"{MAX_ROWS_ENV}={text!r}: give a whole number of rows, at least 3 "
                         f"(default {DEFAULT_MAX_ROWS}).")
    return int(text)


def _read_head(p: Path, src: str) -> tuple[list[str], int]:
    """The lines up to and including the header row, and the header's 0-based index."""
    lines: list[str] = []
    try:
        with open(p, encoding="utf-8-sig", newline=None) as fh:
            for raw in fh:
                lines.append(raw.rstrip("\r\n"))
                s = raw.strip()
                if s and not s.startswith("#"):
                    return lines, len(lines) - 1
                if len(lines) > 100_000:
                    break
    except FileNotFoundError:
        raise InputError(f"{src}: no such file; check the path.") from None
    except IsADirectoryError:
        raise InputError(f"{src}: is a folder, not a circle CSV.") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{src}: cannot be read as UTF-8 text ({exc}).") from None
    raise InputError(
        f"{src}: no header row; the first non-comment line must name the columns, "
        "e.g. 'angle_deg,deviation_mm'."
    )


def _data_lines(p: Path, header_line: int):
    """(1-based line number, stripped text) of the data rows after the header."""
    with open(p, encoding="utf-8-sig", errors="replace") as fh:
        for k, raw in enumerate(fh):
            if k <= header_line:
                continue
            s = raw.strip()
            if s and not s.startswith("#"):
                yield k + 1, s


class _LineNumbers:
    """Row index -> 1-based line number, computed only when a message needs one."""

    def __init__(self, p: Path, header_line: int):
        self.p, self.header_line = p, header_line

    def __getitem__(self, row: int) -> int:
        for r, (lineno, _) in enumerate(_data_lines(self.p, self.header_line)):
            if r == row:
                return lineno
        return -1


def _locate_bad_row(p: Path, src: str, header_line: int, header: list[str]) -> None:
    """Raise the InputError for the first row numpy could not read: its line, column,
    value and a hint (decimal comma, other separators)."""
    ncol = len(header)
    for lineno, s in _data_lines(p, header_line):
        cells = [c.strip() for c in s.split(",")]
        if len(cells) != ncol:
            hint = ""
            if len(cells) > ncol:
                hint = (" If the numbers use a decimal comma (0,5), write them with a decimal "
                        "point (0.5).")
            elif ";" in s or "\t" in s:
                hint = " The separator is ',' (found ';' or tabs)."
            raise InputError(
                f"{src}: line {lineno}: {len(cells)} values for {ncol} columns; every row needs "
                f"one value per header column.{hint}"
            )
        for j, c in enumerate(cells):
            if parse_number(c) is None:
                hint = number_hint(c)
                raise InputError(
                    f"{src}: line {lineno}, column {header[j]!r}: {c!r} is not a finite "
                    f"number{hint}; fix or delete that row."
                )


def _parse_rows(p: Path, src: str, header_line: int, header: list[str],
                limit: int) -> np.ndarray:
    """The data rows as an (N, len(header)) float array, parsed by numpy's C reader
    (1 M rows in about a second); any problem is located by :func:`_locate_bad_row`."""
    ncol = len(header)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # "input contained no data": counted below
            arr = np.loadtxt(p, delimiter=",", comments="#", skiprows=header_line + 1,
                             encoding="utf-8-sig", ndmin=2, max_rows=limit + 1, dtype=float)
    except UnicodeDecodeError as exc:
        raise InputError(f"{src}: cannot be read as UTF-8 text ({exc}).") from None
    except MemoryError:
        raise InputError(f"{src}: too large to read into memory; split the record or "
                         f"decimate it (at most {limit} rows).") from None
    except ValueError as exc:
        _locate_bad_row(p, src, header_line, header)
        raise InputError(f"{src}: cannot be read as numbers ({exc}); check the rows after "
                         f"line {header_line + 1}.") from None
    if arr.shape[0] > limit:
        raise InputError(
            f"{src}: more than {limit} data rows (the limit of one circle CSV); decimate the "
            f"record or raise the limit with the environment variable {MAX_ROWS_ENV}.")
    if arr.size and (arr.shape[1] != ncol or not np.all(np.isfinite(arr))):
        _locate_bad_row(p, src, header_line, header)
        raise InputError(f"{src}: rows do not match the header's {ncol} columns.")
    if not arr.size:
        arr = np.zeros((0, ncol))
    return arr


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
