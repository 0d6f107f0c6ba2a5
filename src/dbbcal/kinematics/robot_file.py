"""Robot files (TOML): strict reading with messages that name file, joint and fix; exact
writing (:mod:`dbbcal.kinematics.robot_writer`, whose names this module hands on).

Format (docs/formats.md)::

    name = "EPSON C4-A901"
    angle_unit = "deg"          # or "rad"; lengths are mm
    source = "where the numbers come from"
    [[joints]]                  # base to tool
    convention = "dh"           # "dh" | "mdh"; a "beta" key (instead of "d") makes it Hayati
    type = "revolute"           # optional: "revolute" (default) | "prismatic"
    theta = 90.0
    d = 320.0
    a = 100.0
    alpha = 90.0
    limits = [-170.0, 170.0]    # optional (angle unit, or mm for a prismatic joint)
    velocity = 450.0            # optional largest speed (angle unit per s, or mm/s)
    [tool]                      # optional; [base] likewise
    xyz = [0.0, 0.0, 0.0]
    rpy = [0.0, 0.0, 0.0]       # roll, pitch, yaw: Trans(xyz) Rz(yaw) Ry(pitch) Rx(roll)
    [tool_points]               # optional: named points in the tool frame, mm
    SMR1 = [0.0, 0.0, 100.0]
    [calibration]               # optional: RobotModel.metadata (provenance, validity domain)
    method = "dbb"              # any keys; values str/int/float/bool, arrays, tables
    [controller]                # optional: controller joint values -> model joints
    sign = [1, 1, -1, 1, 1, 1]  # (see dbbcal.kinematics.controller_joints)
    offset = [0.0, 90.0, 0.0, 0.0, 0.0, 0.0]
    coupling = [{joint = 3, from = 2, factor = -1.0}]
    [families.compliance]       # optional: parameter families beyond geometry (docs/formats.md),
                                # read by dbbcal.compensation.calibrated_robot, not by the geometry

The ``[calibration]`` table is validated by ``dbbcal.kinematics.metadata.freeze_metadata``
(no dates, no NaN/inf) and round-trips exactly. The ``[controller]`` table
(docs/formats.md) means ``q[j] = sign[j] c[j] + offset[j] + sum(factor c[from])``; it is
checked here (lengths, values, an invertible map) and kept as ``RobotModel.controller``;
limits and velocities stay in the model's q.
"""

from __future__ import annotations

import difflib
import math
import os
from pathlib import Path

import numpy as np

from dbbcal.arguments import path_argument
from dbbcal.errors import InputError, MissingInputError
from dbbcal.fileio import MAX_LENGTH_MM, read_toml
from dbbcal.kinematics.controller_joints import controller_from_table
from dbbcal.kinematics.metadata import freeze_metadata
from dbbcal.kinematics.model import Joint, RobotModel
from dbbcal.kinematics.robot_writer import robot_to_dict, write_robot

__all__ = ["read_robot", "robot_from_dict", "robot_to_dict", "write_robot"]

TOP_KEYS = {"name", "angle_unit", "source", "description", "joints", "base", "tool",
            "calibration", "controller", "tool_points", "families"}
"""``families``: the parameter families of a calibrated model (issue 22), read by
:func:`dbbcal.compensation.calibrated_robot.read_calibrated`; the geometry ignores them."""
JOINT_KEYS = {"convention", "type", "theta", "d", "a", "alpha", "beta", "limits", "velocity",
              "name"}
FRAME_KEYS = {"xyz", "rpy"}


def _suggest(key: str, allowed: set[str]) -> str:
    close = difflib.get_close_matches(key, sorted(allowed), n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""


def _refuse_unknown(table: dict, allowed: set[str], prefix: str) -> None:
    """InputError ``prefix 'key' (did you mean ...?); allowed: ...`` for a key not allowed."""
    unknown = set(table) - allowed
    if unknown:
        k = sorted(unknown)[0]
        raise InputError(f"{prefix} {k!r}{_suggest(k, allowed)}; "
                         f"allowed: {', '.join(sorted(allowed))}")


def _number(value, where: str, src: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise InputError(f"{src}: {where} must be a number, got {value!r}; write e.g. 0.0")
    if not math.isfinite(value):
        raise InputError(f"{src}: {where} is {value!r}; it must be a finite number")
    if abs(value) > MAX_LENGTH_MM:  # the same bound serves mm and degrees
        raise InputError(f"{src}: {where} is {value!r}, beyond the plausible range "
                         f"+-{MAX_LENGTH_MM:g} (mm, or degrees/radians for angles); check the "
                         "units")
    return float(value)


def _vector(value, n: int, where: str, src: str) -> list[float]:
    if not isinstance(value, list) or len(value) != n:
        raise InputError(f"{src}: {where} must be a list of {n} numbers, got {value!r}")
    return [_number(v, f"{where}[{i}]", src) for i, v in enumerate(value)]


def robot_from_dict(doc: dict, src: str = "<robot>") -> RobotModel:
    """Build a model from a parsed robot file, validating every key (InputError on fault)."""
    _refuse_unknown(doc, TOP_KEYS, f"{src}: unknown top-level key")
    if "angle_unit" not in doc:
        raise InputError(f'{src}: missing angle_unit; add angle_unit = "deg" (or "rad") at the '
                         "top of the file (lengths are always mm)")
    unit = doc["angle_unit"]
    if unit not in ("deg", "rad"):
        raise InputError(f'{src}: angle_unit = {unit!r}; it must be "deg" or "rad"')
    to_rad = math.radians if unit == "deg" else float
    joints_doc = doc.get("joints")
    if not isinstance(joints_doc, list) or not joints_doc:
        raise InputError(f"{src}: no [[joints]] tables; add one [[joints]] table per joint, "
                         "base to tool")
    joints = []
    for i, jd in enumerate(joints_doc, start=1):
        where = f"joint {i}"
        if not isinstance(jd, dict):
            raise InputError(f"{src}: {where} must be a [[joints]] table")
        _refuse_unknown(jd, JOINT_KEYS, f"{src}: {where}: unknown key")
        conv = jd.get("convention")
        if conv not in ("dh", "mdh"):
            raise InputError(f'{src}: {where}: convention = {conv!r}; write convention = "dh" '
                             'or "mdh" (add a beta key instead of d for a Hayati joint)')
        jtype = jd.get("type", "revolute")
        if jtype not in ("revolute", "prismatic"):
            raise InputError(f'{src}: {where}: type = {jtype!r}; use "revolute" or "prismatic"')
        has_d, has_beta = "d" in jd, "beta" in jd
        if has_d and has_beta:
            raise InputError(f"{src}: {where} has both d and beta; a Hayati joint uses beta "
                             "instead of d: remove one of them")
        if has_beta and conv != "dh":
            raise InputError(f"{src}: {where}: beta (Hayati) is only defined with "
                             'convention = "dh"; remove beta or change the convention')
        required = ["theta", "a", "alpha"] + (["beta"] if has_beta else ["d"])
        for key in required:
            if key not in jd:
                raise InputError(f"{src}: {where}: missing {key}; add {key} = 0.0 "
                                 f"(every {'Hayati' if has_beta else conv} joint needs "
                                 f"{', '.join(required)})")
        vals = {k: _number(jd[k], f"{where}.{k}", src) for k in required}
        limits = None
        if "limits" in jd:
            lo, hi = _vector(jd["limits"], 2, f"{where}.limits", src)
            if not lo < hi:
                raise InputError(f"{src}: {where}: limits = [{lo}, {hi}] are the wrong way "
                                 "round; write [lower, upper] with lower < upper")
            conv_lim = float if jtype == "prismatic" else to_rad
            limits = (conv_lim(lo), conv_lim(hi))
        if jtype == "prismatic" and has_beta:
            raise InputError(f"{src}: {where}: a prismatic joint needs d, not beta")
        velocity = None
        if "velocity" in jd:
            v = _number(jd["velocity"], f"{where}.velocity", src)
            if not v > 0:
                raise InputError(f"{src}: {where}: velocity = {v!r}; give the joint's largest "
                                 "speed, a positive number (angle unit per second, mm/s for a "
                                 "prismatic joint)")
            velocity = v if jtype == "prismatic" else to_rad(v)
        joints.append(Joint(
            convention="hayati" if has_beta else conv,
            theta=to_rad(vals["theta"]), a=vals["a"], alpha=to_rad(vals["alpha"]),
            d=None if has_beta else vals["d"], beta=to_rad(vals["beta"]) if has_beta else None,
            joint_type=jtype, limits=limits, velocity=velocity))
    frames = {}
    for label in ("base", "tool"):
        fd = doc.get(label, {})
        if not isinstance(fd, dict):
            raise InputError(f"{src}: [{label}] must be a table with xyz and rpy")
        _refuse_unknown(fd, FRAME_KEYS, f"{src}: [{label}]: unknown key")
        xyz = _vector(fd.get("xyz", [0.0, 0.0, 0.0]), 3, f"{label}.xyz", src)
        rpy = [to_rad(v) for v in _vector(fd.get("rpy", [0.0, 0.0, 0.0]), 3, f"{label}.rpy", src)]
        frames[label] = np.array(xyz + rpy)
    for key in ("name", "source", "description"):
        if key in doc and not isinstance(doc[key], str):
            raise InputError(f"{src}: {key} must be a string")
    cal = doc.get("calibration")
    if cal is not None and not isinstance(cal, dict):
        raise InputError(f"{src}: calibration must be a [calibration] table, got {cal!r:.60}")
    try:
        metadata = freeze_metadata(cal, "calibration")
    except ValueError as exc:
        raise InputError(f"{src}: [calibration]: {exc}") from None
    points = doc.get("tool_points", {})
    if not isinstance(points, dict):
        raise InputError(f"{src}: tool_points must be a [tool_points] table of named points "
                         "(mm, tool frame), e.g. SMR1 = [0.0, 0.0, 100.0]")
    points = {str(k): _vector(v, 3, f"tool_points.{k}", src) for k, v in points.items()}
    controller = None
    if "controller" in doc:
        controller = controller_from_table(doc["controller"], len(joints), unit,
                                           [j.joint_type == "prismatic" for j in joints], src)
    return RobotModel(tuple(joints), base=frames["base"], tool=frames["tool"],
                      name=doc.get("name", Path(src).stem), source=doc.get("source", ""),
                      angle_unit=unit, metadata=metadata, controller=controller,
                      tool_points=points)


def read_robot(path: str | os.PathLike) -> RobotModel:
    """Read and validate a robot TOML file (InputError names file, joint and fix)."""
    p = path_argument(path, "read_robot: path")
    if not p.exists():
        raise MissingInputError(f"{p}: no such robot file; give a preset name (see `dbbcal "
                                "robot list`) or the path of a robot TOML file")
    return robot_from_dict(read_toml(p, "robot file"), str(p))
