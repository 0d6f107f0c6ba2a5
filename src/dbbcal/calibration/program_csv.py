"""Joint programs as CSV files (the input and output of ``dbbcal compensate``).

Joint programs (CSV)
--------------------
A header row, then one row per point, comma separated (``#`` lines are comments):

* ``q1 .. qN`` (required): joint commands, degrees (as controllers list them);
* ``name`` (optional): a label of the point (text without commas);
* ``time_s`` (optional): the time of the point, s;
* ``angle_deg`` (optional, ignored): the bar angle of a ``dbbcal design`` circle program.

:func:`read_program_csv` validates it (missing or misnamed columns with the closest valid
name, non-numbers with their line and column, ragged rows), :func:`write_program_csv`
writes the same format atomically, refusing to overwrite without ``force``.
"""

from __future__ import annotations

import difflib
import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dbbcal.errors import InputError

__all__ = ["JointProgram", "read_program_csv", "write_program_csv"]

_Q_RE = re.compile(r"^q([1-9][0-9]*)$")


@dataclass
class JointProgram:
    """A joint program: (N, n) commands in rad, optional names and times (s).

    ``lines`` (optional) are the file line numbers of the rows (as read), for messages.
    """

    q_rad: np.ndarray
    names: list[str] | None = None
    time_s: np.ndarray | None = None
    source: str = "<memory>"
    lines: list[int] | None = None

    def __post_init__(self) -> None:
        self.q_rad = np.asarray(self.q_rad, dtype=float)
        if self.q_rad.ndim != 2 or self.q_rad.shape[0] == 0:
            raise InputError(f"{self.source}: a program needs (N, n) joint values, N >= 1.")
        n = self.q_rad.shape[0]
        if self.names is not None and len(self.names) != n:
            raise InputError(f"{self.source}: {len(self.names)} names for {n} points.")
        if self.lines is not None and len(self.lines) != n:
            raise InputError(f"{self.source}: {len(self.lines)} line numbers for {n} points.")
        if self.time_s is not None:
            self.time_s = np.asarray(self.time_s, dtype=float)
            if self.time_s.shape != (n,):
                raise InputError(f"{self.source}: time_s must have one value per point.")

    def labels(self) -> list[str]:
        """Per row: ``line L (name)`` / ``line L`` when read from a file, else the name or
        ``row i`` (1-based)."""
        n = self.q_rad.shape[0]
        out = []
        for i in range(n):
            where = f"line {self.lines[i]}" if self.lines is not None else None
            name = self.names[i] if self.names is not None else None
            if where and name:
                out.append(f"{where} ({name})")
            else:
                out.append(where or name or f"row {i + 1}")
        return out

    def with_joints(self, q_rad: np.ndarray) -> JointProgram:
        """The same program (names, times, line numbers) with other joint values."""
        return JointProgram(q_rad=q_rad, names=self.names, time_s=self.time_s,
                            source=self.source, lines=self.lines)


def read_program_csv(path: str | os.PathLike, n_joints: int | None = None) -> JointProgram:
    """Read a joint program CSV (format in the module docstring).

    ``n_joints`` (optional) is the robot's joint count, checked against ``q1..qN``.
    """
    from dbbcal.fileio import MAX_JOINT_DEG, number_hint, parse_number, read_data_lines

    src, body = read_data_lines(path)
    if not body:
        raise InputError(f"{src}: empty; expected a header row 'q1,q2,...,qN' (degrees).")
    hline, htext = body[0]
    header = [h.strip() for h in htext.split(",")]
    qcols: dict[int, int] = {}
    name_col = time_col = None
    for j, h in enumerate(header):
        m = _Q_RE.match(h)
        if m:
            k = int(m.group(1))
            if k in qcols:
                raise InputError(f"{src}: line {hline}: column {h!r} appears twice.")
            qcols[k] = j
        elif h == "name":
            name_col = j
        elif h == "time_s":
            time_col = j
        elif h == "angle_deg":
            pass    # the bar angle of a designed circle's program (dbbcal design): not used
        else:
            close = difflib.get_close_matches(h.lower(), ["name", "time_s", "q1"], n=1,
                                              cutoff=0.5)
            hint = f" Did you mean {close[0]!r}?" if close else ""
            raise InputError(f"{src}: line {hline}, column {j + 1}: unknown column {h!r}.{hint}"
                             " Valid columns: q1..qN (degrees), name, time_s, angle_deg.")
    if not qcols:
        raise InputError(f"{src}: line {hline}: no joint columns; the header must name "
                         "q1..qN (joint commands in degrees).")
    n = len(qcols)
    if sorted(qcols) != list(range(1, n + 1)):
        gap = next(k for k in range(1, n + 2) if k not in qcols)
        raise InputError(f"{src}: line {hline}: joint columns must be q1..qN without gaps; "
                         f"'q{gap}' is missing.")
    if n_joints is not None and n != n_joints:
        raise InputError(f"{src}: line {hline}: {n} joint columns for a {n_joints}-joint "
                         f"robot; give q1..q{n_joints}.")
    q, names, times, lines = [], [], [], []
    for lineno, s in body[1:]:
        cells = [c.strip() for c in s.split(",")]
        if len(cells) != len(header):
            raise InputError(f"{src}: line {lineno}: {len(cells)} values for {len(header)} "
                             "columns; every row needs one value per header column."
                             + (" If the numbers use a decimal comma (0,5), write them with a "
                                "decimal point (0.5)." if len(cells) > len(header) else ""))
        row = []
        for k in range(1, n + 1):
            c = cells[qcols[k]]
            v = parse_number(c)
            if v is None:
                raise InputError(f"{src}: line {lineno}, column 'q{k}': {c!r} is not a finite "
                                 f"number (degrees){number_hint(c)}.")
            if abs(v) > MAX_JOINT_DEG:
                raise InputError(f"{src}: line {lineno}, column 'q{k}': {c} deg is beyond the "
                                 f"plausible range +-{MAX_JOINT_DEG:g} deg; joint commands are "
                                 "in degrees.")
            row.append(v)
        q.append(row)
        lines.append(lineno)
        if name_col is not None:
            names.append(cells[name_col])
        if time_col is not None:
            c = cells[time_col]
            t = parse_number(c)
            if t is None:
                raise InputError(f"{src}: line {lineno}, column 'time_s': {c!r} is not a finite "
                                 f"number (seconds){number_hint(c)}.")
            times.append(t)
    if not q:
        raise InputError(f"{src}: no data rows after the header.")
    return JointProgram(q_rad=np.radians(np.array(q)), names=names if name_col is not None
                        else None, time_s=np.array(times) if time_col is not None else None,
                        source=src, lines=lines)


def write_program_csv(path: str | os.PathLike, program: JointProgram,
                      force: bool = False) -> Path:
    """Write ``program`` as a joint program CSV (degrees, shortest round-trip floats),
    atomically; an existing file is refused unless ``force``."""
    from dbbcal.fileio import atomic_write_text

    n = program.q_rad.shape[1]
    cols = []
    if program.names is not None:
        cols.append("name")
        for nm in program.names:
            if "," in nm or "\n" in nm:
                raise InputError(f"{path}: point name {nm!r} contains a comma or newline.")
    if program.time_s is not None:
        cols.append("time_s")
    cols += [f"q{k}" for k in range(1, n + 1)]
    out = [",".join(cols)]
    qd = np.degrees(program.q_rad)
    for i in range(qd.shape[0]):
        row = []
        if program.names is not None:
            row.append(program.names[i])
        if program.time_s is not None:
            row.append(repr(float(program.time_s[i])))
        row += [repr(float(v)) for v in qd[i]]
        out.append(",".join(row))
    return atomic_write_text(path, "\n".join(out) + "\n", force=force)
