"""Writing robot files (TOML, docs/formats.md): exact, atomic, in the model's angle unit
where that round-trips.

Kept apart from the reader (:mod:`dbbcal.kinematics.robot_file`, which builds
:class:`~dbbcal.kinematics.model.RobotModel` objects) so that ``RobotModel.to_toml`` can
call the writer without the model and the reader importing each other. The writer reads a
model through its attributes only and does not import the model's module (not even for
type hints: the model imports this writer), hence the plain ``model`` parameters.
"""

from __future__ import annotations

import math
import os

import numpy as np
import tomli_w

from dbbcal.fileio import atomic_write_text
from dbbcal.kinematics.controller_joints import controller_to_table
from dbbcal.kinematics.metadata import thaw_metadata

__all__ = ["robot_to_dict", "write_robot"]


def _exact_degrees(rad: float) -> float | None:
    """A float ``deg`` with ``math.radians(deg) == rad`` exactly, or None if none is near."""
    guess = math.degrees(rad)
    short = float(f"{guess:.12g}")           # 250.0 rather than 250.00000000000003
    if math.radians(short) == rad:
        return short
    cand = guess
    for _ in range(8):
        if math.radians(cand) == rad:
            return cand
        cand = math.nextafter(cand, math.inf if math.radians(cand) < rad else -math.inf)
    return None


def robot_to_dict(model) -> dict:
    """The robot file of ``model`` as a dict, in its angle unit when that round-trips exactly
    (each degree value is chosen so that converting it back gives the identical radian
    value); otherwise in radians."""
    angle_values = [j.theta for j in model.joints] + [j.alpha for j in model.joints]
    angle_values += [j.beta for j in model.joints if j.beta is not None]
    angle_values += [v for j in model.joints if j.limits and j.joint_type == "revolute"
                     for v in j.limits]
    angle_values += [j.velocity for j in model.joints
                     if j.velocity is not None and j.joint_type == "revolute"]
    angle_values += list(model.base[3:]) + list(model.tool[3:])
    if model.controller is not None:
        angle_values += [o for o, j in zip(model.controller.offset, model.joints, strict=True)
                         if j.joint_type == "revolute"]
    unit = model.angle_unit
    if unit == "deg" and any(_exact_degrees(float(v)) is None for v in angle_values):
        unit = "rad"

    def ang(v: float) -> float:
        return float(v) if unit == "rad" else _exact_degrees(float(v))

    doc: dict = {"name": model.name, "angle_unit": unit}
    if model.source:
        doc["source"] = model.source
    joints = []
    for j in model.joints:
        jd: dict = {"convention": "mdh" if j.convention == "mdh" else "dh"}
        if j.joint_type != "revolute":
            jd["type"] = j.joint_type
        jd["theta"] = ang(j.theta)
        if j.d is not None:
            jd["d"] = float(j.d)
        jd["a"] = float(j.a)
        jd["alpha"] = ang(j.alpha)
        if j.beta is not None:
            jd["beta"] = ang(j.beta)
        if j.limits is not None:
            conv = float if j.joint_type == "prismatic" else ang
            jd["limits"] = [conv(j.limits[0]), conv(j.limits[1])]
        if j.velocity is not None:
            jd["velocity"] = float(j.velocity) if j.joint_type == "prismatic" else ang(j.velocity)
        joints.append(jd)
    doc["joints"] = joints
    for label, frame in (("base", model.base), ("tool", model.tool)):
        if np.any(frame != 0.0):
            doc[label] = {"xyz": [float(v) for v in frame[:3]],
                          "rpy": [ang(v) for v in frame[3:]]}
    if model.tool_points:
        doc["tool_points"] = {k: [float(x) for x in v] for k, v in model.tool_points.items()}
    if model.metadata:
        doc["calibration"] = thaw_metadata(model.metadata)
    if model.controller is not None:
        table = controller_to_table(model.controller, unit, list(model.prismatic),
                                    _exact_degrees)
        if table:
            doc["controller"] = table
    return doc


def write_robot(model, path: str | os.PathLike, force: bool = True) -> None:
    """Write ``model`` as TOML atomically; :func:`read_robot` gives back identical params."""
    atomic_write_text(path, tomli_w.dumps(robot_to_dict(model)), force=force)
