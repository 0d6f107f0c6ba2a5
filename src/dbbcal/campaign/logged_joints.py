"""Do the logged joints belong to this robot? A check before anything is fitted.

A circle CSV with ``q1..qN`` says where the controller was; the nominal model's forward
kinematics of those joints must then lie on (or within the robot's errors of) the
commanded circle. If it does not, the robot file is not the robot that logged the joints
(another preset, joint order or zero offsets, degrees read as radians): the calibration
would fit the difference between two robots, not the errors of one. The tolerance,
``max(5 mm, 3 % of L)``, is far above any geometric error of an industrial arm (tenths of
a mm) and any servo lag at calibration feeds (tenths of a mm), and far below what a wrong
robot gives (tens to hundreds of mm).
"""

from __future__ import annotations

import numpy as np

from dbbcal.errors import InputError

__all__ = ["JOINT_CHECK_MIN_MM", "JOINT_CHECK_REL", "check_logged_joints"]

JOINT_CHECK_MIN_MM = 5.0
"""Smallest tolerance of the logged-joint check, mm."""
JOINT_CHECK_REL = 0.03
"""Tolerance of the logged-joint check relative to the bar length L."""


def check_logged_joints(campaign) -> dict:
    """Check every circle with logged joints (``joints_source == "csv"``); pose data and
    interferometer lines are not checked (their points are not on a commanded circle).

    Returns ``{"applied", "tolerance_mm", "max_offset_mm": {circle: mm}, "note"}``.
    Raises InputError naming the first circle whose nominal forward kinematics of the
    logged joints is farther than the tolerance from its commanded circle.
    """
    robot = campaign.robot
    if not campaign.circles:
        return {"applied": False, "tolerance_mm": None, "max_offset_mm": {},
                "note": "the campaign has no circles: the check applies to circles only "
                        "(pose data and lines are not checked)"}
    L0 = float(campaign.bar_length_mm)
    tol = max(JOINT_CHECK_MIN_MM, JOINT_CHECK_REL * L0)
    offsets: dict[str, float] = {}
    for c in campaign.circles:
        if c.joints_source != "csv" or c.joints_rad is None:
            continue
        L = c.length(L0)                     # the circle's own bar, else the campaign's
        tol = max(JOINT_CHECK_MIN_MM, JOINT_CHECK_REL * L)
        p = robot.fk_positions(c.joints_rad)
        off = np.linalg.norm(p - c.commanded_points(L), axis=1)
        worst = int(np.argmax(off))
        offsets[c.name] = float(off[worst])
        if off[worst] > tol:
            raise InputError(
                f"{campaign.source}: circle {c.name!r}: the forward kinematics of its logged "
                f"joints (robot {robot.name!r}) lies {off[worst]:.4g} mm from the commanded "
                f"circle at sample {worst} (tolerance max({JOINT_CHECK_MIN_MM:g} mm, "
                f"{100 * JOINT_CHECK_REL:g} % of L) = {tol:.4g} mm): the robot file does not "
                "match the robot that logged these joints (another model, joint order, zero "
                "offsets or units). Check the campaign's robot and the q1..qN columns, or "
                "calibrate with --joints ik.")
    note = ("forward kinematics of the logged joints within the tolerance of the commanded "
            "circles" if offsets else "no circle has logged joints: the check did not apply "
            "(joints from the nominal inverse kinematics)")
    return {"applied": bool(offsets), "tolerance_mm": tol, "max_offset_mm": offsets,
            "note": note}
