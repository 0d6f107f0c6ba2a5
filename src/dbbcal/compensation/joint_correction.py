"""Compensation: joint commands that make the calibrated robot do what was asked.

A controller only takes joint commands, so an identified model is used by inverting it
(the paper's Newton-Raphson step): for each target the joints ``q`` are found such that
the *calibrated* model reaches the pose (or position) the target asks for, starting from
the nominal command. Two ways to give the targets:

* :func:`compensate_poses`: Cartesian poses (N, 4, 4) or positions (N, 3), mm;
* :func:`compensate_program`: the nominal joint commands of a program; the targets are
  what the *nominal* model promised at those commands (``nominal.fk(q)``).

Full poses are solved by ``dbbcal.kinematics.ik.solve_ik_detailed`` seeded at the
nominal commands: damped Newton whose damping vanishes near the solution, so the last
iterations are plain Newton-Raphson steps ``dq = J^+ e`` with the joint Jacobian J,
converging quadratically to ``tol_mm`` / ``tol_rad``. Positions only are solved for the
minimum-norm correction (:func:`_min_norm_position`). Every point that cannot be corrected
is named with its reason (out of reach, joint limit, singular, did not converge, near a
singularity, correction above a bound).

Joint programs are read and written by :mod:`dbbcal.compensation.program_csv`
(:class:`JointProgram`, :func:`read_program_csv`, :func:`write_program_csv`, re-exported
here).

Safety (docs/method.md, section 5): rows beyond the joint limits are bad input
(:func:`check_joint_limits`); a point near a singularity (:data:`SINGULAR_TOL`), or whose
correction exceeds :data:`MAX_CORRECTION_DEG` or :data:`CORRECTION_RATIO` times the
minimum-norm linear estimate, is refused and named. Position-only compensation takes the
minimum-norm joint correction; :func:`measures_orientation` says from a model's metadata
whether its data measured orientation at all.
"""

from __future__ import annotations

import numpy as np

from dbbcal.compensation.compensation_result import CompensationResult
from dbbcal.compensation.program_csv import JointProgram, read_program_csv, write_program_csv
from dbbcal.errors import InputError
from dbbcal.kinematics.ik import _rotation_weight, solve_ik_detailed
from dbbcal.kinematics.ik_newton import pose_errors
from dbbcal.kinematics.transforms import rotation_log

__all__ = [
    "CORRECTION_RATIO",
    "MAX_CORRECTION_DEG",
    "SINGULAR_TOL",
    "CompensationResult",
    "JointProgram",
    "check_joint_limits",
    "compensate_poses",
    "compensate_program",
    "measures_orientation",
    "program_targets",
    "read_program_csv",
    "write_program_csv",
]

SINGULAR_TOL = 0.02
"""Smallest singular value of the scaled joint Jacobian below which a point is refused.

The Jacobian's position rows are divided by the rotation weight ``w`` (half the reach
bound, mm) and prismatic columns multiplied by ``w``, so it is dimensionless; a scaled
pose change ``e`` then needs up to ``|e| / s_min`` rad of joint motion. At 0.02 a model
change of 0.1 mm or 0.01 deg can need about 0.5 deg (:data:`MAX_CORRECTION_DEG`); for a
spherical wrist ``s_min`` is about ``0.55 sin(q5)``, so full-pose compensation refuses
``|q5|`` below about 2 deg. Position-only compensation uses the position rows only, which
a wrist singularity does not affect."""

MAX_CORRECTION_DEG = 0.5
"""Largest joint correction accepted by default, deg (mm for a prismatic joint): a
kinematic calibration of an industrial arm corrects joints by hundredths of a degree; a
larger correction means a wild model, a wrong nominal robot or a branch change."""

CORRECTION_RATIO = 10.0
"""A correction larger than this many times the minimum-norm linear estimate
``J^+ e`` (the joint motion the model's pose change at that point needs) is refused: the
solver then went to another branch or far along a nonlinear valley."""

ORIENTATION_KINDS = frozenset({"pose"})
"""Observation kinds (model metadata ``observation_kinds``) that measured orientation."""


def measures_orientation(model) -> bool | None:
    """Whether the data ``model`` was identified from measured tool orientation.

    From its metadata's ``observation_kinds`` (e.g. ``["dbb"]``, ``["xy", "axis"]``,
    ``["pose"]``): True if any is in :data:`ORIENTATION_KINDS`, False if none is, None
    when the metadata does not say (a model without a ``[calibration]`` table).
    """
    kinds = model.metadata.get("observation_kinds")
    if kinds is None:
        return None
    if isinstance(kinds, str) or not all(isinstance(k, str) for k in kinds):
        raise InputError(f"[calibration] observation_kinds = {kinds!r}: give an array of "
                         'strings, e.g. ["dbb"]')
    return any(k in ORIENTATION_KINDS for k in kinds)


def check_joint_limits(model, q, names=None, source: str = "") -> None:
    """InputError naming every row of ``q`` (N, n) rad with a joint outside ``model``'s
    limits (up to 10 shown), e.g. ``row 2: q1 = 500 deg outside [-170, 170] deg``.

    A command beyond a limit is not a program the controller can run, and correcting it
    would fold it by whole turns into a different motion.
    """
    q = np.atleast_2d(np.asarray(q, dtype=float))
    lim = model.limits
    out = (q < lim[:, 0]) | (q > lim[:, 1])
    rows = np.flatnonzero(out.any(axis=1))
    if rows.size == 0:
        return
    labels = [str(n) for n in names] if names is not None else [
        f"row {i + 1}" for i in range(q.shape[0])]

    def show(j, v):
        return f"{v:.6g} mm" if model.prismatic[j] else f"{np.degrees(v):.6g} deg"

    parts = []
    for i in rows[:10]:
        bad = ", ".join(f"q{j + 1} = {show(j, q[i, j])} outside [{show(j, lim[j, 0])}, "
                        f"{show(j, lim[j, 1])}]" for j in np.flatnonzero(out[i]))
        parts.append(f"{labels[i]}: {bad}")
    more = "" if rows.size <= 10 else f"; and {rows.size - 10} more row(s)"
    where = f"{source}: " if source else ""
    raise InputError(f"{where}{rows.size} of {q.shape[0]} point(s) command joints beyond "
                     f"the robot's limits: {'; '.join(parts)}{more}. Bring them within the "
                     "limits (the robot cannot run them as written)")


def _scaled_jacobian(model, q, position_only: bool, w: float, scale: np.ndarray):
    """(N, 3|6, n) joint Jacobian, position rows / w, columns * scale (dimensionless)."""
    jac = model.joint_jacobian(q).copy()
    jac[:, :3] /= w
    jac *= scale[None, None, :]
    return jac[:, :3] if position_only else jac


def _linear_estimate(jac: np.ndarray, err: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Smallest singular values (N,) of ``jac`` (N, m, n) and the norms (N,) of the
    minimum-norm linear corrections ``J^+ e`` for ``err`` (N, m).

    The singular values come from the eigenvalues of the smaller Gram matrix, which are
    accurate to about 1e-16 of the largest: where the smallest is below 1e-8 of the
    largest (condition above 1e4) they, and ``J^+ e``, are taken from the SVD instead.
    Square well-conditioned rows solve ``J d = e`` (LU), the others use ``pinv``.
    """
    m, n = jac.shape[1:]
    jt = jac.transpose(0, 2, 1)
    ev = np.linalg.eigvalsh(jac @ jt if m < n else jt @ jac)
    sigma = np.sqrt(np.maximum(ev[:, 0], 0.0))
    fast = ev[:, 0] > 1e-8 * ev[:, -1]
    needed = np.empty(jac.shape[0])
    if m == n and np.any(fast):
        needed[fast] = np.linalg.norm(
            np.linalg.solve(jac[fast], err[fast][..., None])[..., 0], axis=1)
    else:
        fast = np.zeros_like(fast)
    slow = ~fast
    if np.any(slow):
        sigma[slow] = np.linalg.svd(jac[slow], compute_uv=False)[:, -1]
        needed[slow] = np.linalg.norm(
            np.einsum("nij,nj->ni", np.linalg.pinv(jac[slow]), err[slow]), axis=1)
    return sigma, needed


def _min_norm_position(model, tgt, seed, w, scale, tol_mm, max_iter):
    """Joints nearest the seed (scaled norm) whose tool point reaches ``tgt`` (N, 3).

    Iterates ``d <- J^+ (e + J d)`` on ``d = (q - seed) / scale``: each step is the
    minimum-norm solution of the constraint linearised at the current point, and a fixed
    point (``e = 0``, ``d = J^+ J d``) lies in the row space of J, the first-order
    condition of ``min |d|`` subject to reaching the target. Steps that raise the error
    are halved. Returns (q, converged).
    """
    q = seed.copy()
    d = np.zeros_like(seed)
    err = np.linalg.norm(tgt - model.fk_positions(q), axis=1)
    done = np.zeros(len(q), bool)
    active = np.arange(len(q))
    for _ in range(max_iter):
        if active.size == 0:
            break
        qa = q[active]
        jac = _scaled_jacobian(model, qa, True, w, scale)
        e = (tgt[active] - model.fk_positions(qa)) / w
        d_new = np.einsum("nij,nj->ni", np.linalg.pinv(jac),
                          e + np.einsum("nij,nj->ni", jac, d[active]))
        step = d_new - d[active]
        t = np.ones(active.size)
        for _ in range(12):
            q_try = seed[active] + (d[active] + t[:, None] * step) * scale
            err_try = np.linalg.norm(tgt[active] - model.fk_positions(q_try), axis=1)
            worse = (err_try > err[active]) & (err_try > tol_mm)
            if not worse.any():
                break
            t = np.where(worse, t / 2, t)
        d[active] += t[:, None] * step
        q[active] = q_try
        err[active] = err_try
        moved_mm = w * np.linalg.norm(t[:, None] * step, axis=1)
        finished = (err_try <= tol_mm) & (moved_mm <= tol_mm)
        done[active[finished]] = True
        active = active[~finished]
    return q, err <= tol_mm


def compensate_poses(calibrated, targets, q_seed, *, position_only: bool = False,
                     tol_mm: float = 1e-9, tol_rad: float = 1e-9, max_iter: int = 100,
                     respect_limits: bool = True, names=None,
                     max_correction_deg: float | None = MAX_CORRECTION_DEG,
                     singular_tol: float = SINGULAR_TOL,
                     correction_ratio: float | None = CORRECTION_RATIO,
                     q_start=None, restarts: int = 8) -> CompensationResult:
    """Joint commands with which the calibrated model reaches ``targets``.

    Parameters
    ----------
    calibrated:
        The identified :class:`~dbbcal.RobotModel`.
    targets:
        (N, 4, 4) poses, or (N, 3) positions with ``position_only``, mm.
    q_seed:
        (N, n) or (n,) starting joints (the nominal commands), rad.
    position_only:
        Match the tool-point position only; the orientation is left free and the
        minimum-norm joint correction is taken (joints scaled as in
        :data:`SINGULAR_TOL`). Otherwise the full pose is matched by
        ``solve_ik_detailed`` seeded at ``q_seed``.
    tol_mm, tol_rad, max_iter, respect_limits:
        Solver tolerances, iteration cap, and whether corrected joints must lie within
        the limits.
    names:
        Optional (N,) labels used in the failure list.
    max_correction_deg, singular_tol, correction_ratio:
        The safety checks (see :data:`MAX_CORRECTION_DEG`, :data:`SINGULAR_TOL`,
        :data:`CORRECTION_RATIO`); a point failing one is not ok and its reason says
        which. ``None`` (or 0 for ``singular_tol``) switches a check off.
    restarts:
        Random restarts of the inverse kinematics for points its first pass leaves
        unsolved (``solve_ik_detailed``'s); 0 leaves them failed, so that a batch's
        results do not depend on which points share it.
    q_start:
        Optional (N, n) or (n,) joints where the full-pose iteration starts (a better
        guess than ``q_seed``, e.g. interpolated from solved neighbours; whole turns are
        then chosen nearest it, so it must lie near ``q_seed``); ``q_seed`` stays the
        nominal command the corrections and the safety checks refer to. None starts at
        ``q_seed``.
    """
    tgt = _target_array(targets, position_only)
    n_pts = tgt.shape[0]
    labels = [str(n) for n in names] if names is not None else [f"#{i}" for i in range(n_pts)]
    if len(labels) != n_pts:
        raise InputError(f"{len(labels)} names for {n_pts} targets.")
    seed = np.asarray(q_seed, dtype=float)
    seed = np.broadcast_to(seed, (n_pts, calibrated.n_joints)).copy()
    w = _rotation_weight(calibrated)
    scale = np.where(calibrated.prismatic, w, 1.0)
    sigma_min, needed = _estimate_at_seed(calibrated, seed, tgt, position_only, w, scale)
    start = seed
    if q_start is not None:
        start = np.broadcast_to(np.asarray(q_start, dtype=float), seed.shape).copy()
    q, ok, reasons = _solve_targets(calibrated, tgt, seed, start, w, scale, position_only,
                                    tol_mm=tol_mm, tol_rad=tol_rad, max_iter=max_iter,
                                    respect_limits=respect_limits, restarts=restarts)
    pos_err, rot_err = _reach_errors(calibrated, q, tgt, position_only)
    if respect_limits:
        _refuse_beyond_limits(calibrated.limits, q, ok, reasons)
    floor = 10.0 * (tol_mm / w + (0.0 if position_only else tol_rad))
    _refuse_unsafe(calibrated.prismatic, q - seed, scale, floor, sigma_min, needed, ok, reasons,
                   singular_tol=singular_tol, max_correction_deg=max_correction_deg,
                   correction_ratio=correction_ratio)
    return CompensationResult(q=q, q_nominal=seed, pos_err_mm=pos_err, rot_err_rad=rot_err,
                              ok=ok, reasons=reasons, names=labels, sigma_min=sigma_min,
                              needed_rad=needed, position_only=position_only)


def _target_array(targets, position_only: bool) -> np.ndarray:
    """The targets as (N, 3) positions (``position_only``; poses give their translation)
    or (N, 4, 4) poses (one (4, 4) pose becomes a batch of one), mm."""
    tgt = np.asarray(targets, dtype=float)
    if position_only:
        tgt = tgt.reshape(-1, 3) if tgt.shape[-1] == 3 and tgt.ndim <= 2 else tgt
        if tgt.ndim == 3:
            tgt = tgt[:, :3, 3]
    elif tgt.ndim == 2:
        tgt = tgt[None]
    return tgt


def _estimate_at_seed(calibrated, seed, tgt, position_only, w, scale):
    """(smallest singular value (N,), minimum-norm linear correction (N,), scaled rad) from
    the solver's errors and Jacobian at the seed (one set of frames), scaled: position rows
    / w, prismatic columns * w (the solver weighs orientation rows * w instead). With fewer
    joints than matched components the singular value measures how independent the
    joints' motions are."""
    _, _, e0, jac0 = pose_errors(calibrated, seed, tgt, position_only, w)
    e0 = e0 / w
    jac0 = jac0 * (scale / w)[None, None, :]
    return _linear_estimate(jac0, e0)


def _solve_targets(calibrated, tgt, seed, start, w, scale, position_only, *, tol_mm,
                   tol_rad, max_iter, respect_limits, restarts):
    """Joints (N, n) rad, solved flags (N,) and failure reasons (N,) for the targets.

    Positions: the minimum-norm correction from ``seed``, the points it leaves unsolved
    diagnosed (and tried) by the damped solver. Poses: ``solve_ik_detailed`` from ``start``.
    """
    reasons = [""] * tgt.shape[0]
    if position_only:
        q, ok = _min_norm_position(calibrated, tgt, seed, w, scale, tol_mm, max_iter)
        if not ok.all():   # diagnose (and try) the others with the damped solver
            bad = np.flatnonzero(~ok)
            r = solve_ik_detailed(calibrated, tgt[bad], seed[bad], position_only=True,
                                  tol_mm=tol_mm, max_iter=max_iter,
                                  respect_limits=respect_limits, restarts=restarts)
            q[bad] = np.where(r.converged[:, None], r.q, q[bad])
            ok[bad] = r.converged
            for k, i in enumerate(bad):
                reasons[i] = r.reasons[k]
        return q, ok, reasons
    res = solve_ik_detailed(calibrated, tgt, start, position_only=False, tol_mm=tol_mm,
                            tol_rad=tol_rad, max_iter=max_iter,
                            respect_limits=respect_limits, restarts=restarts)
    q, ok = res.q, np.asarray(res.converged, bool).copy()
    reasons = [r if not k else "" for r, k in zip(res.reasons, ok, strict=True)]
    return q, ok, reasons


def _reach_errors(calibrated, q, tgt, position_only):
    """(position error mm (N,), orientation error rad (N,), zeros for positions only) of
    the calibrated model at ``q`` (N, n) against the targets."""
    fk = calibrated.fk(q)
    if position_only:
        return np.linalg.norm(fk[:, :3, 3] - tgt, axis=1), np.zeros(tgt.shape[0])
    pos_err = np.linalg.norm(fk[:, :3, 3] - tgt[:, :3, 3], axis=1)
    rot_err = np.linalg.norm(
        rotation_log(tgt[:, :3, :3] @ np.swapaxes(fk[:, :3, :3], 1, 2)), axis=1)
    return pos_err, rot_err


def _refuse_beyond_limits(lim, q, ok, reasons) -> None:
    """Mark solved points whose joints ``q`` (N, n) lie beyond ``lim`` (n, 2) (by more than
    1e-12) as "joint limit", in place in ``ok`` and ``reasons``."""
    out = np.any((q < lim[:, 0] - 1e-12) | (q > lim[:, 1] + 1e-12), axis=1)
    for i in np.flatnonzero(out & ok):
        ok[i] = False
        reasons[i] = "joint limit"


def _refuse_unsafe(prismatic, dq, scale, floor, sigma_min, needed, ok, reasons, *,
                   singular_tol, max_correction_deg, correction_ratio) -> None:
    """The safety checks on the points the solver corrected, in place in ``ok``/``reasons``.

    ``dq`` (N, n) the corrections (rad, mm), ``scale`` (n,) the joint scaling, ``floor``
    the solver tolerance's share of a correction (scaled rad); ``sigma_min``, ``needed``
    (N,) from :func:`_linear_estimate`. A check set to None (0 for ``singular_tol``) is off.
    """
    n_pts = dq.shape[0]
    dz = np.linalg.norm(dq / scale, axis=1)
    shown = np.where(prismatic, dq, np.degrees(dq))
    jmax = np.argmax(np.abs(shown), axis=1)
    largest = shown[np.arange(n_pts), jmax]
    near_singular = (sigma_min < singular_tol) if singular_tol else np.zeros(n_pts, bool)
    too_large = (np.abs(largest) > max_correction_deg if max_correction_deg is not None
                 else np.zeros(n_pts, bool))
    off_ratio = (dz > correction_ratio * needed + floor / np.maximum(sigma_min, 1e-12)
                 if correction_ratio is not None else np.zeros(n_pts, bool))
    for i in np.flatnonzero(ok & (near_singular | too_large | off_ratio)):
        why = []
        if near_singular[i]:
            why.append(f"near a singularity (smallest singular value of the scaled joint "
                       f"Jacobian {sigma_min[i]:.3g} < {singular_tol:g})")
        j = int(jmax[i])
        if too_large[i]:
            unit = "mm" if prismatic[j] else "deg"
            why.append(f"correction of joint {j + 1} {shown[i, j]:+.4g} {unit} exceeds the "
                       f"bound {max_correction_deg:g} {unit}")
        if off_ratio[i]:
            why.append(f"correction {np.degrees(dz[i]):.4g} deg is "
                       f"{dz[i] / max(needed[i], 1e-300):.3g} times the "
                       f"{np.degrees(needed[i]):.3g} deg the model's change at this point "
                       f"needs (bound {correction_ratio:g}x)")
        ok[i] = False
        reasons[i] = "; ".join(why)


def compensate_program(nominal, calibrated, q_nominal, *, position_only: bool = False,
                       names=None, check_limits: bool = True, **options
                       ) -> CompensationResult:
    """Correct a joint program: reach with ``calibrated`` what ``nominal`` promised.

    ``q_nominal`` (N, n) rad are the program's commands; the targets are
    ``nominal.fk(q_nominal)`` (full poses, or positions with ``position_only``). Rows with
    a joint beyond the nominal limits are bad input (:func:`check_joint_limits`) unless
    ``check_limits`` is False. Options as in :func:`compensate_poses`.
    """
    q, targets = program_targets(nominal, calibrated, q_nominal, names=names,
                                 check_limits=check_limits, position_only=position_only)
    return compensate_poses(calibrated, targets, q, position_only=position_only, names=names,
                            **options)


def program_targets(nominal, calibrated, q_nominal, *, names=None, check_limits: bool = True,
                    position_only: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """``(q (N, n) rad, targets)`` of a joint program ``q_nominal`` ((N, n) or (n,) rad):
    the poses ``nominal`` promised at those commands, (N, 4, 4) mm, or (N, 3) positions with
    ``position_only``. Raises :class:`~dbbcal.errors.InputError` when the program's or a
    model's joint count differs, or (``check_limits``) a row is beyond the nominal limits
    (:func:`check_joint_limits`)."""
    q = np.asarray(q_nominal, dtype=float)
    if q.ndim == 1:
        q = q[None]
    if q.shape[1] != nominal.n_joints or calibrated.n_joints != nominal.n_joints:
        raise InputError(f"the program has {q.shape[1]} joints; the models have "
                         f"{nominal.n_joints} and {calibrated.n_joints}.")
    if check_limits:
        check_joint_limits(nominal, q, names)
    targets = nominal.fk(q)
    if position_only:
        targets = targets[:, :3, 3]
    return q, targets
