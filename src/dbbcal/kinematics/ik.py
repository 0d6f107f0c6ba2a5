"""Inverse kinematics: batched damped Newton (Levenberg-Marquardt) nearest to a seed.

For every target the iteration solves the damped step

    dq = argmin ||J dq - e||^2 + lam s_1^2 ||dq||^2,   e = [p_t - p, w * log(R_t R^T)]

where J is the geometric joint Jacobian (angular rows scaled by the length ``w``, so that
millimetres and radians weigh alike) and s_1 its largest singular value (the damped
normal system solved in batch, by SVD where it is ill conditioned:
:func:`~dbbcal.kinematics.ik_newton.damped_step`),
and adapts ``lam`` per target: a step that lowers the error is taken and ``lam`` shrinks,
otherwise ``lam`` grows and the step is retried. Near the solution ``lam`` vanishes and
the convergence is quadratic, so targets are met to 1e-9 mm and 1e-9 rad. Joint limits
are respected by projection (clipping) after each step; revolute results are moved by
whole turns to the value nearest the seed that lies within the limits.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dbbcal.errors import InputError, InputTypeError, UnreachableError
from dbbcal.kinematics.chain import workspace
from dbbcal.kinematics.fk import as_joint_array
from dbbcal.kinematics.ik_newton import (
    ActiveRows,
    newton_iteration,
    pose_errors,
    row_norms,
)

TWO_PI = 2.0 * np.pi


@dataclass
class IKResult:
    """Outcome of :func:`solve_ik_detailed` for N targets.

    ``q`` (N, n) joint values (rad; mm for prismatic joints), ``converged`` (N,),
    ``pos_err_mm`` (N,) and ``rot_err_rad`` (N,) remaining errors (``rot_err_rad`` is 0
    with ``position_only``), ``iterations`` (N,), ``reasons`` (N,) "" where converged,
    else "out of reach", "joint limit", "singular" or "did not converge" (+ details).
    """

    q: np.ndarray
    converged: np.ndarray
    pos_err_mm: np.ndarray
    rot_err_rad: np.ndarray
    iterations: np.ndarray
    reasons: list[str]

    @property
    def failed(self) -> np.ndarray:
        return np.flatnonzero(~self.converged)


def _targets(model, target, position_only: bool) -> tuple[np.ndarray, bool]:
    """``target`` as (N, 3) points or (N, 4, 4) poses and whether it was one; InputError
    (a ValueError; InputTypeError for what is not numbers) otherwise."""
    try:
        t = np.asarray(target, dtype=float)
    except (TypeError, ValueError):
        raise InputTypeError(f"targets must be real numbers; got {type(target).__name__}"
                             ) from None
    if position_only:
        single = t.shape == (3,)
        t = t.reshape(-1, 3) if single or (t.ndim == 2 and t.shape[1] == 3) else None
        if t is None:
            raise InputError(f"position targets must have shape (3,) or (N, 3); got "
                             f"{np.shape(target)}")
    else:
        single = t.shape == (4, 4)
        if single:
            t = t[None]
        if t.ndim != 3 or t.shape[1:] != (4, 4):
            raise InputError(f"pose targets must have shape (4, 4) or (N, 4, 4); got "
                             f"{np.shape(target)} (pass position_only=True for (N, 3) points)")
    if not np.all(np.isfinite(t)):
        raise InputError("targets contain NaN or infinite values; expected finite numbers")
    if not position_only:
        r = t[:, :3, :3]
        off = np.abs(np.einsum("nji,njk->nik", r, r) - np.eye(3)).max(axis=(1, 2))
        bad = np.flatnonzero((off > _ROTATION_TOL) | (np.linalg.det(r) <= 0))
        if bad.size:
            raise InputError(f"pose target {int(bad[0])}: its upper-left 3x3 block is not a "
                             f"rotation (R^T R - I up to {off[bad[0]]:.3g}, det "
                             f"{np.linalg.det(r[bad[0]]):.3g}); give rigid transforms.")
    return t, single


_ROTATION_TOL = 1e-6
"""Largest entry of R^T R - I accepted in a pose target (rounding of a written matrix)."""


def reach_bound_mm(model) -> float:
    """An upper bound of the distance from the base origin the tool point can reach."""
    total = float(np.linalg.norm(model.base[:3]) + np.linalg.norm(model.tool[:3]))
    for j in model.joints:
        d = abs(j.d) if j.d is not None else 0.0
        if j.joint_type == "prismatic" and j.limits is not None:
            d = abs(j.d) + max(abs(j.limits[0]), abs(j.limits[1]))
        elif j.joint_type == "prismatic":
            return np.inf
        total += float(np.hypot(j.a, d))
    return total


def _rotation_weight(model) -> float:
    """Length (mm) that makes one radian of orientation error weigh like ``w`` mm (made
    once per model, in its workspace)."""
    return workspace(model).memo("ik_rotation_weight", _weight_of)


def _weight_of(model) -> float:
    return max(reach_bound_mm(model) / 2.0, 1.0) if np.isfinite(reach_bound_mm(model)) else 500.0


def _into_limits(model, q):
    """Revolute values outside the limits moved by whole turns inside where possible."""
    lo, hi = model.limits[:, 0], model.limits[:, 1]
    out = q.copy()
    for k in (-2.0, -1.0, 1.0, 2.0):
        cand = q + k * TWO_PI
        fix = ((out < lo) | (out > hi)) & (cand >= lo) & (cand <= hi) & ~model.prismatic
        out = np.where(fix, cand, out)
    return out


def _nearest_turn(model, q, seed):
    """Shift revolute joints by whole turns to the value nearest the seed within limits."""
    lo, hi = model.limits[:, 0], model.limits[:, 1]
    k0 = np.round((seed - q) / TWO_PI)
    best = q.copy()
    for k in (k0 - 1.0, k0, k0 + 1.0):
        cand = q + k * TWO_PI
        ok = (cand >= lo) & (cand <= hi) & ~model.prismatic[None, :]
        closer = np.abs(cand - seed) < np.abs(best - seed)
        best = np.where(ok & closer, cand, best)
    return best


def solve_ik_detailed(model, target, q0, *, position_only: bool = False, path: bool = False,
                      tol_mm: float = 1e-9, tol_rad: float = 1e-9, max_iter: int = 100,
                      respect_limits: bool = True, restarts: int = 8,
                      diagnose: bool = True) -> IKResult:
    """Solve IK for N targets without raising for unreachable ones; see :func:`solve_ik`.

    ``diagnose=False`` leaves the reasons of the targets that fail as "did not converge"
    (no second solve without limits to tell a joint limit from a target out of reach):
    for callers that read only ``q`` and ``converged``, which it does not change."""
    tgt, _ = _targets(model, target, position_only)
    n_tgt = tgt.shape[0]
    seed, _ = as_joint_array(model, q0, "q0")
    if seed.shape[0] == 1:
        seed = np.repeat(seed, n_tgt, axis=0)
    elif seed.shape[0] != n_tgt:
        raise ValueError(f"q0 must have shape ({model.n_joints},) or ({n_tgt}, "
                         f"{model.n_joints}) for {n_tgt} targets; got {np.shape(q0)}")
    if path and n_tgt > 1:
        res = _solve_path(model, tgt, seed[0], position_only, tol_mm, tol_rad, max_iter,
                          respect_limits)
        return _retry_failed(model, tgt, res.q, res, position_only, tol_mm, tol_rad, max_iter,
                             respect_limits, restarts)
    res = _solve_batch(model, tgt, seed, position_only, tol_mm, tol_rad, max_iter,
                       respect_limits, diagnose=diagnose)
    return _retry_failed(model, tgt, seed, res, position_only, tol_mm, tol_rad, max_iter,
                         respect_limits, restarts)


def _retry_failed(model, tgt, seed, res, position_only, tol_mm, tol_rad, max_iter,
                  respect_limits, restarts) -> IKResult:
    """Retry the targets that failed from seeds scattered around their own seed.

    A damped Newton iteration can stall against a joint limit or crawl along the narrow
    valley of a near-singular wrist; a few deterministic restarts (fixed generator, seed
    + N(0, 0.3 rad), twice the iterations) recover those, and the converged solution
    nearest the seed is kept. Targets that still fail keep their diagnosis.
    """
    rng = np.random.default_rng(20261212)
    lo, hi = model.limits[:, 0], model.limits[:, 1]
    bad = res.failed
    if bad.size == 0 or restarts <= 0:
        return res
    best = np.full(bad.size, np.inf)
    for _ in range(restarts):
        trial_seed = np.clip(seed[bad] + rng.normal(0.0, 0.3, seed[bad].shape), lo, hi)
        r = _solve_batch(model, tgt[bad], trial_seed, position_only, tol_mm, tol_rad,
                         2 * max_iter, respect_limits, diagnose=False)
        q_r = _nearest_turn(model, r.q, seed[bad])
        dist = np.linalg.norm(q_r - seed[bad], axis=1)
        take = r.converged & (dist < best)
        for k in np.flatnonzero(take):
            i = bad[k]
            best[k] = dist[k]
            res.q[i] = q_r[k]
            res.converged[i] = True
            res.pos_err_mm[i] = r.pos_err_mm[k]
            res.rot_err_rad[i] = r.rot_err_rad[k]
            res.iterations[i] += r.iterations[k]
            res.reasons[i] = ""
    return res


def _solve_batch(model, tgt, seed, position_only, tol_mm, tol_rad, max_iter,
                 respect_limits, diagnose=True) -> IKResult:
    n_tgt = seed.shape[0]
    limits = model.limits
    lo, hi = (limits[:, 0], limits[:, 1]) if respect_limits else (-np.inf, np.inf)
    w = _rotation_weight(model)
    q = np.clip(_into_limits(model, seed) if respect_limits else seed, lo, hi)
    e_pos, e_rot, e, jac = pose_errors(model, q, tgt, position_only, w)
    res = IKResult(q, np.zeros(n_tgt, bool), row_norms(e_pos), e_rot,
                   np.zeros(n_tgt, dtype=int), [])
    active = np.arange(n_tgt)
    rows = ActiveRows(active, q[active], e[active], jac[active],
                 np.einsum("ij,ij->i", e, e), res.pos_err_mm.copy(), e_rot.copy(), tgt)
    for _ in range(max_iter):
        # the targets met leave; so do those whose damping grew this large (no step
        # improves their error any more: stop trying)
        going = ~((rows.pos <= tol_mm) & (rows.rot <= tol_rad)) & (rows.lam < 1e6)
        if not going.all():
            rows.keep(going, res, jac)
        if rows.active.size == 0:
            break
        rows.iters += 1
        newton_iteration(model, rows, lo, hi, position_only, w, respect_limits)
    rows.keep(np.zeros(rows.active.size, bool), res, jac)
    pos_err, rot_err = res.pos_err_mm, res.rot_err_rad
    converged = (pos_err <= tol_mm) & (rot_err <= tol_rad)
    q = _nearest_turn(model, q, seed) if respect_limits else q
    if diagnose:
        # smallest singular value of the Jacobian where each failed target stopped
        sing_min = np.full(n_tgt, np.inf)
        bad = np.flatnonzero(~converged)
        if bad.size:
            sing_min[bad] = np.linalg.svd(jac[bad], compute_uv=False)[:, -1]
        reasons = _diagnose(model, tgt, q, converged, sing_min, position_only,
                            respect_limits, pos_err, rot_err, max_iter)
    else:
        reasons = ["" if c else "did not converge" for c in converged]
    return IKResult(q, converged, pos_err, rot_err, res.iterations, reasons)


def _diagnose(model, tgt, q, converged, sing_min, position_only, respect_limits,
              pos_err, rot_err, max_iter) -> list[str]:
    """A reason for every target that did not converge.

    Beyond the reach bound: "out of reach". Otherwise, with limits on, the target is
    solved again without limits from where it stopped: if that converges outside the
    limits the reason is "joint limit" naming the joints and the values they would need.
    Else "singular" when the Jacobian lost rank there, or "did not converge".
    """
    reasons = [""] * len(q)
    bad = np.flatnonzero(~converged)
    if bad.size == 0:
        return reasons
    bound = reach_bound_mm(model)
    pts = tgt if position_only else tgt[:, :3, 3]
    dist = np.linalg.norm(pts[bad] - model.base[:3], axis=1)
    free = None
    if respect_limits:
        free = _solve_batch(model, tgt[bad], q[bad], position_only, 1e-9, 1e-9, max_iter,
                            respect_limits=False, diagnose=False)
    lo, hi = model.limits[:, 0], model.limits[:, 1]
    for k, i in enumerate(bad):
        detail = f"remaining error {pos_err[i]:.3g} mm, {rot_err[i]:.3g} rad"
        if dist[k] > bound:
            reasons[i] = (f"out of reach ({dist[k]:.1f} mm from the base, reach <= "
                          f"{bound:.1f} mm)")
            continue
        if free is not None and free.converged[k]:
            qf = _into_limits(model, free.q[k:k + 1])[0]
            outside = np.flatnonzero((qf < lo) | (qf > hi))
            if outside.size:
                need = ", ".join(
                    f"joint {j + 1} needs {_show(model, j, qf[j])} outside "
                    f"[{_show(model, j, lo[j])}, {_show(model, j, hi[j])}]" for j in outside)
                reasons[i] = f"joint limit ({need})"
                continue
        if sing_min[i] < 1e-9 * max(1.0, bound):
            reasons[i] = f"singular ({detail})"
        elif free is not None and not free.converged[k]:
            reasons[i] = f"out of reach or did not converge ({detail})"
        else:
            reasons[i] = f"did not converge ({detail})"
    return reasons


def _show(model, j, value) -> str:
    return f"{value:.2f} mm" if model.prismatic[j] else f"{np.rad2deg(value):.2f} deg"


def _solve_path(model, tgt, seed0, position_only, tol_mm, tol_rad, max_iter,
                respect_limits) -> IKResult:
    """Continuous path: coarse points solved one after another (each seeded by the
    previous), the rest in one batch seeded by the preceding coarse solution; any point
    whose joints jump away from its neighbour is re-solved seeded by that neighbour."""
    n_tgt = tgt.shape[0]
    stride = max(1, n_tgt // 32)
    coarse = np.arange(0, n_tgt, stride)
    q_coarse = np.empty((coarse.size, model.n_joints))
    prev = seed0[None, :]
    for k, i in enumerate(coarse):
        r = _solve_batch(model, tgt[i:i + 1], prev, position_only, tol_mm, tol_rad, max_iter,
                         respect_limits)
        q_coarse[k] = r.q[0]
        prev = r.q
    seeds = q_coarse[np.searchsorted(coarse, np.arange(n_tgt), side="right") - 1]
    res = _solve_batch(model, tgt, seeds, position_only, tol_mm, tol_rad, max_iter,
                       respect_limits)
    step = np.abs(np.diff(res.q, axis=0)).max(axis=1)
    typical = np.median(step) if step.size else 0.0
    jump_limit = max(10.0 * typical, 1e-3)
    for i in np.flatnonzero(step > jump_limit) + 1:
        r = _solve_batch(model, tgt[i:i + 1], res.q[i - 1:i], position_only, tol_mm, tol_rad,
                         max_iter, respect_limits)
        if r.converged[0] or not res.converged[i]:
            res.q[i] = r.q[0]
            res.converged[i] = r.converged[0]
            res.pos_err_mm[i] = r.pos_err_mm[0]
            res.rot_err_rad[i] = r.rot_err_rad[0]
            res.reasons[i] = r.reasons[0]
    return res


def solve_ik(model, target, q0, *, position_only: bool = False, path: bool = False,
             tol_mm: float = 1e-9, tol_rad: float = 1e-9, max_iter: int = 100,
             respect_limits: bool = True, restarts: int = 8) -> np.ndarray:
    """Joint solution(s) nearest the seed ``q0`` that reach ``target``.

    Parameters
    ----------
    target:
        Tool poses (4, 4) or (N, 4, 4), mm; or tool-point positions (3,) or (N, 3) with
        ``position_only=True`` (the orientation is then free).
    q0:
        Seed (n,) for all targets, or one seed per target (N, n), rad.
    path:
        Treat the targets as a continuous path: each point is seeded by the solution of
        the previous one (``q0`` seeds the first), so the joints stay on one branch.
    tol_mm, tol_rad:
        Convergence tolerances on the position and orientation errors.
    respect_limits:
        Keep the joints within the model's limits.
    restarts:
        How many times targets that fail are retried from seeds scattered around their
        own seed (deterministic); 0 disables it.

    Returns
    -------
    (n,) or (N, n) joint values.

    Raises
    ------
    UnreachableError
        Naming the targets not reached and why ("out of reach", "joint limit",
        "singular", "did not converge").
    """
    _, single = _targets(model, target, position_only)
    res = solve_ik_detailed(model, target, q0, position_only=position_only, path=path,
                            tol_mm=tol_mm, tol_rad=tol_rad, max_iter=max_iter,
                            respect_limits=respect_limits, restarts=restarts)
    if not np.all(res.converged):
        bad = res.failed
        raise UnreachableError(bad, [res.reasons[i] for i in bad])
    return res.q[0] if single else res.q


def ik_multistart(model, target, *, position_only: bool = False, n_starts: int = 256,
                  seed: int = 0, prefer=None) -> np.ndarray:
    """A solution for one target when no good seed is known.

    Solves from ``n_starts`` seeded random starts in the joint box (joints without limits:
    [-pi, pi]) and returns the converged solution nearest ``prefer`` (default: the zero
    pose), or raises UnreachableError if none converged. Use it to seed :func:`solve_ik`
    (e.g. the first point of a path).
    """
    t, _ = _targets(model, target, position_only)
    if t.shape[0] != 1:
        raise ValueError("ik_multistart takes one target")
    rng = np.random.default_rng(seed)
    lo = np.where(np.isfinite(model.limits[:, 0]), model.limits[:, 0], -np.pi)
    hi = np.where(np.isfinite(model.limits[:, 1]), model.limits[:, 1], np.pi)
    starts = rng.uniform(np.maximum(lo, -np.pi), np.minimum(hi, np.pi),
                         (n_starts, model.n_joints))
    res = solve_ik_detailed(model, np.repeat(t, n_starts, axis=0), starts,
                            position_only=position_only, restarts=0)
    if not np.any(res.converged):
        reason = max(set(res.reasons), key=res.reasons.count)
        raise UnreachableError([0], [reason])
    ref = np.zeros(model.n_joints) if prefer is None else np.asarray(prefer, dtype=float)
    good = res.q[res.converged]
    return good[np.argmin(np.linalg.norm(good - ref, axis=1))]
