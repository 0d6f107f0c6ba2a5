"""Analytic Jacobians: with respect to the kinematic parameters and to the joints.

Every parameter enters the chain as one elementary factor, a rotation or a translation
about a local axis of some intermediate frame G (see ``RobotModel.chain``). With that
axis ``u`` and the origin ``o`` of G expressed in the base frame, and p the tool point:

* rotation by the parameter: ``dp = u x (p - o)``, ``dw = u``;
* translation by the parameter: ``dp = u``, ``dw = 0``;

where ``dw`` is the angular change of the tool frame in the base frame, i.e. the
derivative of the rotation vector of ``R(params + h e_k) R(params)^T`` at h = 0. The
joints are factors of the same kind (rotation or translation about the z axis of the joint
frame), which gives the geometric joint Jacobian. No finite differences anywhere.

Internally everything is computed with the poses last (arrays ``(3, k, N)``), so each
step is one BLAS product or an elementwise operation over all poses.
"""

from __future__ import annotations

import numpy as np

from dbbcal.kinematics.chain import chain_form, workspace
from dbbcal.kinematics.fk import as_joint_array, fk_frames, fk_frames_t


def _segment_tables(ops) -> list[tuple[int, np.ndarray, np.ndarray, np.ndarray, np.ndarray]]:
    """Per segment s: (s, param indices, local axes (3,k), local origins (3,k), is-rotation)."""
    tables = []
    for s in sorted({op.segment for op in ops}):
        idx = np.array([k for k, op in enumerate(ops) if op.segment == s])
        axes = np.array([ops[k].prefix[:3, ops[k].axis] for k in idx]).T
        origins = np.array([ops[k].prefix[:3, 3] for k in idx]).T
        is_rot = np.array([ops[k].kind == "R" for k in idx])
        tables.append((s, idx, axes, origins, is_rot))
    return tables


def _cross_rows(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Cross product along axis 0 of (3, ...) arrays."""
    return np.stack([u[1] * v[2] - u[2] * v[1],
                     u[2] * v[0] - u[0] * v[2],
                     u[0] * v[1] - u[1] * v[0]])


def pose_param_jacobian_t(model, qa: np.ndarray, params=None,
                          orientation: bool = True) -> np.ndarray:
    """Poses-last Jacobian (6 or 3, P, N) for validated qa; ``params`` may override
    (complex allowed, for complex-step checks)."""
    frames, tool = fk_frames_t(model, qa, params)
    if params is None:
        tables = workspace(model).jacobian_tables(_segment_tables)
    else:
        tables = _segment_tables(chain_form(model, params)[1])
    n_rows = 6 if orientation else 3
    p = tool[:, 3]                                              # (3, N)
    jac = np.zeros((n_rows, model.params.size, qa.shape[0]), dtype=tool.dtype)
    for s, idx, axes, origins, is_rot in tables:
        rs = frames[s][:, :3]                                   # (3, 3, N)
        u = np.matmul(axes.T, rs)                               # (3, k, N): R_s @ axes
        rot_idx, rot_k = idx[is_rot], np.flatnonzero(is_rot)
        tr_idx, tr_k = idx[~is_rot], np.flatnonzero(~is_rot)
        if tr_k.size:
            jac[:3, tr_idx] = u[:, tr_k]
        if rot_k.size:
            ur = u[:, rot_k]
            o = np.matmul(origins[:, rot_k].T, rs) + frames[s][:, None, 3]
            jac[:3, rot_idx] = _cross_rows(ur, p[:, None, :] - o)
            if orientation:
                jac[3:, rot_idx] = ur
    return jac


def pose_param_jacobian(model, q) -> np.ndarray:
    """d(position (mm), orientation (rad))/d(params): (N, 6, P) or (6, P) for q (n,)."""
    qa, single = as_joint_array(model, q)
    jac = np.ascontiguousarray(pose_param_jacobian_t(model, qa).transpose(2, 0, 1))
    return jac[0] if single else jac


def param_jacobian(model, q) -> np.ndarray:
    """d(tool position)/d(params): (N, 3, P) or (3, P) for q (n,).

    Units: mm per mm for lengths, mm per rad for angles.
    """
    qa, single = as_joint_array(model, q)
    jac = pose_param_jacobian_t(model, qa, orientation=False)
    jac = np.ascontiguousarray(jac.transpose(2, 0, 1))
    return jac[0] if single else jac


def joint_jacobian_from_frames(model, frames: np.ndarray, tool: np.ndarray) -> np.ndarray:
    """Geometric joint Jacobian (N, 6, n) from the poses-first frames of :func:`fk_frames`."""
    return joint_jacobian_t(model.prismatic, frames.transpose(0, 2, 3, 1),
                            tool.transpose(1, 2, 0))


def joint_jacobian_t(prismatic: np.ndarray, frames: np.ndarray, tool: np.ndarray
                     ) -> np.ndarray:
    """Geometric joint Jacobian (N, 6, n), C-contiguous, from the poses-last frames
    (n + 1, 3, 4, N) and tool rows (3, 4, N) of :func:`fk_frames_t` (``prismatic`` (n,)).

    Column j: ``z_j x (p - o_j)`` over ``z_j`` for a revolute joint, ``z_j`` over zeros for
    a prismatic one (``z_j``, ``o_j`` the axis and origin of joint frame j, ``p`` the tool
    point). The cross product is taken for all joints and poses at once on the axes and
    offsets with their first two components repeated after the third (so rows 1-3 and
    2-4 are the cyclic shifts), elementwise as component by component: the same bits.
    """
    n, n_pose = frames.shape[0] - 1, frames.shape[3]
    jac = np.empty((n_pose, 6, n))
    rows = jac.transpose(1, 2, 0)                              # (6, n, N) view
    z = frames[1:, :, 2].transpose(1, 0, 2)                    # (3, n, N) joint axes
    z5 = np.concatenate([z, z[:2]])
    d5 = np.empty((5, n, n_pose))
    np.subtract(tool[:, None, 3], frames[1:, :, 3].transpose(1, 0, 2), out=d5[:3])
    d5[3:] = d5[:2]
    np.multiply(z5[1:4], d5[2:5], out=rows[:3])
    np.subtract(rows[:3], z5[2:5] * d5[1:4], out=rows[:3])
    rows[3:] = z
    if prismatic.any():
        rows[:3, prismatic] = z[:, prismatic]
        rows[3:, prismatic] = 0.0
    return jac


def joint_jacobian(model, q) -> np.ndarray:
    """Geometric joint Jacobian in the base frame: (N, 6, n) or (6, n) for q (n,).

    Rows 0-2: tool-point velocity (mm per rad, or per mm for a prismatic joint);
    rows 3-5: tool angular velocity (rad per rad).
    """
    qa, single = as_joint_array(model, q)
    frames, tool = fk_frames(model, qa)
    jac = joint_jacobian_from_frames(model, frames, tool)
    return jac[0] if single else jac


def position_jacobian(model, q: np.ndarray, params=None, columns=None, *,
                      validated: bool = False, cos_sin=None,
                      points: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Tool positions and their parameter Jacobian with the poses last.

    Parameters
    ----------
    model:
        The robot.
    q:
        (N, n) joint values, rad.
    params:
        Optional (P,) parameter values overriding the model's (complex allowed, for
        complex-step checks).
    columns:
        Indices of the parameters wanted (default all P).
    validated:
        ``q`` is already a checked float (N, n) array (skips the validation).
    cos_sin:
        Optional :func:`~dbbcal.kinematics.fk.frames_cos_sin` of ``q`` (computed once by
        a caller that evaluates the same poses again and again).
    points:
        Optional (N, 3) points in the tool frame, mm, one per pose (the tool points of
        pose data): their positions and Jacobian instead of the tool point's (without it
        the arithmetic is unchanged, bit for bit).

    Returns
    -------
    (p, jac):
        ``p`` (3, N) tool positions, mm; ``jac`` (3, len(columns), N), mm per mm or rad.
    """
    qa = q if validated else as_joint_array(model, q)[0]
    fr, tool = fk_frames_t(model, qa, params, cos_sin)  # (n+1, 3, 4, N), (3, 4, N)
    ops = workspace(model).param_ops if params is None else chain_form(model, params)[1]
    cols = np.arange(len(ops)) if columns is None else np.asarray(columns, dtype=int)
    n_pose = qa.shape[0]
    if points is None:
        p = np.ascontiguousarray(tool[:, 3])
    else:
        c = np.asarray(points).T                                    # (3, N)
        p = np.ascontiguousarray(tool[:, 0] * c[0] + tool[:, 1] * c[1] + tool[:, 2] * c[2]
                                 + tool[:, 3])
    jac = np.empty((3, cols.size, n_pose), dtype=p.dtype)
    seg_of = np.array([ops[c].segment for c in cols])
    for s in np.unique(seg_of):
        pos = np.flatnonzero(seg_of == s)           # positions in the output
        k = cols[pos]
        a = np.array([ops[i].prefix[:3, ops[i].axis] for i in k])   # (k, 3) local axes
        b = np.array([ops[i].prefix[:3, 3] for i in k])             # (k, 3) local origins
        fs = fr[s]                                                  # (3, 4, N)
        u = a[None] @ fs[:, :3]                                     # (3, k, N)
        rot = np.array([ops[i].kind == "R" for i in k])
        if np.any(~rot):
            jac[:, pos[~rot]] = u[:, ~rot]
        if np.any(rot):
            o = b[rot][None] @ fs[:, :3] + fs[:, 3][:, None, :]
            d = p[:, None, :] - o
            ur = u[:, rot]
            pr = pos[rot]
            jac[0, pr] = ur[1] * d[2] - ur[2] * d[1]
            jac[1, pr] = ur[2] * d[0] - ur[0] * d[2]
            jac[2, pr] = ur[0] * d[1] - ur[1] * d[0]
    return p, jac
