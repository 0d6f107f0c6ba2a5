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
"""

from __future__ import annotations

import numpy as np

from dbbcal.kinematics.fk import as_joint_array, fk_frames


def _segment_tables(model, ops) -> list[tuple[int, np.ndarray, np.ndarray, np.ndarray, np.ndarray]]:
    """Per segment s: (s, param indices, local axes (k,3), local origins (k,3), is-rotation)."""
    tables = []
    segments = sorted({op.segment for op in ops})
    for s in segments:
        idx = np.array([k for k, op in enumerate(ops) if op.segment == s])
        axes = np.array([ops[k].prefix[:3, ops[k].axis] for k in idx])
        origins = np.array([ops[k].prefix[:3, 3] for k in idx])
        is_rot = np.array([ops[k].kind == "R" for k in idx])
        tables.append((s, idx, axes, origins, is_rot))
    return tables


def _pose_param_jacobian(model, qa: np.ndarray, params=None) -> np.ndarray:
    """(N, 6, P) for validated qa; ``params`` may override (complex allowed)."""
    frames, tool = fk_frames(model, qa, params)
    ops = model._param_ops if params is None else model.chain(params)[1]
    tables = _segment_tables(model, ops)
    n_pose = qa.shape[0]
    p = tool[:, :, 3]
    jac = np.zeros((n_pose, 6, len(ops)), dtype=tool.dtype)
    for s, idx, axes, origins, is_rot in tables:
        rs = frames[s][:, :, :3]                                   # (N, 3, 3)
        u = np.einsum("nij,kj->nki", rs, axes)                     # (N, k, 3)
        o = np.einsum("nij,kj->nki", rs, origins) + frames[s][:, None, :, 3]
        lin = np.where(is_rot[None, :, None], np.cross(u, p[:, None, :] - o), u)
        ang = np.where(is_rot[None, :, None], u, 0.0)
        jac[:, :3, idx] = lin.transpose(0, 2, 1)
        jac[:, 3:, idx] = ang.transpose(0, 2, 1)
    return jac


def pose_param_jacobian(model, q) -> np.ndarray:
    """d(position (mm), orientation (rad))/d(params): (N, 6, P) or (6, P) for q (n,)."""
    qa, single = as_joint_array(model, q)
    jac = _pose_param_jacobian(model, qa)
    return jac[0] if single else jac


def param_jacobian(model, q) -> np.ndarray:
    """d(tool position)/d(params): (N, 3, P) or (3, P) for q (n,).

    Units: mm per mm for lengths, mm per rad for angles.
    """
    qa, single = as_joint_array(model, q)
    jac = _pose_param_jacobian(model, qa)[:, :3]
    return jac[0] if single else jac


def joint_jacobian_from_frames(model, frames: np.ndarray, tool: np.ndarray) -> np.ndarray:
    """Geometric joint Jacobian (N, 6, n) from the frames of :func:`fk_frames`."""
    p = tool[:, :, 3]
    z = frames[1:, :, :, 2].transpose(1, 0, 2)                     # (N, n, 3)
    o = frames[1:, :, :, 3].transpose(1, 0, 2)
    pris = model.prismatic[None, :, None]
    lin = np.where(pris, z, np.cross(z, p[:, None, :] - o))
    ang = np.where(pris, 0.0, z)
    return np.concatenate([lin, ang], axis=2).transpose(0, 2, 1)


def joint_jacobian(model, q) -> np.ndarray:
    """Geometric joint Jacobian in the base frame: (N, 6, n) or (6, n) for q (n,).

    Rows 0-2: tool-point velocity (mm per rad, or per mm for a prismatic joint);
    rows 3-5: tool angular velocity (rad per rad).
    """
    qa, single = as_joint_array(model, q)
    frames, tool = fk_frames(model, qa)
    jac = joint_jacobian_from_frames(model, frames, tool)
    return jac[0] if single else jac
