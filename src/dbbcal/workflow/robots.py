"""What ``dbbcal robot`` shows of a robot model: its description (joints, conventions,
parameters, limits, the tool pose at q = 0), the round-trip and finiteness check of a
robot file, tool poses as position + roll-pitch-yaw, and the degree-exact copy written
as TOML.

Angles in degrees (``*_deg`` keys), lengths in mm, as the robot files.
"""

from __future__ import annotations

import math
import tomllib

import numpy as np
import tomli_w

from dbbcal.compensation.calibrated_robot import families_doc
from dbbcal.compensation.provenance import degree_exact
from dbbcal.fileio import atomic_write_text, check_writable
from dbbcal.kinematics import robot_from_dict
from dbbcal.kinematics.robot_file import robot_to_dict
from dbbcal.kinematics.transforms import matrix_to_rpy

__all__ = ["check_robot", "model_summary", "named_pose_rows",
           "pose_rows", "poses_csv", "write_degree_exact_toml"]


def _param_rows(model) -> list[dict]:
    """One dict per parameter: name, value in file units (deg / mm), unit."""
    rows = []
    for name, value, is_len in zip(model.param_names, model.params, model.is_length,
                                   strict=True):
        rows.append({"name": name, "value": float(value) if is_len else math.degrees(value),
                     "unit": "mm" if is_len else "deg"})
    return rows


def _controller_summary(model) -> dict | None:
    """The ``[controller]`` map with the keys its robot file writes (``sign`` when a sign
    is -1, ``offset`` in deg or mm when one is not 0, ``coupling`` when given), None
    when the controller's joint values are the model's."""
    c = model.controller
    if c is None or c.is_identity:
        return None
    out: dict = {}
    if any(v != 1.0 for v in c.sign):
        out["sign"] = [int(v) for v in c.sign]
    if any(o != 0.0 for o in c.offset):
        out["offset"] = [float(o) if p else math.degrees(o)
                         for o, p in zip(c.offset, model.prismatic, strict=True)]
    if c.couplings:
        out["coupling"] = [{"joint": k.joint + 1, "from": k.source + 1, "factor": k.factor}
                           for k in c.couplings]
    return out


def model_summary(model) -> dict:
    """A JSON-able description of a model: joints, conventions, parameters, limits,
    velocities, the ``[controller]`` table (``controller``, offsets in degrees; None
    without one) and the tool pose at q = 0. Angles in degrees (``*_deg`` keys),
    lengths in mm."""
    tool0 = model.fk(np.zeros(model.n_joints))
    joints = []
    for i, j in enumerate(model.joints, start=1):
        jd = {"index": i, "convention": j.convention, "type": j.joint_type,
              "theta_deg": math.degrees(j.theta), "a_mm": j.a,
              "alpha_deg": math.degrees(j.alpha)}
        if j.d is not None:
            jd["d_mm"] = j.d
        if j.beta is not None:
            jd["beta_deg"] = math.degrees(j.beta)
        conv = float if j.joint_type == "prismatic" else math.degrees
        if j.limits is not None:
            jd["limits"] = [conv(j.limits[0]), conv(j.limits[1])]
        if j.velocity is not None:
            jd["velocity_mm_s" if j.joint_type == "prismatic" else "velocity_deg_s"] = \
                conv(j.velocity)
        joints.append(jd)
    return {
        "name": model.name,
        "source": model.source,
        "n_joints": model.n_joints,
        "n_params": len(model.param_names),
        "joints": joints,
        "base": {"xyz_mm": [float(v) for v in model.base[:3]],
                 "rpy_deg": [math.degrees(v) for v in model.base[3:]]},
        "tool": {"xyz_mm": [float(v) for v in model.tool[:3]],
                 "rpy_deg": [math.degrees(v) for v in model.tool[3:]]},
        "params": _param_rows(model),
        "tool_at_zero": {"xyz_mm": [float(v) for v in tool0[:3, 3]],
                         "rpy_deg": [math.degrees(v) for v in matrix_to_rpy(tool0)]},
        "controller": _controller_summary(model),
    }


def check_robot(model, ref: str) -> dict:
    """Whether ``model`` (read from ``ref``) writes to TOML and reads back with the
    identical parameters, and whether its forward kinematics at q = 0 and at the middle
    of the joint limits is finite: the ``dbbcal robot check --json`` document."""
    back = robot_from_dict(tomllib.loads(tomli_w.dumps(robot_to_dict(model))), "<round trip>")
    roundtrip = bool(back == model and np.array_equal(back.velocities, model.velocities)
                     and back.controller == model.controller)
    lim = model.limits
    bounded = np.isfinite(lim).all(axis=1)
    mid = np.zeros(model.n_joints)
    mid[bounded] = lim[bounded].mean(axis=1)
    poses = model.fk(np.stack([np.zeros(model.n_joints), mid]))
    finite = bool(np.all(np.isfinite(poses)))
    return {"robot": ref, "name": model.name, "n_joints": model.n_joints,
            "n_params": len(model.param_names), "roundtrip_identical": roundtrip,
            "fk_finite": finite, "ok": roundtrip and finite}


def pose_rows(poses: np.ndarray) -> list[dict]:
    """Per (4, 4) tool pose (mm): ``xyz_mm``, ``rpy_deg`` (roll-pitch-yaw) and the
    ``matrix`` (what ``dbbcal robot fk --json`` prints per --q)."""
    return [{"xyz_mm": [float(v) for v in T[:3, 3]],
             "rpy_deg": [math.degrees(v) for v in matrix_to_rpy(T)],
             "matrix": [[float(v) for v in row] for row in T]} for T in poses]


def named_pose_rows(names: list[str], poses: np.ndarray) -> list[dict]:
    """Per point of a program: ``name``, ``xyz_mm`` and ``rpy_deg`` of its tool pose
    (what ``dbbcal robot fk --program --json`` prints)."""
    return [{"name": nm, "xyz_mm": T[:3, 3].tolist(),
             "rpy_deg": np.degrees(matrix_to_rpy(T)).tolist()}
            for nm, T in zip(names, poses, strict=True)]


def poses_csv(names: list[str], poses: np.ndarray) -> str:
    """The poses CSV of ``dbbcal robot fk --program`` (name, x_mm, y_mm, z_mm, roll_deg,
    pitch_deg, yaw_deg)."""
    out = ["name,x_mm,y_mm,z_mm,roll_deg,pitch_deg,yaw_deg"]
    for nm, T in zip(names, poses, strict=True):
        vals = [*T[:3, 3].tolist(), *np.degrees(matrix_to_rpy(T)).tolist()]
        out.append(",".join([nm, *(repr(float(v)) for v in vals)]))
    return "\n".join(out) + "\n"


def write_degree_exact_toml(model, path, force: bool = False, families=()):
    """Write ``model`` as a robot TOML in degrees that reads back identically: every
    angle snapped to the nearest value a degree number represents exactly (a change
    below 4e-15 rad; :func:`dbbcal.compensation.provenance.degree_exact`); ``families``
    (fitted parameter families) are written as its ``[families]`` tables."""
    if not families:
        return degree_exact(model).to_toml(path, force=force)

    check_writable(path, force)
    doc = robot_to_dict(degree_exact(model))
    doc["families"] = families_doc(families)
    return atomic_write_text(path, tomli_w.dumps(doc), force=True)


def calibrated_poses(calibrated, q, payload_kg=None, ordered: bool = True):
    """Tool transforms (N, 4, 4) of a
    :class:`~dbbcal.compensation.calibrated_robot.CalibratedRobot` at joints ``q`` (N, n)
    rad: with its families' offsets, the joints visited in row order (``ordered``) or each
    on its own, under ``payload_kg``."""
    if not calibrated.families:
        return calibrated.robot.fk(q)
    return calibrated.fk(q, calibrated.context(q, payload_kg, ordered=ordered))
