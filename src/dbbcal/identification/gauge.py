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

Pose data in an instrument's frame see none (each station's placement moves with the
cell, as the centre balls do: ``PoseBlock.moved_station``); pose data in the base frame
see every one. Position data (``xy``/``xyz``) and interferometer lines are referred to the
base frame and see some rigid motions: then only the rigid directions the data leave free
are fixed
(:func:`free_rigid_directions`). A rigid twist ``(omega, t)`` (rotation about the base
origin, translation) moves a tool position by ``omega x p + t``; it changes a position
reading by that, a line reading ``u . (p - o) + zero`` by ``u . (omega x p + t)`` (its
zero refitted: a line whose points lie on it sees none of the six, ``u . (omega x p) =
omega . (o x u)`` is constant along it), and a DBB reading not at all (the centre balls
move with it). The twist's columns (rotations scaled by the RMS radius of the campaign's
poses about their centroid, so every column is mm at the calibrated poses) are projected
off each block's own zero and decomposed by SVD; a direction is determined by the data
when its standard error at the bar's constant accuracy (0.7 um per reading, the floor
the position and line readings get) is below the tolerance of the combinations: the
``max_std_mm`` the identification ran with (``--max-std``, ``CalibrationConfig.max_std_mm``,
``CalibrationConfig.max_std_mm``; default
:data:`~dbbcal.identification.combinations.DEFAULT_MAX_STD_MM`), so that a rigid direction
counts as determined by the same standard as a kinematic combination. The others are free: the
best-fit rigid displacement is then minimised over the free directions only (Gauss-Newton
on the linearised rigid motion, composed onto the base frame), centre balls moved with it
and line zeros refitted, so that no reading changes by more than the free directions'
own sensitivity (reported as ``readings_change_rms_mm``). With all six free this is the
Kabsch fit above; with none free nothing is changed.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from dbbcal.identification.blocks import AxisBlock, DbbBlock
from dbbcal.identification.combinations import DEFAULT_MAX_STD_MM
from dbbcal.identification.noise import BAR_SPEC_CONSTANT_MM
from dbbcal.identification.observations import ObservationModel
from dbbcal.kinematics.transforms import matrix_to_rpy, xyz_rpy_to_matrix

__all__ = ["best_rigid", "fix_gauge", "free_rigid_directions", "predict_full"]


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


def _skew(p: np.ndarray) -> np.ndarray:
    """(N, 3, 3) cross-product matrices of (3, N) points: ``_skew(p)[i] @ w = p_i x w``."""
    z = np.zeros(p.shape[1])
    return np.stack([np.stack([z, -p[2], p[1]], axis=-1),
                     np.stack([p[2], z, -p[0]], axis=-1),
                     np.stack([-p[1], p[0], z], axis=-1)], axis=1)


def _twist_rows(p: np.ndarray, radius: float) -> np.ndarray:
    """(N, 3, 6) derivative of (3, N) positions by the scaled twist (omega radius, t)."""
    g = np.zeros((p.shape[1], 3, 6))
    g[:, :, :3] = -_skew(p) / radius
    g[:, :, 3:] = np.eye(3)
    return g


def free_rigid_directions(obs, positions: np.ndarray, radius: float,
                          max_std_mm: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The rigid directions the data of ``obs`` do not determine (module docstring).

    ``positions`` (3, N) the tool positions of the model at the campaign's poses,
    ``radius`` the rotation scale (mm), ``max_std_mm`` the tolerance (default
    :data:`~dbbcal.identification.combinations.DEFAULT_MAX_STD_MM`). Returns
    ``(free (6, f), std (6,))``: an orthonormal basis of the free scaled twists
    (omega radius, t) and the standard errors (mm) of the six SVD
    directions at the bar's constant accuracy (inf where the data see nothing).
    """
    tol = DEFAULT_MAX_STD_MM if max_std_mm is None else float(max_std_mm)
    rows = []
    for b, ps in zip(obs.blocks, obs._pose_slices, strict=True):
        if isinstance(b, DbbBlock) or getattr(b, "placed", False):
            continue                    # a centre ball or a station moves with the cell
        g = _twist_rows(positions[:, ps], radius)
        if isinstance(b, AxisBlock):
            a = np.einsum("k,nkj->nj", b.direction, g)
            a = a - a.mean(axis=0)                   # the line's zero absorbs a constant
        else:
            nc = b.n_comp
            a = g[:, :nc].transpose(1, 0, 2).reshape(-1, 6)
        rows.append(a)
    if not rows:
        return np.eye(6), np.full(6, np.inf)
    _, s, vt = np.linalg.svd(np.vstack(rows), full_matrices=True)
    s = np.concatenate([s, np.zeros(6 - s.size)])
    with np.errstate(divide="ignore"):
        std = np.where(s > 0, BAR_SPEC_CONSTANT_MM / np.where(s > 0, s, 1.0), np.inf)
    return vt[~(std < tol)].T.copy(), std


def _restricted_rigid(p_from: np.ndarray, p_to: np.ndarray, free: np.ndarray,
                      radius: float, n_iter: int = 10) -> tuple[np.ndarray, np.ndarray]:
    """The rigid motion ``x -> R x + t`` minimising ``sum ||R p_from + t - p_to||^2`` over
    twists in the span of ``free`` (6, f) only: Gauss-Newton, each step a twist of the
    span composed on the left (rotation by Rodrigues' formula)."""
    r = np.eye(3)
    t = np.zeros(3)
    for _ in range(n_iter):
        q = r @ p_from + t[:, None]
        d = (p_to - q).T.reshape(-1)
        a = _twist_rows(q, radius).reshape(-1, 6) @ free
        step = np.linalg.lstsq(a, d, rcond=None)[0]
        xi = free @ step
        dr = Rotation.from_rotvec(xi[:3] / radius).as_matrix()
        r, t = dr @ r, dr @ t + xi[3:]
        if np.abs(xi).max() < 1e-13 * max(1.0, float(np.abs(p_to).max())):
            break
    return r, t


def predict_full(obs, full_params: np.ndarray, nuisance: np.ndarray,
                 ext: np.ndarray | None = None) -> np.ndarray:
    """(m,) readings predicted with a full robot parameter vector (base frame included)
    and the extensions' values ``ext`` (default their start)."""
    o = ObservationModel(obs.robot.with_params(full_params), obs.blocks, columns=obs.columns,
                         bar_offset=obs.bar_offset, extensions=obs.extensions)
    x = o.x0()
    if ext is not None:
        x[o.n_robot:] = ext
    return o.predict(x, nuisance)


def _positions_full(obs, full_params: np.ndarray, ext: np.ndarray | None) -> np.ndarray:
    """(3, N) tool positions with a full robot parameter vector and the extensions'
    values (their joint offsets included)."""
    if not obs.extensions or ext is None:
        return obs._positions(full_params)
    x = np.concatenate([np.asarray(full_params)[obs.columns], ext])
    q = obs.effective_joints(x)
    return obs._positions(full_params, None if q is obs.q else q, obs.points_at(x))


def fix_gauge(obs, full_params: np.ndarray, nuisance: np.ndarray,
              max_std_mm: float | None = None, ext: np.ndarray | None = None,
              sampling=None) -> tuple[np.ndarray, np.ndarray, dict]:
    """Map a calibrated model rigidly onto the nominal over a stated set of poses: the
    sampling of the validity domain (``sampling``, a
    :class:`~dbbcal.identification.domain_sampling.DomainSampling`: its geometric model's
    positions, the extensions' joint offsets, which a rigid motion of the cell does not
    change, left out), or the campaign's poses when it is None or empty.

    ``max_std_mm``: the tolerance below which a rigid direction counts as determined by
    the position or interferometer data (default
    :data:`~dbbcal.identification.combinations.DEFAULT_MAX_STD_MM`; the identification passes
    its own); ``ext`` the extensions' values at the solution (held: a rigid motion of the
    cell does not change them). Returns ``(full parameter vector, nuisance, info)``;
    ``info`` gives the
    rigid motion removed (rotation angle deg, translation mm), the RMS non-rigid
    displacement left and the tolerance used.
    """
    on_domain = sampling is not None and sampling.q.shape[0] >= 3
    p_n = obs._positions(obs.robot.params)
    p_c = _positions_full(obs, full_params, ext)
    # the rotation scale of the twists: the RMS radius of the campaign's poses
    centred = p_n - p_n.mean(axis=1, keepdims=True)
    radius = float(np.sqrt(np.mean(np.sum(centred * centred, axis=0)))) or 1.0
    free_c = p_c
    if on_domain:
        p_n = obs.robot.fk_positions(sampling.q).T
        p_c = obs.robot.with_params(full_params).fk_positions(sampling.q).T

    tol = DEFAULT_MAX_STD_MM if max_std_mm is None else float(max_std_mm)
    free, std = free_rigid_directions(obs, free_c, radius, max_std_mm=tol)
    determined = 6 - free.shape[1]
    if determined == 6:
        return full_params, nuisance, {
            "applied": False, "determined_directions": 6, "max_std_mm": tol,
            "reason": "the position or interferometer data determine every rigid motion of "
                      "the base frame (standard errors " + ", ".join(
                          f"{1e3 * x:.3g}" for x in std) + " um): nothing is free"}
    if determined == 0:
        r, t = best_rigid(p_c, p_n)
    else:
        r, t = _restricted_rigid(p_c, p_n, free, radius)
    full = _compose_onto_base(obs.robot, full_params, r, t)
    nu, other, change = _move_setups(obs, full_params, nuisance, full, r, t, ext)
    p_g = (obs.robot.with_params(full).fk_positions(sampling.q).T if on_domain
           else _positions_full(obs, full, ext))
    info = _gauge_info(r, t, np.linalg.norm(p_g - p_n, axis=0), on_domain, determined, tol)
    if on_domain:
        info["sampling"] = sampling.to_json_dict()
    if other.any():
        info["rule"] += ("; only over the rigid directions the position or interferometer "
                         "data leave free (line zeros refitted)")
        info["readings_change_rms_mm"] = float(np.sqrt(np.mean(change * change)))
    return full, nu, info


def _compose_onto_base(robot, full_params: np.ndarray, r: np.ndarray,
                       t: np.ndarray) -> np.ndarray:
    """The full parameter vector with the rigid motion ``x -> r x + t`` (r (3, 3), t (3,)
    mm) composed onto its base frame (xyz mm, rpy rad)."""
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
    return full


def _move_setups(obs, full_params, nuisance, full, r, t, ext):
    """The nuisance after the rigid motion: centre balls and pose stations moved with it,
    line zeros refitted (least squares). Returns (nuisance (K,), (m,) mask of the non-DBB readings,
    their change (mm) from ``full_params`` to ``full``)."""
    nu = np.array(nuisance, dtype=float)
    for _, ns, members in obs._setups:
        b = obs.blocks[members[0]]
        if isinstance(b, DbbBlock):
            nu[ns] = r @ nu[ns] + t
        elif getattr(b, "placed", False):             # a station: T_s g^-1
            nu[ns] = b.moved_station(nu[ns], r, t)
    before = predict_full(obs, full_params, nuisance, ext)
    after = predict_full(obs, full, nu, ext)
    other = np.zeros(obs.n_rows, bool)
    for b, rs, ns in zip(obs.blocks, obs._row_slices, obs._nuis_slices, strict=True):
        if isinstance(b, AxisBlock):                 # its zero refitted (least squares)
            nu[ns] += float(np.mean(before[rs] - after[rs]))
        if not isinstance(b, DbbBlock):
            other[rs] = True
    change = (predict_full(obs, full, nu, ext) - before)[other]
    return nu, other, change


def _gauge_info(r: np.ndarray, t: np.ndarray, disp: np.ndarray, on_domain: bool,
                determined: int, tol: float) -> dict:
    """``fix_gauge``'s info: the rule, the rigid motion removed (deg, mm) and the RMS of
    the displacements ``disp`` (N,) mm left against the nominal."""
    angle = float(np.degrees(np.arccos(np.clip((np.trace(r) - 1.0) / 2.0, -1.0, 1.0))))
    where = ("a stated sampling of the validity domain" if on_domain
             else "the campaign's poses")
    return {
        "applied": True,
        "rule": "zero best-fit rigid displacement of the calibrated model against the "
                f"nominal over {where} (composed onto the base frame; centre balls moved "
                "with it): absolute placement is not what DBB data determine",
        "note": "the rigid placement of the model is not determined by these data: it is "
                "placed where the nominal model is, on average over the poses stated; "
                "only a registration to the cell (positions in the base frame) can "
                "determine it",
        "over": "validity domain sampling" if on_domain else "campaign poses",
        "rotation_removed_deg": angle,
        "translation_removed_mm": float(np.linalg.norm(t)),
        "rms_displacement_vs_nominal_mm": float(np.sqrt(np.mean(disp * disp))),
        "determined_directions": determined,
        "max_std_mm": tol,
    }
