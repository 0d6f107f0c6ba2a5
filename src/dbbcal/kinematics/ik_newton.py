"""The damped Newton (Levenberg-Marquardt) iteration of the inverse kinematics
(:mod:`dbbcal.kinematics.ik`): the errors and joint Jacobian at a batch's joints, the
damped step, and one iteration over the rows still iterating.

The rows still iterating are held compactly (:class:`ActiveRows`), so an iteration
touches only them; every array an iteration hands to numpy has the shape and layout it
would have as those rows gathered from the batch's arrays, and every batch size is that
of the rows still iterating, so the results are those of the plain form to the bit
(``tests/kinematics/test_kernel_bits.py``): forward kinematics bits depend on the batch
size (BLAS picks its kernel by it), and the campaign design breaks mirror-image ties by
rounding.
"""

from __future__ import annotations

import numpy as np

from dbbcal.kinematics.fk import fk_frames_t
from dbbcal.kinematics.jacobian import joint_jacobian_t
from dbbcal.kinematics.transforms import rotation_log

__all__ = ["STEP_COND_MAX", "ActiveRows", "damped_step", "newton_iteration", "pose_errors",
           "row_norms", "svd_step"]


def pose_errors(model, q, tgt, position_only, w):
    """Position errors (N, 3), rotation error norms (N,), the weighted error (N, 6) or
    (N, 3) and its joint Jacobian (N, 6, n) or (N, 3, n), C-contiguous, at joints q."""
    frames, tool_t = fk_frames_t(model, q)
    tool = tool_t.transpose(2, 0, 1)                           # (N, 3, 4) view
    e_pos = tgt[:, :3, 3] - tool[:, :, 3] if not position_only else tgt - tool[:, :, 3]
    jac = joint_jacobian_t(model.prismatic, frames, tool_t)
    if position_only:
        return e_pos, np.zeros(len(q)), e_pos, np.ascontiguousarray(jac[:, :3])
    e_rot = rotation_log(tgt[:, :3, :3] @ tool[:, :, :3].transpose(0, 2, 1))
    e = np.concatenate([e_pos, w * e_rot], axis=1)
    jac[:, 3:] *= w
    return e_pos, row_norms(e_rot), e, jac


def row_norms(x: np.ndarray) -> np.ndarray:
    """``np.linalg.norm(x, axis=1)`` of a real (N, k) array, by the same operations
    (the square root of the sum of the squares along the rows) without its checks."""
    return np.sqrt(np.add.reduce(x * x, axis=1))


STEP_COND_MAX = 1e8
"""Largest condition number of the damped Gram matrix solved directly (the normal form):
its step is then accurate to about 1e-16 * 1e8 = 1e-8 relative, which the next Newton
iteration removes (the convergence test is on the true error). Worse conditioned rows
(near a singularity, a frozen joint, or with fewer rows than joints and little damping)
take the step from the SVD."""


def svd_step(jac: np.ndarray, err: np.ndarray, lam: np.ndarray) -> np.ndarray:
    """The damped least-squares steps (N, n) from the SVD of ``jac`` (N, m, n)."""
    u, s, vt = np.linalg.svd(jac, full_matrices=False)
    denom = s * s + lam[:, None] * s[:, :1] ** 2
    filt = np.divide(s, denom, out=np.zeros_like(s), where=denom > 0)
    return np.einsum("nji,nj->ni", vt, filt * np.einsum("nji,nj->ni", u, err))


def damped_step(jac: np.ndarray, err: np.ndarray, lam: np.ndarray) -> np.ndarray:
    """Damped least-squares steps (N, n): ``argmin |J dq - e|^2 + lam s_1^2 |dq|^2``.

    ``s_1`` is the largest singular value of J (N, m, n), so ``lam`` is relative. With
    ``mu = lam s_1^2`` the step is ``(J^T J + mu I)^-1 J^T e`` (``J^T (J J^T + mu I)^-1 e``
    when m < n), the same filter ``s / (s^2 + mu)`` as the SVD form; ``s_1^2`` is the
    largest eigenvalue of the smaller Gram matrix. Rows whose damped Gram matrix has a
    condition number above :data:`STEP_COND_MAX` are solved by :func:`svd_step`.
    """
    m, n = jac.shape[1:]
    jt = jac.transpose(0, 2, 1)
    gram = jac @ jt if m < n else jt @ jac
    ev = np.linalg.eigvalsh(gram)                            # ascending, s^2
    top = ev[:, -1]
    mu = lam * top
    k = gram.shape[1]
    diagonal = gram.reshape(-1, k * k)[:, ::k + 1]           # a view of the diagonals
    diagonal += mu[:, None]
    ok = top + mu < STEP_COND_MAX * (np.maximum(ev[:, 0], 0.0) + mu)
    if m >= n and ok.all() and jac.flags.c_contiguous and err.flags.c_contiguous:
        # every row solved directly: the arrays themselves, as the copies of the rows
        # below would be (the same layout, so the same products)
        rhs = np.einsum("nji,nj->ni", jac, err)
        return np.linalg.solve(gram, rhs[..., None])[..., 0]
    dq = np.empty((jac.shape[0], n))
    if ok.any():
        if m < n:
            dq[ok] = np.einsum("nij,nj->ni", jt[ok],
                               np.linalg.solve(gram[ok], err[ok][..., None])[..., 0])
        else:
            rhs = np.einsum("nji,nj->ni", jac[ok], err[ok])
            dq[ok] = np.linalg.solve(gram[ok], rhs[..., None])[..., 0]
    if not ok.all():
        dq[~ok] = svd_step(jac[~ok], err[~ok], lam[~ok])
    return dq


class ActiveRows:
    """The state of the targets still iterating in ``ik._solve_batch``, row by row:
    their indices into the batch, joints (K, n), weighted errors (K, m) and Jacobians
    (K, m, n), squared error norms, position and rotation errors, damping ``lam`` and
    its growth factor ``nu``, iterations and targets. Compact (C-contiguous copies, as
    indexing the batch's arrays by the active rows would give), so an iteration touches
    only these rows and never gathers them again."""

    def __init__(self, active, q, e, jac, cost, pos, rot, tgt):
        self.active, self.q, self.e, self.jac, self.cost = active, q, e, jac, cost
        self.pos, self.rot, self.tgt = pos, rot, tgt
        self.lam = np.full(active.size, 1e-6)   # relative to the largest squared s.v.
        self.nu = np.full(active.size, 2.0)
        self.iters = np.zeros(active.size, dtype=int)

    def keep(self, keep: np.ndarray, out, out_jac: np.ndarray) -> None:
        """Keep the rows where ``keep`` is True; write the others' state into ``out`` (an
        ``IKResult`` of the batch) and their Jacobians into ``out_jac``."""
        gone = ~keep
        idx = self.active[gone]
        out.q[idx], out_jac[idx] = self.q[gone], self.jac[gone]
        out.pos_err_mm[idx], out.rot_err_rad[idx] = self.pos[gone], self.rot[gone]
        out.iterations[idx] = self.iters[gone]
        if not keep.any():
            self.active = self.active[keep]
            return
        for name in ("active", "q", "e", "jac", "cost", "pos", "rot", "tgt", "lam", "nu",
                     "iters"):
            setattr(self, name, getattr(self, name)[keep])

    def take(self, better, q_new, e_pos, e_rot, e, jac, cost) -> None:
        """The new state of the rows where the step lowered the error, ``better``."""
        if better.all():
            np.copyto(self.q, q_new)
            np.copyto(self.e, e)
            np.copyto(self.jac, jac)
            self.cost = cost
            # the rows' norms as of the rows' copy (C-contiguous: the same sums)
            self.pos = row_norms(np.ascontiguousarray(e_pos))
            self.rot = e_rot
            return
        self.q[better], self.e[better], self.jac[better] = q_new[better], e[better], jac[better]
        self.cost[better] = cost[better]
        self.pos[better] = row_norms(e_pos[better])
        self.rot[better] = e_rot[better]


def newton_iteration(model, rows: ActiveRows, lo, hi, position_only, w, respect_limits) -> None:
    """One damped Newton step of every row of ``rows``, taken where it lowers the error,
    with Nielsen's update of the damping from the gain ratio (smooth, no oscillation)."""
    ja, ea, qa, cost = rows.jac, rows.e, rows.q, rows.cost
    dq = damped_step(ja, ea, rows.lam)
    q_new = qa + dq
    if respect_limits:
        # a joint at a limit that the step pushes further out is frozen for this
        # step (its column removed), so the other joints still converge
        blocked = (q_new < lo) | (q_new > hi)
        if blocked.any():
            sel = np.flatnonzero(blocked.any(axis=1))
            jb = ja[sel] * ~blocked[sel, None, :]
            dq[sel] = damped_step(jb, ea[sel], rows.lam[sel])
            q_new = np.clip(qa + dq, lo, hi)
    # (without a blocked joint, or without limits, the clip would return q_new itself)
    dq = q_new - qa
    ep_n, er_n, e_n, j_n = pose_errors(model, q_new, rows.tgt, position_only, w)
    cost_n = np.einsum("ij,ij->i", e_n, e_n)
    lin = ea - np.einsum("nij,nj->ni", ja, dq)
    predicted = cost - np.einsum("ij,ij->i", lin, lin)
    better = cost_n < cost
    gain = predicted > 0
    if gain.all():
        rho = (cost - cost_n) / predicted
    else:
        rho = np.where(gain, (cost - cost_n) / np.where(gain, predicted, 1.0), 0.0)
    lam, nu = rows.lam, rows.nu
    if better.all():
        shrink = np.maximum(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3)
        rows.lam = np.maximum(lam * shrink, 1e-15)
        nu[:] = 2.0
    else:
        shrink = np.maximum(1.0 / 3.0, 1.0 - (2.0 * rho[better] - 1.0) ** 3)
        lam[better] = np.maximum(lam[better] * shrink, 1e-15)
        nu[better] = 2.0
        worse = ~better
        lam[worse] *= nu[worse]
        nu[worse] *= 2.0
    rows.take(better, q_new, ep_n, er_n, e_n, j_n, cost_n)
