"""How a controller's joint values map to the model's: the robot file's ``[controller]`` table.

A controller counts its axes from its own zeros and in its own directions (KUKA's A2 is
-90 deg where a DH model's q2 is 0; FANUC's J3 is measured from the horizon, so the
model's elbow angle is J3 - J2). The robot file says how, in an optional table::

    [controller]
    sign = [1, 1, -1, 1, 1, 1]                   # per joint, +1 or -1 (default all +1)
    offset = [0.0, 90.0, 0.0, 0.0, 0.0, 0.0]     # per joint, the file's angle_unit (mm
                                                 # for a prismatic joint); default all 0
    coupling = [{joint = 3, from = 2, factor = -1.0}]   # optional, 1-based joints

With ``c`` the controller's joint values and ``q`` the model's (both in the file's units)::

    q[j] = sign[j] * c[j] + offset[j] + sum(factor * c[from] for couplings with joint == j)

that is ``q = M c + offset`` with ``M = diag(sign) + couplings``; the controller's values
of a model pose are the solve ``c = M^-1 (q - offset)``. ``M`` must be invertible (it is
whenever no coupling closes a loop; a loop whose factors cancel the signs is refused).
Every joint value read from or written to a controller program goes through this map;
the kinematics inside dbbcal see ``q`` only, and the ``[[joints]]`` limits stay in ``q``.
Without the table ``c = q``.

Inside dbbcal the map works in radians (mm for a prismatic joint): :attr:`offset` is
stored that way, and :meth:`to_model` / :meth:`to_controller` take and return radians.
A coupling links joints of one type (a revolute joint's value never adds to a prismatic
one's: the units would not match).
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from dbbcal.errors import InputError

__all__ = ["CONTROLLER_KEYS", "ControllerJoints", "Coupling", "controller_from_table",
           "controller_to_table"]

CONTROLLER_KEYS = frozenset({"sign", "offset", "coupling"})
COUPLING_KEYS = frozenset({"joint", "from", "factor"})
_COND_LIMIT = 1e8
"""Largest condition number of ``M`` accepted: beyond it the controller values of a model
pose would lose more than 8 of the 16 digits a double holds."""


@dataclass(frozen=True)
class Coupling:
    """``q[joint] += factor * c[source]`` (0-based joints)."""

    joint: int
    source: int
    factor: float


@dataclass(frozen=True, eq=False)
class ControllerJoints:
    """The linear map between controller joint values ``c`` and model joints ``q``.

    Parameters
    ----------
    sign:
        (n,) +1 or -1 per joint.
    offset:
        (n,) rad (mm for a prismatic joint).
    couplings:
        Extra terms ``q[joint] += factor * c[source]``.
    """

    sign: tuple[float, ...]
    offset: tuple[float, ...]
    couplings: tuple[Coupling, ...] = ()

    @property
    def n_joints(self) -> int:
        return len(self.sign)

    @property
    def matrix(self) -> np.ndarray:
        """(n, n) ``M`` of ``q = M c + offset``."""
        m = np.diag(np.asarray(self.sign, dtype=float))
        for cp in self.couplings:
            m[cp.joint, cp.source] += cp.factor
        return m

    @property
    def is_identity(self) -> bool:
        """True when controller values are the model's (``c = q``)."""
        return (all(s == 1.0 for s in self.sign) and all(o == 0.0 for o in self.offset)
                and not self.couplings)

    def to_model(self, c) -> np.ndarray:
        """Model joints ``q`` (N, n) or (n,) rad from controller values ``c`` (rad)."""
        c = np.asarray(c, dtype=float)
        return c @ self.matrix.T + np.asarray(self.offset)

    def to_controller(self, q) -> np.ndarray:
        """Controller values ``c`` (N, n) or (n,) rad of model joints ``q`` (rad)."""
        q = np.asarray(q, dtype=float)
        d = q - np.asarray(self.offset)
        return np.linalg.solve(self.matrix, d.T).T if d.ndim > 1 else np.linalg.solve(
            self.matrix, d)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, ControllerJoints):
            return NotImplemented
        return (self.sign == other.sign and self.offset == other.offset
                and sorted(self.couplings, key=lambda c: (c.joint, c.source))
                == sorted(other.couplings, key=lambda c: (c.joint, c.source)))

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        if self.is_identity:
            return "ControllerJoints(identity)"
        return (f"ControllerJoints(sign={list(self.sign)}, offset_rad="
                f"{[round(o, 9) for o in self.offset]}, couplings={len(self.couplings)})")


def identity(n_joints: int) -> ControllerJoints:
    """The map of a robot file without ``[controller]``: ``c = q``."""
    return ControllerJoints((1.0,) * n_joints, (0.0,) * n_joints)


def _per_joint(value, key: str, n: int, src: str) -> list:
    if not isinstance(value, list) or len(value) != n:
        raise InputError(f"{src}: [controller] {key} = {value!r:.80}: give a list of {n} "
                         f"numbers, one per joint (the robot has {n} joints)")
    for i, v in enumerate(value):
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise InputError(f"{src}: [controller] {key}[{i}] = {v!r}: must be a finite "
                             "number")
    return [float(v) for v in value]


def _coupling(entry, k: int, n: int, prismatic: Sequence[bool], src: str) -> Coupling:
    where = f"{src}: [controller] coupling[{k}]"
    if not isinstance(entry, dict):
        raise InputError(f"{where} = {entry!r:.60}: write an inline table "
                         "{joint = 3, from = 2, factor = -1.0}")
    unknown = sorted(set(entry) - COUPLING_KEYS)
    if unknown:
        raise InputError(f"{where}: unknown key {unknown[0]!r}; allowed: factor, from, joint")
    for key in ("joint", "from", "factor"):
        if key not in entry:
            raise InputError(f"{where}: missing {key}; write "
                             "{joint = 3, from = 2, factor = -1.0} (1-based joints)")
    idx = {}
    for key in ("joint", "from"):
        v = entry[key]
        if isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= n:
            raise InputError(f"{where}: {key} = {v!r}: give a joint number 1..{n}")
        idx[key] = v - 1
    if idx["joint"] == idx["from"]:
        raise InputError(f"{where}: joint = from = {entry['joint']}: a joint coupled to "
                         "itself is its sign; use [controller] sign instead")
    if prismatic[idx["joint"]] != prismatic[idx["from"]]:
        raise InputError(f"{where}: couples a prismatic and a revolute joint (mm and "
                         "angles do not add); couple joints of one type")
    f = entry["factor"]
    if isinstance(f, bool) or not isinstance(f, int | float) or not math.isfinite(f):
        raise InputError(f"{where}: factor = {f!r}: must be a finite number")
    return Coupling(idx["joint"], idx["from"], float(f))


def controller_from_table(table, n_joints: int, angle_unit: str, prismatic: Sequence[bool],
                          src: str = "<robot>") -> ControllerJoints:
    """Validate a ``[controller]`` table (InputError naming the file and key)."""
    if not isinstance(table, dict):
        raise InputError(f"{src}: controller must be a [controller] table, got {table!r:.60}")
    unknown = sorted(set(table) - CONTROLLER_KEYS)
    if unknown:
        close = difflib.get_close_matches(unknown[0], sorted(CONTROLLER_KEYS), n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise InputError(f"{src}: [controller]: unknown key {unknown[0]!r}{hint}; allowed: "
                         "coupling, offset, sign")
    sign = _per_joint(table.get("sign", [1] * n_joints), "sign", n_joints, src)
    for i, s in enumerate(sign):
        if s not in (1.0, -1.0):
            raise InputError(f"{src}: [controller] sign[{i}] = {s:g}: each sign is 1 or -1 "
                             "(a scale other than a sign is not a controller convention)")
    offset = _per_joint(table.get("offset", [0.0] * n_joints), "offset", n_joints, src)
    to_rad = math.radians if angle_unit == "deg" else float
    offset = [o if prismatic[i] else to_rad(o) for i, o in enumerate(offset)]
    raw = table.get("coupling", [])
    if not isinstance(raw, list):
        raise InputError(f"{src}: [controller] coupling must be a list of inline tables, "
                         "e.g. coupling = [{joint = 3, from = 2, factor = -1.0}]")
    couplings = tuple(_coupling(e, k, n_joints, prismatic, src) for k, e in enumerate(raw))
    seen = set()
    for cp in couplings:
        if (cp.joint, cp.source) in seen:
            raise InputError(f"{src}: [controller] coupling: joint {cp.joint + 1} from "
                             f"{cp.source + 1} is given twice; give one entry with the sum "
                             "of the factors")
        seen.add((cp.joint, cp.source))
    out = ControllerJoints(tuple(sign), tuple(offset), couplings)
    cond = np.linalg.cond(out.matrix)
    if not np.isfinite(cond) or cond > _COND_LIMIT:
        raise InputError(f"{src}: [controller] sign and coupling make a map that cannot be "
                         "inverted (the controller values of a model pose are not defined): "
                         "check the coupling factors")
    return out


def controller_to_table(ctrl: ControllerJoints, angle_unit: str, prismatic: Sequence[bool],
                        exact_degrees) -> dict:
    """The ``[controller]`` table of ``ctrl`` in ``angle_unit`` (``exact_degrees(rad)``
    gives a degree value that converts back to the identical radians, or None).

    Returns an empty dict for the identity map (no table is written)."""
    if ctrl.is_identity:
        return {}
    out: dict = {}
    if any(s != 1.0 for s in ctrl.sign):
        out["sign"] = [int(s) for s in ctrl.sign]
    if any(o != 0.0 for o in ctrl.offset):
        vals = []
        for i, o in enumerate(ctrl.offset):
            if prismatic[i] or angle_unit == "rad":
                vals.append(float(o))
            else:
                d = exact_degrees(float(o))
                if d is None:
                    raise ValueError(f"[controller] offset[{i}] = {o!r} rad has no exact "
                                     "degree value; write the robot file in radians")
                vals.append(d)
        out["offset"] = vals
    if ctrl.couplings:
        out["coupling"] = [{"joint": c.joint + 1, "from": c.source + 1, "factor": c.factor}
                           for c in ctrl.couplings]
    return out
