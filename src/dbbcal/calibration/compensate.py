"""Compensation: joint commands that make the calibrated robot do what was asked.

A controller only takes joint commands, so an identified model is used by inverting it
(the paper's Newton-Raphson step): for each target the joints ``q`` are found such that
the *calibrated* model reaches the pose (or position) the target asks for, starting from
the nominal command. Two ways to give the targets:

* :func:`compensate_poses`: Cartesian poses (N, 4, 4) or positions (N, 3), mm;
* :func:`compensate_program`: the nominal joint commands of a program; the targets are
  what the *nominal* model promised at those commands (``nominal.fk(q)``).

The solver is ``dbbcal.kinematics.ik.solve_ik_detailed`` seeded at the nominal commands:
damped Newton whose damping vanishes near the solution, so the last iterations are plain
Newton-Raphson steps ``dq = J^+ e`` with the joint Jacobian J, converging quadratically to
``tol_mm`` / ``tol_rad``. Every point that cannot be corrected is named with its reason
(out of reach, joint limit, singular, did not converge).

Joint programs (CSV)
--------------------
A header row, then one row per point, comma separated (``#`` lines are comments):

* ``q1 .. qN`` (required): joint commands, degrees (as controllers list them);
* ``name`` (optional): a label of the point (text without commas);
* ``time_s`` (optional): the time of the point, s.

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

__all__ = [
    "CompensationResult",
    "JointProgram",
    "compensate_poses",
    "compensate_program",
    "read_program_csv",
    "write_program_csv",
]

_Q_RE = re.compile(r"^q([1-9][0-9]*)$")


@dataclass
class CompensationResult:
    """Corrected joint commands for N targets.

    Attributes
    ----------
    q:
        (N, n) corrected joint commands, rad.
    q_nominal:
        (N, n) the commands before correction (the seeds), rad.
    pos_err_mm:
        (N,) remaining distance between the calibrated model's tool point at ``q`` and
        the target, mm.
    rot_err_rad:
        (N,) remaining orientation error, rad (0 for position-only targets).
    ok:
        (N,) True where the point was corrected to the tolerances.
    reasons:
        (N,) "" where ok, else why not ("out of reach", "joint limit", "singular", ...).
    names:
        (N,) point labels (given, or "#i").
    """

    q: np.ndarray
    q_nominal: np.ndarray
    pos_err_mm: np.ndarray
    rot_err_rad: np.ndarray
    ok: np.ndarray
    reasons: list[str]
    names: list[str]

    @property
    def corrections(self) -> np.ndarray:
        """(N, n) per-joint corrections ``q - q_nominal``, rad."""
        return self.q - self.q_nominal

    @property
    def failures(self) -> list[tuple[int, str, str]]:
        """``(index, name, reason)`` of every point that could not be corrected."""
        return [(int(i), self.names[i], self.reasons[i]) for i in np.flatnonzero(~self.ok)]

    def summary(self) -> str:
        """One paragraph for a terminal."""
        n = self.ok.size
        bad = self.failures
        corr = np.degrees(np.abs(self.corrections)).max() if n else 0.0
        text = (f"{n - len(bad)} of {n} point(s) corrected; largest joint correction "
                f"{corr:.6g} deg; largest remaining position error "
                f"{float(self.pos_err_mm[self.ok].max()) if np.any(self.ok) else 0.0:.3g} mm")
        if bad:
            shown = ", ".join(f"{nm} ({why})" for _, nm, why in bad[:10])
            text += f"; not corrected: {shown}" + (" ..." if len(bad) > 10 else "")
        return text


def compensate_poses(calibrated, targets, q_seed, *, position_only: bool = False,
                     tol_mm: float = 1e-9, tol_rad: float = 1e-9, max_iter: int = 100,
                     respect_limits: bool = True, names=None) -> CompensationResult:
    """Joint commands with which the calibrated model reaches ``targets``.

    Parameters
    ----------
    calibrated:
        The identified :class:`~dbbcal.RobotModel`.
    targets:
        (N, 4, 4) poses, or (N, 3) positions with ``position_only``, mm.
    q_seed:
        (N, n) or (n,) starting joints (the nominal commands), rad.
    position_only:
        Match the tool-point position only (the orientation is left free; among the
        solutions the one nearest the seed is taken).
    tol_mm, tol_rad, max_iter, respect_limits:
        Passed to the inverse kinematics.
    names:
        Optional (N,) labels used in the failure list.
    """
    from dbbcal.kinematics.ik import solve_ik_detailed
    from dbbcal.kinematics.transforms import rotation_log

    tgt = np.asarray(targets, dtype=float)
    if position_only:
        tgt = tgt.reshape(-1, 3) if tgt.shape[-1] == 3 and tgt.ndim <= 2 else tgt
        if tgt.ndim == 3:
            tgt = tgt[:, :3, 3]
    elif tgt.ndim == 2:
        tgt = tgt[None]
    n_pts = tgt.shape[0]
    seed = np.asarray(q_seed, dtype=float)
    seed = np.broadcast_to(seed, (n_pts, calibrated.n_joints)).copy()
    res = solve_ik_detailed(calibrated, tgt, seed, position_only=position_only, tol_mm=tol_mm,
                            tol_rad=tol_rad, max_iter=max_iter, respect_limits=respect_limits)
    fk = calibrated.fk(res.q)
    if position_only:
        pos_err = np.linalg.norm(fk[:, :3, 3] - tgt, axis=1)
        rot_err = np.zeros(n_pts)
    else:
        pos_err = np.linalg.norm(fk[:, :3, 3] - tgt[:, :3, 3], axis=1)
        rot_err = np.linalg.norm(
            rotation_log(tgt[:, :3, :3] @ np.swapaxes(fk[:, :3, :3], 1, 2)), axis=1)
    ok = np.asarray(res.converged, bool).copy()
    reasons = [r if not k else "" for r, k in zip(res.reasons, ok, strict=True)]
    lim = calibrated.limits
    if respect_limits:
        out = np.any((res.q < lim[:, 0] - 1e-12) | (res.q > lim[:, 1] + 1e-12), axis=1)
        for i in np.flatnonzero(out & ok):
            ok[i] = False
            reasons[i] = "joint limit"
    labels = [str(n) for n in names] if names is not None else [f"#{i}" for i in range(n_pts)]
    if len(labels) != n_pts:
        raise InputError(f"{len(labels)} names for {n_pts} targets.")
    return CompensationResult(q=res.q, q_nominal=seed, pos_err_mm=pos_err, rot_err_rad=rot_err,
                              ok=ok, reasons=reasons, names=labels)


def compensate_program(nominal, calibrated, q_nominal, *, position_only: bool = False,
                       names=None, **options) -> CompensationResult:
    """Correct a joint program: reach with ``calibrated`` what ``nominal`` promised.

    ``q_nominal`` (N, n) rad are the program's commands; the targets are
    ``nominal.fk(q_nominal)`` (full poses, or positions with ``position_only``). Options
    as in :func:`compensate_poses`.
    """
    q = np.asarray(q_nominal, dtype=float)
    if q.ndim == 1:
        q = q[None]
    if q.shape[1] != nominal.n_joints or calibrated.n_joints != nominal.n_joints:
        raise InputError(f"the program has {q.shape[1]} joints; the models have "
                         f"{nominal.n_joints} and {calibrated.n_joints}.")
    targets = nominal.fk(q)
    if position_only:
        targets = targets[:, :3, 3]
    return compensate_poses(calibrated, targets, q, position_only=position_only, names=names,
                            **options)


@dataclass
class JointProgram:
    """A joint program: (N, n) commands in rad, optional names and times (s)."""

    q_rad: np.ndarray
    names: list[str] | None = None
    time_s: np.ndarray | None = None
    source: str = "<memory>"

    def __post_init__(self) -> None:
        self.q_rad = np.asarray(self.q_rad, dtype=float)
        if self.q_rad.ndim != 2 or self.q_rad.shape[0] == 0:
            raise InputError(f"{self.source}: a program needs (N, n) joint values, N >= 1.")
        n = self.q_rad.shape[0]
        if self.names is not None and len(self.names) != n:
            raise InputError(f"{self.source}: {len(self.names)} names for {n} points.")
        if self.time_s is not None:
            self.time_s = np.asarray(self.time_s, dtype=float)
            if self.time_s.shape != (n,):
                raise InputError(f"{self.source}: time_s must have one value per point.")

    def with_joints(self, q_rad: np.ndarray) -> JointProgram:
        """The same program (names, times) with other joint values."""
        return JointProgram(q_rad=q_rad, names=self.names, time_s=self.time_s,
                            source=self.source)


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
        else:
            close = difflib.get_close_matches(h.lower(), ["name", "time_s", "q1"], n=1,
                                              cutoff=0.5)
            hint = f" Did you mean {close[0]!r}?" if close else ""
            raise InputError(f"{src}: line {hline}, column {j + 1}: unknown column {h!r}.{hint}"
                             " Valid columns: q1..qN (degrees), name, time_s.")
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
    q, names, times = [], [], []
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
                        source=src)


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
