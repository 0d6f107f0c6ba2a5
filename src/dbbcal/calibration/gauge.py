"""The gauge a ball bar cannot see: a rigid motion of the whole cell.

A DBB reads distances between the tool ball and a centre ball, so moving the robot base
and every centre ball by one rigid motion changes no reading: the identified model is
determined only up to such a motion, and the parts of the kinematic change that act
rigidly over the calibrated volume (e.g. ``alpha1`` acting as ``200 mm * d3``) are as free.
Compensating with whatever rigid placement the fit happened to end at moves every program
by what the bar never measured.

:func:`fix_gauge` removes it: with ``p_n`` the nominal and ``p_c`` the calibrated tool
positions at the campaign's poses, the best-fit rigid motion ``(R, t)`` minimising
``sum ||R p_c + t - p_n||^2`` (Kabsch, by SVD) is composed onto the calibrated model's base
frame and applied to the identified centre balls. Every DBB reading is unchanged (to
rounding); the calibrated model then has zero best-fit rigid displacement against the
nominal over the calibrated poses, so compensated programs keep their average placement.
Absolute placement is not what DBB data determine; this choice makes it the nominal's.

Position data (``xy``/``xyz``) and interferometer lines are referred to the base frame,
which fixes the gauge by itself: then nothing is changed.
"""

from __future__ import annotations

import numpy as np

__all__ = ["best_rigid", "fix_gauge"]


def best_rigid(p_from: np.ndarray, p_to: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotation R (3, 3) and translation t (3,) minimising ``sum ||R p_from + t - p_to||^2``
    over (3, N) point sets (Kabsch: SVD of the cross-covariance, no reflection)."""
    a = np.asarray(p_from, float)
    b = np.asarray(p_to, float)
    ca = a.mean(axis=1, keepdims=True)
    cb = b.mean(axis=1, keepdims=True)
    h = (a - ca) @ (b - cb).T
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(vt.T @ u.T)) or 1.0
    r = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    t = (cb - r @ ca).ravel()
    return r, t


def fix_gauge(obs, full_params: np.ndarray, nuisance: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray, dict]:
    """Map a calibrated model rigidly onto the nominal over the campaign's poses.

    Returns ``(full parameter vector, nuisance, info)``; ``info`` gives the rigid motion
    removed (rotation angle deg, translation mm) and the RMS non-rigid displacement left.
    """
    from dbbcal.kinematics.transforms import matrix_to_rpy, xyz_rpy_to_matrix

    if any(b.kind != "dbb" for b in obs.blocks):
        return full_params, nuisance, {"applied": False,
                                       "reason": "position or interferometer data refer to "
                                                 "the base frame, which fixes the gauge"}
    p_n = obs._positions(obs.robot.params)
    p_c = obs._positions(full_params)
    r, t = best_rigid(p_c, p_n)
    robot = obs.robot
    nk = robot.n_kinematic
    base = np.asarray(full_params[nk:nk + 6], float)
    tb = xyz_rpy_to_matrix(base[:3], base[3:])
    g = np.eye(4)
    g[:3, :3] = r
    g[:3, 3] = t
    tn = g @ tb
    full = np.array(full_params, dtype=float)
    full[nk:nk + 3] = tn[:3, 3]
    full[nk + 3:nk + 6] = matrix_to_rpy(tn)
    nu = np.array(nuisance, dtype=float)
    for _, ns, _ in obs._setups:
        if ns.stop - ns.start == 3:
            nu[ns] = r @ nu[ns] + t
    p_g = obs._positions(full)
    angle = float(np.degrees(np.arccos(np.clip((np.trace(r) - 1.0) / 2.0, -1.0, 1.0))))
    disp = np.linalg.norm(p_g - p_n, axis=0)
    return full, nu, {
        "applied": True,
        "rule": "zero best-fit rigid displacement of the calibrated model against the "
                "nominal over the campaign's poses (composed onto the base frame; centre "
                "balls moved with it): absolute placement is not what DBB data determine",
        "rotation_removed_deg": angle,
        "translation_removed_mm": float(np.linalg.norm(t)),
        "rms_displacement_vs_nominal_mm": float(np.sqrt(np.mean(disp * disp))),
    }
