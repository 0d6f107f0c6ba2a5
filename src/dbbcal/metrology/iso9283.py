"""ISO 9283 pose and distance accuracy and repeatability (AP, RP, AD, RD).

CSV format
----------
A header row, then one row per attained pose, comma separated (``#`` lines are
comments)::

    pose, cycle, x_cmd_mm, y_cmd_mm, z_cmd_mm, x_mm, y_mm, z_mm

``pose`` names the commanded pose (e.g. ``P1``), ``cycle`` is the integer number of the
measurement cycle, ``*_cmd_mm`` the commanded position (the same on every row of a pose)
and ``x_mm, y_mm, z_mm`` the attained position measured by a laser tracker or CMM, mm.
Optional columns ``q1 .. qN`` (all of them, degrees; mm for a prismatic joint) give the
joint command the robot ran at the pose: ``dbbcal verify --calibration`` predicts the
pose accuracy after compensation from them (a file without them is evaluated only).
Commanded and attained positions must be in **one frame**: register the instrument to
the robot's base frame beforehand (e.g. from the base-frame identification). A best-fit
registration of the attained to the commanded points would absorb part of AP.

Figures (ISO 9283:1998, sections 7.2.1, 7.2.2, 7.3.1, 7.3.2; n = cycles per pose)
------------------------------------------------------------------------------
Pose accuracy, per pose: the barycentre ``(x̄, ȳ, z̄)`` of the n attained positions and
``AP = sqrt((x̄ - x_c)^2 + (ȳ - y_c)^2 + (z̄ - z_c)^2)`` with ``APx = x̄ - x_c`` etc.

Pose repeatability, per pose: ``l_j = |P_j - P̄|``, ``l̄ = mean l_j``,
``S_l = sqrt(sum (l_j - l̄)^2 / (n - 1))`` and ``RP = l̄ + 3 S_l``.

Distance accuracy between two poses 1 and 2 (the same cycles at both): the commanded
distance ``D_c = |P_c1 - P_c2|``, the attained distances ``D_j = |P_1j - P_2j|`` per
cycle, ``AD = D̄ - D_c`` (signed: positive when the robot moves too far) and distance
repeatability ``RD = 3 S_D`` with ``S_D = sqrt(sum (D_j - D̄)^2 / (n - 1))`` (the standard
writes it ``RD = ±3 S_D``). Here AD and RD are given for consecutive poses in the order of
their first row (P1-P2, P2-P3, ...).

The standard asks for 30 cycles for the repeatabilities (10 for distance); dbbcal
accepts any n >= 2 and reports n.
"""

from __future__ import annotations

import difflib
import itertools
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dbbcal.csv_core import iter_rows, read_head
from dbbcal.errors import InputError
from dbbcal.fileio import MAX_JOINT_DEG, MAX_LENGTH_MM, atomic_write_text

__all__ = ["Iso9283Data", "iso9283", "iso9283_csv_text", "read_iso9283_csv", "write_iso9283_csv"]

COLUMNS = ("pose", "cycle", "x_cmd_mm", "y_cmd_mm", "z_cmd_mm", "x_mm", "y_mm", "z_mm")
_CMD_TOL_MM = 1e-9
"""Rows of one pose must repeat its commanded position to this tolerance (text rounding)."""


@dataclass
class Iso9283Data:
    """Repeated attained poses: ``pose`` (N,) names, ``cycle`` (N,) ints, ``commanded``
    (N, 3) mm, ``attained`` (N, 3) mm, ``source`` for messages, ``joints_deg`` (N, n)
    the joint commands run (deg, mm for prismatic joints) or None."""

    pose: list[str]
    cycle: np.ndarray
    commanded: np.ndarray
    attained: np.ndarray
    source: str = "<memory>"
    joints_deg: np.ndarray | None = None

    def __repr__(self) -> str:
        return (f"Iso9283Data({len(self.pose_order())} poses, {len(self.pose)} rows"
                + (", with joints" if self.joints_deg is not None else "")
                + f", {self.source!r})")

    def pose_order(self) -> list[str]:
        """Pose names in the order of their first row."""
        return list(dict.fromkeys(self.pose))


def read_iso9283_csv(path: str | os.PathLike) -> Iso9283Data:
    """Read an ISO 9283 pose CSV (format in the module docstring).

    Raises
    ------
    InputError
        Missing or unknown columns, a cell that is not a finite number (its line and
        column), a pose whose commanded position changes between rows, a pose measured
        twice in one cycle, fewer than 2 cycles of a pose.
    """
    head = read_head(path, "ISO 9283 pose CSV", ",".join(COLUMNS))
    src, header = head.source, list(head.header)
    missing = [c for c in COLUMNS if c not in header]
    if missing:
        hints = [f"{m!r}" + (f" (found {close[0]!r}?)" if (close := difflib.get_close_matches(
            m, header, n=1, cutoff=0.6)) else "") for m in missing]
        raise InputError(f"{head.where()}: missing column(s) {', '.join(hints)}; the "
                         f"header must be {','.join(COLUMNS)}.")
    qcols = _joint_columns(header, head.where())
    extra = [h for h in header if h not in COLUMNS and h not in qcols]
    if extra:
        raise InputError(f"{head.where()}: unknown column {extra[0]!r}; the header must "
                         f"be {','.join(COLUMNS)} (and optionally q1..qN).")
    idx = head.columns(COLUMNS + tuple(qcols))
    poses, cycles, vals, rows, joints = [], [], [], [], []
    for k, cells in iter_rows(head):
        name = cells[idx["pose"]]
        if not name:
            raise InputError(f"{src}: line {k}, column 'pose': empty; name the pose (e.g. P1).")
        cycles.append(head.whole_number(cells[idx["cycle"]], k, "cycle", "cycle number"))
        poses.append(name)
        vals.append([head.number(cells[idx[c]], k, c, "mm", MAX_LENGTH_MM)
                     for c in COLUMNS[2:]])
        joints.append([head.number(cells[idx[c]], k, c, "deg", MAX_JOINT_DEG) for c in qcols])
        rows.append(k)
    if not vals:
        raise InputError(f"{src}: no data rows after the header.")
    arr = np.array(vals)
    data = Iso9283Data(poses, np.array(cycles), arr[:, :3], arr[:, 3:], src,
                       np.array(joints, float) if qcols else None)
    for p in data.pose_order():
        sel = np.flatnonzero(np.array(poses) == p)
        dev = np.abs(data.commanded[sel] - data.commanded[sel[0]]).max(axis=1)
        if np.any(dev > _CMD_TOL_MM):
            bad = sel[int(np.argmax(dev > _CMD_TOL_MM))]
            raise InputError(f"{src}: line {rows[bad]}: pose {p!r} has another commanded "
                             f"position than on line {rows[sel[0]]}; one pose, one commanded "
                             "position (name the other one differently).")
        cyc = data.cycle[sel]
        if np.unique(cyc).size != cyc.size:
            dup = int(next(c for c in cyc if np.sum(cyc == c) > 1))
            raise InputError(f"{src}: pose {p!r} appears twice in cycle {dup}; one row per "
                             "pose and cycle.")
        if sel.size < 2:
            raise InputError(f"{src}: pose {p!r} has {sel.size} cycle; repeatability needs "
                             "at least 2 (ISO 9283 asks for 30).")
    return data


def iso9283_csv_text(data: Iso9283Data) -> str:
    """``data`` as the text of an ISO 9283 pose CSV (the module docstring's format, with
    the q1..qN columns when ``data`` has joints; every number to full precision)."""
    nq = 0 if data.joints_deg is None else data.joints_deg.shape[1]
    rows = [",".join([*COLUMNS, *(f"q{j + 1}" for j in range(nq))])]
    for i, (p, c, a, b) in enumerate(zip(data.pose, data.cycle, data.commanded,
                                         data.attained, strict=True)):
        q = () if data.joints_deg is None else data.joints_deg[i]
        rows.append(",".join([p, str(int(c)), *(repr(float(v)) for v in (*a, *b, *q))]))
    return "\n".join(rows) + "\n"


def write_iso9283_csv(path: str | os.PathLike, data: Iso9283Data, *,
                      force: bool = False) -> Path:
    """Write ``data`` as an ISO 9283 pose CSV (:func:`iso9283_csv_text`) to ``path``,
    atomically; an existing file only with ``force``. Returns the path written."""
    return atomic_write_text(path, iso9283_csv_text(data), force=force)


def _joint_columns(header: list[str], where: str) -> list[str]:
    """The ``q1..qN`` columns of ``header`` in joint order ([] without any); InputError
    when they do not run from q1 without a gap."""
    qs = sorted((int(h[1:]), h) for h in header if h[:1] == "q" and h[1:].isdigit())
    if [n for n, _ in qs] != list(range(1, len(qs) + 1)):
        raise InputError(f"{where}: joint columns {', '.join(h for _, h in qs)}: give "
                         "q1..qN without a gap (one column per joint, degrees).")
    return [h for _, h in qs]


def _std(x: np.ndarray) -> float:
    return float(np.std(x, ddof=1))


def iso9283(data: Iso9283Data) -> dict:
    """AP, RP per pose and AD, RD per consecutive pair of poses (mm; see the module
    docstring for the definitions).

    Returns
    -------
    dict
        ``{"poses": [{"pose", "cycles", "AP_mm", "APx_mm", "APy_mm", "APz_mm", "RP_mm",
        "l_mean_mm", "S_l_mm"}], "distances": [{"from", "to", "cycles", "D_commanded_mm",
        "D_mean_mm", "AD_mm", "RD_mm", "S_D_mm"}]}``.

    Raises
    ------
    InputError
        Two consecutive poses not measured in the same cycles (no distance per cycle).
    """
    names = np.array(data.pose)
    poses, by_pose = [], {}
    for p in data.pose_order():
        sel = np.flatnonzero(names == p)
        att = data.attained[sel]
        cmd = data.commanded[sel[0]]
        bary = att.mean(axis=0)
        ap = bary - cmd
        l_j = np.linalg.norm(att - bary, axis=1)
        s_l = _std(l_j)
        poses.append({"pose": p, "cycles": int(sel.size), "AP_mm": float(np.linalg.norm(ap)),
                      "APx_mm": float(ap[0]), "APy_mm": float(ap[1]), "APz_mm": float(ap[2]),
                      "RP_mm": float(l_j.mean() + 3.0 * s_l), "l_mean_mm": float(l_j.mean()),
                      "S_l_mm": s_l})
        by_pose[p] = (dict(zip(data.cycle[sel].tolist(), att, strict=True)), cmd)
    distances = []
    order = data.pose_order()
    for a, b in itertools.pairwise(order):
        (ca, pa), (cb, pb) = by_pose[a], by_pose[b]
        if set(ca) != set(cb):
            only = sorted(set(ca) ^ set(cb))
            raise InputError(f"{data.source}: poses {a!r} and {b!r} are not measured in the "
                             f"same cycles (e.g. cycle {only[0]}); a distance needs both poses "
                             "of one cycle.")
        cyc = sorted(ca)
        d_j = np.array([np.linalg.norm(ca[c] - cb[c]) for c in cyc])
        d_c = float(np.linalg.norm(pa - pb))
        s_d = _std(d_j)
        distances.append({"from": a, "to": b, "cycles": len(cyc), "D_commanded_mm": d_c,
                          "D_mean_mm": float(d_j.mean()), "AD_mm": float(d_j.mean() - d_c),
                          "RD_mm": 3.0 * s_d, "S_D_mm": s_d})
    return {"poses": poses, "distances": distances}
