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
writes the same format atomically, refusing to overwrite without ``force``. The rules
all dbbcal CSVs share (comments, separator, strict numbers, row limit) are those of
:mod:`dbbcal.csv_core`.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dbbcal.arguments import MAX_JOINTS, int_argument
from dbbcal.csv_core import iter_rows, read_head
from dbbcal.errors import InputError
from dbbcal.fileio import MAX_JOINT_DEG, atomic_write_text
from dbbcal.reprs import compact_repr

__all__ = ["JointProgram", "read_program_csv", "write_program_csv"]


@dataclass
class JointProgram:
    """A joint program: (N, n) commands in rad, optional names and times (s).

    ``lines`` (optional) are the file line numbers of the rows (as read), for messages.
    """

    __repr__ = compact_repr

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
    if n_joints is not None:
        int_argument(n_joints, "read_program_csv: n_joints", lo=1, hi=MAX_JOINTS)
    head = read_head(path, "joint program", "q1,q2,q3,q4,q5,q6")
    src = head.source
    qcols = head.joint_columns()
    for j, h in enumerate(head.header):
        # angle_deg: the bar angle of a designed circle's program (dbbcal design), not used
        if j not in qcols and h not in ("name", "time_s", "angle_deg"):
            raise head.unknown(j, "q1..qN (degrees), name, time_s, angle_deg",
                               ["name", "time_s", "q1"])
    if not qcols:
        raise InputError(f"{head.where()}: no joint columns; the header must name "
                         "q1..qN (joint commands in degrees).")
    n = len(qcols)
    if n_joints is not None and n != n_joints:
        raise InputError(f"{head.where()}: {n} joint columns for a {n_joints}-joint "
                         f"robot; give q1..q{n_joints}.")
    col = head.columns(("name", "time_s"))
    name_col, time_col = col.get("name"), col.get("time_s")
    q, names, times, lines = [], [], [], []
    for lineno, cells in iter_rows(head):
        q.append([head.number(cells[j], lineno, head.header[j], "deg", MAX_JOINT_DEG)
                  for j in qcols])
        lines.append(lineno)
        if name_col is not None:
            names.append(cells[name_col])
        if time_col is not None:
            times.append(head.number(cells[time_col], lineno, "time_s", "s"))
    if not q:
        raise InputError(f"{src}: no data rows after the header.")
    return JointProgram(q_rad=np.radians(np.array(q)), names=names if name_col is not None
                        else None, time_s=np.array(times) if time_col is not None else None,
                        source=src, lines=lines)


def write_program_csv(path: str | os.PathLike, program: JointProgram,
                      force: bool = False) -> Path:
    """Write ``program`` as a joint program CSV (degrees, shortest round-trip floats),
    atomically; an existing file is refused unless ``force``."""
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
