"""Laser-interferometer positioning along one axis: the paper's range/std and ISO 230-2.

CSV format
----------
A header row, then one row per reading, comma separated (``#`` lines are comments):

* ``target_mm``: commanded target position on the axis, mm;
* ``measured_mm``: position the interferometer measured, mm;
* ``direction``: approach direction, ``+`` or ``up`` (moving towards larger
  positions) or ``-`` or ``down`` (towards smaller positions), case-insensitive;
* ``run``: integer number of the run (the i-th approach of each target).

The rules all dbbcal CSVs share (comments, separator, strict numbers, row limit) are
those of :mod:`dbbcal.csv_core`. The positional deviation of a reading is
``x = measured - target`` (mm), the sign convention of ISO 230-2:2006 (actual minus target).

Figures
-------
:func:`paper_range_std` gives Table 6 of the paper: range = max(x) - min(x) and the
sample standard deviation (ddof = 1 by default) of x, both over *every* reading given
(all targets, runs and directions). :func:`iso230_2` gives the ISO 230-2:2006 figures,
per target j and direction: mean x_j (up/down), estimator of the standard uncertainty
s_j (ddof = 1), reversal B_j = mean_up - mean_down, repeatability R_up,j = 4 s_up,j,
R_down,j = 4 s_down,j, R_j = max(2 s_up,j + 2 s_down,j + |B_j|, R_up,j, R_down,j), and
for the axis: B = max |B_j|, mean reversal, R_up/R_down/R (max over targets),
E_up/E_down (range of the unidirectional means), E (range of all unidirectional means
of both directions), M (range of the bidirectional means (up + down)/2),
A_up/A_down and A = max(mean + 2s) - min(mean - 2s) over both directions.
"""

from __future__ import annotations

import os
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dbbcal.csv_core import iter_rows, read_head
from dbbcal.errors import InputError
from dbbcal.fileio import MAX_LENGTH_MM, atomic_write_text
from dbbcal.reprs import MAX_REPR, compact_repr

__all__ = [
    "Iso230_2Result",
    "PositioningData",
    "iso230_2",
    "paper_range_std",
    "read_positioning_csv",
    "write_positioning_csv",
]

_DIRECTIONS = {"+": 1, "up": 1, "-": -1, "down": -1}
_COLUMNS = ("target_mm", "measured_mm", "direction", "run")


@dataclass
class PositioningData:
    """Interferometer readings along one axis.

    Attributes
    ----------
    target_mm, measured_mm:
        (M,) target and measured positions, mm.
    direction:
        (M,) +1 for approaches in the positive direction (up), -1 for down.
    run:
        (M,) integer run numbers.
    source:
        Where the data came from, for messages.
    """

    def __repr__(self) -> str:
        t = np.asarray(self.target_mm, float)
        span = f", targets {t.min():g} to {t.max():g} mm" if t.size else ""
        runs = len(set(np.asarray(self.run).tolist()))
        return (f"PositioningData({t.size} readings{span}, {runs} run(s); source "
                f"{self.source!r})")[:MAX_REPR]

    target_mm: np.ndarray
    measured_mm: np.ndarray
    direction: np.ndarray
    run: np.ndarray
    source: str = "<memory>"

    def __post_init__(self) -> None:
        self.target_mm = np.asarray(self.target_mm, dtype=float)
        self.measured_mm = np.asarray(self.measured_mm, dtype=float)
        self.direction = np.asarray(self.direction, dtype=np.int64)
        self.run = np.asarray(self.run, dtype=np.int64)
        n = self.target_mm.shape
        if (
            len(n) != 1
            or n[0] == 0
            or any(a.shape != n for a in (self.measured_mm, self.direction, self.run))
        ):
            raise InputError(
                f"{self.source}: target_mm, measured_mm, direction and run must be 1-D arrays "
                "of one (non-zero) length."
            )
        if not (np.all(np.isfinite(self.target_mm)) and np.all(np.isfinite(self.measured_mm))):
            raise InputError(f"{self.source}: positions must be finite numbers.")
        if not np.all(np.isin(self.direction, (-1, 1))):
            raise InputError(f"{self.source}: direction must be +1 (up) or -1 (down).")

    @property
    def deviation_mm(self) -> np.ndarray:
        """(M,) positional deviations, measured minus target, mm."""
        return self.measured_mm - self.target_mm


def read_positioning_csv(path: str | os.PathLike) -> PositioningData:
    """Read and validate an interferometer CSV (format in the module docstring).

    Raises
    ------
    InputError
        Missing or misnamed columns, a cell that is not a number / direction / integer
        run (its line and column), a ragged row, or no data.
    """
    head = read_head(path, "interferometer CSV", ",".join(_COLUMNS))
    src = head.source
    col = head.columns(_COLUMNS)
    for name in _COLUMNS:
        if name not in col:
            raise head.missing(name, f" The interferometer CSV needs columns "
                               f"{', '.join(_COLUMNS)}.", known=_COLUMNS)
    tgt, mea, dirn, run = [], [], [], []
    for lineno, cells in iter_rows(head):
        tgt.append(head.number(cells[col["target_mm"]], lineno, "target_mm", "mm",
                               MAX_LENGTH_MM))
        mea.append(head.number(cells[col["measured_mm"]], lineno, "measured_mm", "mm",
                               MAX_LENGTH_MM))
        d = cells[col["direction"]].lower()
        if d not in _DIRECTIONS:
            raise InputError(
                f"{head.where(lineno, 'direction')}: {cells[col['direction']]!r} is not "
                "a direction; write '+' or 'up' (approach towards larger positions), '-' or "
                "'down' (towards smaller)."
            )
        dirn.append(_DIRECTIONS[d])
        run.append(head.whole_number(cells[col["run"]], lineno, "run", "run number"))
    if not tgt:
        raise InputError(f"{src}: no data rows after the header.")
    return PositioningData(np.array(tgt), np.array(mea), np.array(dirn), np.array(run), src)


def write_positioning_csv(
    path: str | os.PathLike, data: PositioningData, force: bool = False
) -> Path:
    """Write ``data`` in the interferometer CSV format (directions as ``+``/``-``), atomically."""
    out = [",".join(_COLUMNS)]
    for t, m, d, r in zip(data.target_mm, data.measured_mm, data.direction, data.run, strict=True):
        out.append(f"{float(t)!r},{float(m)!r},{'+' if d > 0 else '-'},{int(r)}")
    return atomic_write_text(path, "\n".join(out) + "\n", force=force)


def paper_range_std(data: PositioningData, ddof: int = 1) -> tuple[float, float]:
    """The paper's Table 6 figures: (range, std) of the deviations, mm.

    Range = max(x) - min(x) and std = standard deviation with ``ddof`` (1: sample
    standard deviation) of x = measured - target over every reading in ``data``.
    """
    x = data.deviation_mm
    if x.size <= ddof:
        raise InputError(f"{data.source}: {x.size} reading(s); std with ddof={ddof} needs more.")
    return float(x.max() - x.min()), float(np.std(x, ddof=ddof))


@dataclass(frozen=True)
class Iso230_2Result:
    """ISO 230-2:2006 figures of one axis (mm). Per-target arrays have shape (m,)."""

    __repr__ = compact_repr

    targets_mm: np.ndarray
    mean_up_mm: np.ndarray
    mean_down_mm: np.ndarray
    s_up_mm: np.ndarray
    s_down_mm: np.ndarray
    B_j_mm: np.ndarray = field(repr=False)
    mean_bi_mm: np.ndarray = field(repr=False)
    R_up_j_mm: np.ndarray = field(repr=False)
    R_down_j_mm: np.ndarray = field(repr=False)
    R_j_mm: np.ndarray = field(repr=False)
    B_mm: float = 0.0
    B_mean_mm: float = 0.0
    R_up_mm: float = 0.0
    R_down_mm: float = 0.0
    R_mm: float = 0.0
    E_up_mm: float = 0.0
    E_down_mm: float = 0.0
    E_mm: float = 0.0
    M_mm: float = 0.0
    A_up_mm: float = 0.0
    A_down_mm: float = 0.0
    A_mm: float = 0.0
    runs: int = 0

    def to_dict(self) -> dict:
        """JSON-ready dict: axis figures as floats, per-target figures as lists."""
        out = {}
        for k, v in self.__dict__.items():
            out[k] = v.tolist() if isinstance(v, np.ndarray) else v
        return out


def iso230_2(data: PositioningData) -> Iso230_2Result:
    """ISO 230-2:2006 positioning figures (definitions in the module docstring).

    Every target needs readings in both directions, at least 2 runs per direction
    (the standard asks for 5: fewer gives a :class:`UserWarning`), and one reading per
    (target, direction, run).

    Raises
    ------
    InputError
        A target without both directions, with fewer than 2 runs in a direction, or
        with a repeated (target, direction, run).
    """
    src = data.source
    x = data.deviation_mm
    # group targets equal to within 1 nm (targets are typed, so they repeat exactly)
    key = np.round(data.target_mm / 1e-6).astype(np.int64)
    tkeys, inv = np.unique(key, return_inverse=True)
    m = tkeys.size
    targets = np.array([data.target_mm[inv == j][0] for j in range(m)])
    mean = {1: np.empty(m), -1: np.empty(m)}
    s = {1: np.empty(m), -1: np.empty(m)}
    min_runs = None
    for j in range(m):
        for d, word in ((1, "up (+)"), (-1, "down (-)")):
            sel = (inv == j) & (data.direction == d)
            runs = data.run[sel]
            if np.unique(runs).size != runs.size:
                raise InputError(
                    f"{src}: target {targets[j]:g} mm, direction {word}: a run number repeats; "
                    "give one reading per target, direction and run."
                )
            if runs.size < 2:
                raise InputError(
                    f"{src}: target {targets[j]:g} mm has {runs.size} reading(s) in direction "
                    f"{word}; ISO 230-2 needs at least 2 (the standard asks for 5) in each "
                    "direction. Use paper_range_std() for a single pass."
                )
            min_runs = runs.size if min_runs is None else min(min_runs, runs.size)
            mean[d][j] = x[sel].mean()
            s[d][j] = x[sel].std(ddof=1)
    if min_runs is not None and min_runs < 5:
        warnings.warn(
            f"{src}: only {min_runs} run(s) per direction at some target; ISO 230-2 asks for 5.",
            stacklevel=2,
        )
    up, dn, su, sd = mean[1], mean[-1], s[1], s[-1]
    B = up - dn
    Ru, Rd = 4 * su, 4 * sd
    R = np.maximum.reduce([2 * su + 2 * sd + np.abs(B), Ru, Rd])
    bi = 0.5 * (up + dn)
    both_hi = np.maximum(up + 2 * su, dn + 2 * sd)
    both_lo = np.minimum(up - 2 * su, dn - 2 * sd)
    return Iso230_2Result(
        targets_mm=targets,
        mean_up_mm=up,
        mean_down_mm=dn,
        s_up_mm=su,
        s_down_mm=sd,
        B_j_mm=B,
        mean_bi_mm=bi,
        R_up_j_mm=Ru,
        R_down_j_mm=Rd,
        R_j_mm=R,
        B_mm=float(np.abs(B).max()),
        B_mean_mm=float(B.mean()),
        R_up_mm=float(Ru.max()),
        R_down_mm=float(Rd.max()),
        R_mm=float(R.max()),
        E_up_mm=float(up.max() - up.min()),
        E_down_mm=float(dn.max() - dn.min()),
        E_mm=float(max(up.max(), dn.max()) - min(up.min(), dn.min())),
        M_mm=float(bi.max() - bi.min()),
        A_up_mm=float((up + 2 * su).max() - (up - 2 * su).min()),
        A_down_mm=float((dn + 2 * sd).max() - (dn - 2 * sd).min()),
        A_mm=float(both_hi.max() - both_lo.min()),
        runs=int(min_runs or 0),
    )
