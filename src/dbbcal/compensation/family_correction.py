"""Compensation with a model that has parameter families beyond geometry.

The calibrated tool point at command ``q`` is ``p(q + dq(q))``: the geometry at the
effective joints, ``dq`` the families' joint offsets (compliance under the program's
payload, transmission error, lost motion with the flank of each joint's approach, which
comes from the program's own motion: :meth:`CalibratedRobot.context`). The correction is
found in two steps:

1. the effective joints ``q_e`` that reach the target with the calibrated geometry: the
   geometric compensation of :func:`~dbbcal.compensation.joint_correction.compensate_poses`
   (with all its safety checks; position only: its minimum-norm correction of the
   effective joints);
2. the command whose effective joints are ``q_e``: the fixed point of
   ``q <- q_e - dq(q)``. It contracts with the rate ``|d dq / dq|``, the relative change of
   a joint offset per radian of joint motion (1e-3 or less: a compliance of 1e-5 rad/(N m)
   under torques that change by tens of N m per rad), so it reaches ``tol_rad`` in a few
   iterations; a point where it does not is refused and named.

The safety bound on the correction is applied again to the final command.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from dbbcal.compensation.joint_correction import (
    MAX_CORRECTION_DEG,
    compensate_poses,
    program_targets,
)
from dbbcal.kinematics.transforms import rotation_log

__all__ = ["FIXED_POINT_TOL_RAD", "compensate_poses_with_families",
           "compensate_program_with_families"]

FIXED_POINT_TOL_RAD = 1e-13
"""The fixed point is reached when no joint changes by more than this (rad): the rounding
of the joints themselves (2e-16 of a few rad) times a few hundred."""


def compensate_poses_with_families(calibrated, targets, q_seed, *, context=None,
                                   payload_kg=None, max_iter: int = 50, **options):
    """Joint commands with which a
    :class:`~dbbcal.compensation.calibrated_robot.CalibratedRobot` reaches ``targets``
    ((N, 4, 4) poses, or (N, 3) positions with ``position_only``), module docstring.

    ``q_seed`` (N, n) the nominal commands, in the order the robot visits them;
    ``context`` their :class:`~dbbcal.identification.context.SampleContext` (default
    :meth:`CalibratedRobot.context` of ``q_seed`` in order, with ``payload_kg``);
    ``options`` as :func:`~dbbcal.compensation.joint_correction.compensate_poses` takes
    them. Returns its :class:`~dbbcal.compensation.joint_correction.CompensationResult`,
    whose ``pos_err_mm``/``rot_err_rad`` are what the full calibrated model (families
    included) leaves.
    """
    geo = compensate_poses(calibrated.robot, targets, q_seed, **options)
    if not calibrated.families:
        return geo
    seed = geo.q_nominal
    if context is None:
        context = calibrated.context(seed, payload_kg)
    q_eff = geo.q
    q = q_eff - calibrated.joint_offsets(seed, context)
    done = np.zeros(q.shape[0], bool)
    for _ in range(max_iter):
        q_new = q_eff - calibrated.joint_offsets(q, context)
        done = np.max(np.abs(q_new - q), axis=1) <= FIXED_POINT_TOL_RAD
        q = q_new
        if done.all():
            break
    tgt = np.asarray(targets, float)
    fk = calibrated.fk(q, context)
    position_only = options.get("position_only", False)
    if position_only:
        p_t = tgt.reshape(-1, 3) if tgt.shape[-1] == 3 and tgt.ndim <= 2 else tgt[:, :3, 3]
        pos_err, rot_err = np.linalg.norm(fk[:, :3, 3] - p_t, axis=1), geo.rot_err_rad
    else:
        tgt = tgt[None] if tgt.ndim == 2 else tgt
        pos_err = np.linalg.norm(fk[:, :3, 3] - tgt[:, :3, 3], axis=1)
        rot_err = np.linalg.norm(rotation_log(tgt[:, :3, :3]
                                              @ np.swapaxes(fk[:, :3, :3], 1, 2)), axis=1)
    ok = geo.ok.copy()
    reasons = list(geo.reasons)
    bound = options.get("max_correction_deg", MAX_CORRECTION_DEG)
    pris = calibrated.robot.prismatic
    shown = np.where(pris, q - seed, np.degrees(q - seed))
    for i in np.flatnonzero(ok):
        if not done[i]:
            ok[i] = False
            reasons[i] = ("the families' joint offsets did not settle (fixed point of "
                          f"q = q_e - dq(q) not reached in {max_iter} iterations)")
        elif bound is not None and np.max(np.abs(shown[i])) > bound:
            j = int(np.argmax(np.abs(shown[i])))
            unit = "mm" if pris[j] else "deg"
            ok[i] = False
            reasons[i] = (f"correction of joint {j + 1} {shown[i, j]:+.4g} {unit} exceeds the "
                          f"bound {bound:g} {unit} (with the families' joint offsets)")
    return replace(geo, q=q, pos_err_mm=pos_err, rot_err_rad=rot_err, ok=ok, reasons=reasons)


def compensate_program_with_families(nominal, calibrated, q_nominal, *, position_only=False,
                                     names=None, check_limits: bool = True, context=None,
                                     payload_kg=None, **options):
    """Correct a joint program ``q_nominal`` (N, n) rad (in its row order) with a
    :class:`~dbbcal.compensation.calibrated_robot.CalibratedRobot`: reach what ``nominal``
    promised at those commands (:func:`compensate_poses_with_families`; limits as
    :func:`~dbbcal.compensation.joint_correction.compensate_program` checks them)."""
    q, targets = program_targets(nominal, calibrated, q_nominal, names=names,
                                 check_limits=check_limits, position_only=position_only)
    return compensate_poses_with_families(calibrated, targets, q, position_only=position_only,
                                          names=names, context=context,
                                          payload_kg=payload_kg, **options)
