"""Roundness of a measured profile: the paper's RE, LSC, MZC, MCC and MIC.

A *profile* is a set of N points in the circle plane given in polar form about the
nominal centre (the centre ball of the ballbar): ``angle_rad`` (N,) in radians and
``radius_mm`` (N,) in mm. Any angular spacing is accepted. Every fit returns a
:class:`CircleFit`: the centre of the reference circle (mm, relative to the nominal
centre, in the circle plane), its radius, the exact distances of every point from that
centre, and the peak-to-valley roundness ``r_max - r_min`` about that centre.

Methods (ISO 12181-1 / ISO 4291 vocabulary):

* ``paper_re``: the paper's roundness error RE = max(r) - min(r) about the *nominal*
  centre (eq. 3 of the paper with its sign erratum fixed).
* ``lsc``: least-squares circle, a true geometric fit ``min sum (|p_i - c| - R)^2``
  (Gauss-Newton with the radius eliminated) for any spacing; ``lsc_equal_spacing`` is
  the closed-form limacon formula, valid only for equally spaced angles, kept as a check.
* ``mzc``: minimum-zone circle, the two concentric circles of least radial separation
  enclosing the profile.
* ``mcc``: minimum circumscribed circle (smallest circle containing every point).
* ``mic``: maximum inscribed circle (largest circle containing no point).

MZC, MCC and MIC are minimax problems. They are solved by the limacon linear program
(``scipy.optimize.linprog``, HiGHS) about the current centre. The LP's active
constraints name the contact points; the centre equidistant from them (closed form) is
accepted when it passes the exact optimality test (:func:`_certified`: the alternation
criterion for MZC). Otherwise the LP is re-linearised about the new centre until the
linear model predicts no further improvement (a trust region on the step handles
degenerate cases). At that fixed point the linearisation is the
exact first-order model of the distances, so the centre satisfies the exact optimality
conditions; the radii reported are the exact distances about it (no limacon error is
left in the result). MCC is convex, so its fixed point is the global optimum; for MZC
and MIC the fixed point reached from the LSC centre is the optimum for every profile
whose out-of-roundness is small against its radius (see docs/metrology.md). Each LP is
solved on a working set of candidate points that is grown until no point of the full
profile violates the solution (constraint generation), so the LP stays small and the
answer is that of the LP over all N points.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import linprog

from dbbcal.errors import ComputationError, InputError

__all__ = [
    "CircleFit",
    "fit_all",
    "lsc",
    "lsc_equal_spacing",
    "mcc",
    "mic",
    "mzc",
    "paper_re",
    "profile_to_xy",
    "xy_to_profile",
]

_HIGHS_OPTIONS = {
    "primal_feasibility_tolerance": 1e-10,
    "dual_feasibility_tolerance": 1e-10,
    "presolve": False,
}


@dataclass(frozen=True)
class CircleFit:
    """A reference circle fitted to a profile.

    Attributes
    ----------
    method:
        ``"re"`` (nominal centre), ``"lsc"``, ``"mzc"``, ``"mcc"`` or ``"mic"``.
    centre_mm:
        (2,) centre of the reference circle, mm, relative to the profile's origin
        (the nominal centre), in the circle plane.
    radius_mm:
        Radius of the reference circle, mm: the least-squares radius for LSC, the
        mean of the two zone radii for MZC, the outer radius for MCC, the inner
        radius for MIC, the mean radius for RE.
    radii_mm:
        (N,) exact distance of every point from ``centre_mm``, mm.
    iterations:
        Outer iterations (re-linearisations or Gauss-Newton steps) used.
    converged:
        Whether the centre stopped moving within the tolerance.
    """

    method: str
    centre_mm: np.ndarray
    radius_mm: float
    radii_mm: np.ndarray = field(repr=False)
    iterations: int = 0
    converged: bool = True

    @property
    def r_min_mm(self) -> float:
        """Smallest point distance from the centre, mm."""
        return float(np.min(self.radii_mm))

    @property
    def r_max_mm(self) -> float:
        """Largest point distance from the centre, mm."""
        return float(np.max(self.radii_mm))

    @property
    def roundness_mm(self) -> float:
        """Peak-to-valley radial width of the profile about ``centre_mm``, mm."""
        return self.r_max_mm - self.r_min_mm

    def to_dict(self) -> dict:
        """JSON form (docs/formats.md): ``centre_mm`` [u, v], ``radius_mm``, ``roundness_mm``."""
        return {
            "centre_mm": [float(self.centre_mm[0]), float(self.centre_mm[1])],
            "radius_mm": float(self.radius_mm),
            "roundness_mm": float(self.roundness_mm),
        }


# ----------------------------------------------------------------------------- helpers


def _check_profile(angle_rad, radius_mm, min_points: int = 3) -> tuple[np.ndarray, np.ndarray]:
    t = np.asarray(angle_rad, dtype=float)
    r = np.asarray(radius_mm, dtype=float)
    if t.ndim != 1 or r.ndim != 1 or t.shape != r.shape:
        raise InputError(
            f"profile: angle_rad and radius_mm must be 1-D arrays of one length; got shapes "
            f"{t.shape} and {r.shape}. Pass one angle per radius."
        )
    if t.size < min_points:
        raise InputError(
            f"profile: {t.size} point(s); a circle fit needs at least {min_points}. "
            "Measure more samples around the circle."
        )
    bad = np.flatnonzero(~(np.isfinite(t) & np.isfinite(r)))
    if bad.size:
        raise InputError(
            f"profile: non-finite angle or radius at index {int(bad[0])} "
            f"({bad.size} in all); remove or repair those samples."
        )
    if np.any(r < 0):
        i = int(np.flatnonzero(r < 0)[0])
        raise InputError(
            f"profile: negative radius {r[i]!r} mm at index {i}; radii are distances from "
            "the nominal centre (nominal length + deviation). Check --length."
        )
    return t, r


def profile_to_xy(angle_rad, radius_mm) -> np.ndarray:
    """Polar profile -> (N, 2) points in the circle plane, mm."""
    t, r = _check_profile(angle_rad, radius_mm, min_points=1)
    return np.column_stack([r * np.cos(t), r * np.sin(t)])


def xy_to_profile(xy_mm, centre_mm=(0.0, 0.0)) -> tuple[np.ndarray, np.ndarray]:
    """(N, 2) points, mm -> (angle_rad (N,), radius_mm (N,)) about ``centre_mm`` (2,)."""
    p = np.asarray(xy_mm, dtype=float)
    if p.ndim != 2 or p.shape[1] != 2:
        raise InputError(f"profile: xy_mm must have shape (N, 2); got {p.shape}.")
    d = p - np.asarray(centre_mm, dtype=float)
    return np.arctan2(d[:, 1], d[:, 0]), np.hypot(d[:, 0], d[:, 1])


def _radii(xy: np.ndarray, c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    dx = xy[:, 0] - c[0]
    dy = xy[:, 1] - c[1]
    r = np.hypot(dx, dy)
    return r, dx, dy


# --------------------------------------------------------------------------- RE and LSC


def paper_re(angle_rad, radius_mm) -> CircleFit:
    """The paper's roundness error: max(r) - min(r) about the nominal centre.

    Parameters
    ----------
    angle_rad, radius_mm:
        (N,) profile about the nominal centre (rad, mm).

    Returns
    -------
    CircleFit
        ``centre_mm`` = (0, 0); ``roundness_mm`` is RE; ``radius_mm`` the mean radius.
    """
    _, r = _check_profile(angle_rad, radius_mm, min_points=1)
    return CircleFit("re", np.zeros(2), float(np.mean(r)), r.copy(), 0, True)


def lsc(angle_rad, radius_mm, *, tol_mm: float = 1e-12, max_iter: int = 500) -> CircleFit:
    """Least-squares circle: minimise ``sum_i (|p_i - c| - R)^2`` over centre c and R.

    A true geometric (orthogonal-distance) fit with equal weight per point, valid for
    any angular spacing and for arcs. Start: the algebraic (Kasa) circle; then
    Gauss-Newton on the centre with R = mean distance eliminated (variable projection),
    damped Levenberg-Marquardt style when a step would raise the cost, until the centre
    step is below ``tol_mm`` (mm, scaled by max(1, R)).

    Parameters
    ----------
    angle_rad, radius_mm:
        (N,) profile about the nominal centre (rad, mm), N >= 3.

    Returns
    -------
    CircleFit
        ``radius_mm`` is the least-squares radius R.

    Raises
    ------
    ComputationError
        If the points are collinear (no circle) or the iteration does not converge.
    """
    t, r = _check_profile(angle_rad, radius_mm)
    xy = np.column_stack([r * np.cos(t), r * np.sin(t)])
    return _lsc_xy(xy, tol_mm=tol_mm, max_iter=max_iter)


def _lsc_xy(xy: np.ndarray, tol_mm: float = 1e-12, max_iter: int = 500) -> CircleFit:
    # Algebraic (Kasa) start, in coordinates centred on the mean for conditioning;
    # 3x3 normal equations (cond(A^T A) = cond(A)^2 is checked below).
    m = xy.mean(axis=0)
    q = xy - m
    qx, qy = q[:, 0], q[:, 1]
    n = float(len(q))
    bb = 0.5 * (qx * qx + qy * qy)
    sxx, syy, sxy = qx @ qx, qy @ qy, qx @ qy
    M = np.array([[sxx, sxy, 0.0], [sxy, syy, 0.0], [0.0, 0.0, n]])  # sum(qx) = sum(qy) = 0
    rhs = np.array([qx @ bb, qy @ bb, bb.sum()])
    ev = np.linalg.eigvalsh(M[:2, :2])
    if ev[0] <= 1e-24 * ev[1] or ev[1] <= 0:
        raise ComputationError("LSC: the points are collinear; no circle fits them.")
    c = np.linalg.solve(M, rhs)[:2]
    scale = max(1.0, float(np.sqrt((sxx + syy) / n)))
    converged = False
    it = 0
    lam = 0.0  # Levenberg-Marquardt damping: 0 (pure Gauss-Newton) unless a step fails
    r, dx, dy = _radii(q, c)
    cost = float(np.sum((r - r.mean()) ** 2))
    for it in range(1, max_iter + 1):  # noqa: B007 - `it` is reported
        if np.any(r == 0):
            raise ComputationError("LSC: a point coincides with the centre estimate.")
        ux, uy = dx / r, dy / r
        # residual e_i = r_i - mean(r) (R eliminated); d e_i / d c = -(u_i - mean(u))
        e = r - r.mean()
        jx, jy = ux - ux.mean(), uy - uy.mean()
        JtJ = np.array([[jx @ jx, jx @ jy], [jx @ jy, jy @ jy]])
        g = np.array([jx @ e, jy @ e])
        for _ in range(60):
            step = np.linalg.solve(JtJ + lam * np.diag(np.diag(JtJ)), g)
            r_new, dx_new, dy_new = _radii(q, c + step)
            cost_new = float(np.sum((r_new - r_new.mean()) ** 2))
            small = float(np.hypot(*step)) <= tol_mm * scale
            if cost_new <= cost or small:
                break
            lam = max(10.0 * lam, 1e-6)
        if cost_new <= cost:
            c, r, dx, dy, cost = c + step, r_new, dx_new, dy_new, cost_new
            lam = 0.1 * lam if lam > 1e-9 else 0.0
        if small:
            converged = True
            break
    if not converged:
        raise ComputationError(
            f"LSC: Gauss-Newton did not converge in {max_iter} iterations; the profile may "
            "be a very short arc or nearly collinear."
        )
    return CircleFit("lsc", c + m, float(r.mean()), r, it, True)


def lsc_equal_spacing(angle_rad, radius_mm) -> CircleFit:
    """Closed-form limacon least-squares circle, for equally spaced angles only.

    ``a = (2/N) sum r_i cos t_i``, ``b = (2/N) sum r_i sin t_i``, ``R0 = mean(r)``
    (docs/paper.md section 6). It agrees with :func:`lsc` to second order in the
    eccentricity over the radius; it is here as an independent check.

    Raises
    ------
    InputError
        If the angles are not equally spaced over a full turn (N steps of 2 pi / N).
    """
    t, r = _check_profile(angle_rad, radius_mm)
    n = t.size
    steps = np.diff(np.unwrap(t))
    if not np.allclose(np.abs(steps), 2 * np.pi / n, rtol=1e-6, atol=1e-9):
        raise InputError(
            "lsc_equal_spacing: the angles are not equally spaced over a full turn "
            f"(expected steps of {360.0 / n:.6g} deg); use lsc() for any spacing."
        )
    a = 2.0 / n * np.sum(r * np.cos(t))
    b = 2.0 / n * np.sum(r * np.sin(t))
    c = np.array([a, b])
    xy = np.column_stack([r * np.cos(t), r * np.sin(t)])
    rr, _, _ = _radii(xy, c)
    return CircleFit("lsc", c, float(np.mean(r)), rr, 0, True)


# ---------------------------------------------------------------- minimax fits (LP based)


def _sector_extremes(phi: np.ndarray, s: np.ndarray, sectors: int) -> np.ndarray:
    """Indices of the largest and smallest ``s`` in each of ``sectors`` angular sectors."""
    k = np.floor((phi + np.pi) * (sectors / (2 * np.pi))).astype(np.int64)
    np.clip(k, 0, sectors - 1, out=k)
    order = np.argsort(k, kind="stable")
    ks, ss = k[order], s[order]
    starts = np.flatnonzero(np.r_[True, ks[1:] != ks[:-1]])
    grp = np.repeat(np.arange(starts.size), np.diff(np.r_[starts, ks.size]))
    gmax = np.maximum.reduceat(ss, starts)[grp]
    gmin = np.minimum.reduceat(ss, starts)[grp]
    return np.unique(order[(ss == gmax) | (ss == gmin)])


def _largest_gap(phi: np.ndarray) -> float:
    a = np.sort(np.mod(phi, 2 * np.pi))
    gaps = np.diff(np.r_[a, a[0] + 2 * np.pi])
    return float(gaps.max())


def _lp_step(
    kind: str,
    s: np.ndarray,
    ux: np.ndarray,
    uy: np.ndarray,
    work: np.ndarray,
    box: float,
) -> tuple[np.ndarray, float, float, np.ndarray]:
    """Solve the limacon LP over all points by constraint generation.

    Variables x = (dx, dy, lo, hi): the centre step and the inner/outer zone radii
    (relative to the reference radius, in the scaled units of ``s``). The linearised
    distance of point i from the moved centre is ``s_i - u_i . d``.
    """
    n = s.size
    use_out = kind in ("mzc", "mcc")
    use_in = kind in ("mzc", "mic")
    cost = {"mzc": [0, 0, -1, 1], "mcc": [0, 0, 0, 1], "mic": [0, 0, -1, 0]}[kind]
    big = float(np.max(np.abs(s))) + 4 * box + 1.0
    bounds = [(-box, box), (-box, box), (-big, big), (-big, big)]
    tol = 1e-9
    for _ in range(60):
        rows = []
        rhs = []
        w = work
        if use_out:  # s - u.d <= hi   ->  -ux dx - uy dy - hi <= -s
            rows.append(np.column_stack([-ux[w], -uy[w], np.zeros(w.size), -np.ones(w.size)]))
            rhs.append(-s[w])
        if use_in:  # lo <= s - u.d    ->  ux dx + uy dy + lo <= s
            rows.append(np.column_stack([ux[w], uy[w], np.ones(w.size), np.zeros(w.size)]))
            rhs.append(s[w])
        res = linprog(
            cost,
            A_ub=np.vstack(rows),
            b_ub=np.concatenate(rhs),
            bounds=bounds,
            method="highs",
            options=_HIGHS_OPTIONS,
        )
        if res.status != 0:
            raise ComputationError(f"roundness LP ({kind}) failed: {res.message}")
        dx, dy, lo, hi = res.x
        lin = s - ux * dx - uy * dy
        add = []
        if use_out:
            v = lin - hi
            bad = np.flatnonzero(v > tol)
            if bad.size:
                add.append(bad[np.argsort(v[bad])[-16:]])
        if use_in:
            v = lo - lin
            bad = np.flatnonzero(v > tol)
            if bad.size:
                add.append(bad[np.argsort(v[bad])[-16:]])
        if not add:
            return np.array([dx, dy]), lo, hi, work
        work = np.union1d(work, np.concatenate(add))
        if work.size >= n:
            work = np.arange(n)
    raise ComputationError(f"roundness LP ({kind}): constraint generation did not settle.")


def _minimax(
    kind: str,
    xy: np.ndarray,
    start: np.ndarray,
    tol_mm: float,
    max_iter: int,
) -> CircleFit:
    c = np.asarray(start, dtype=float).copy()
    r, dx, dy = _radii(xy, c)
    if kind in ("mzc", "mic") and _largest_gap(np.arctan2(dy, dx)) >= np.pi:
        raise ComputationError(
            f"{kind.upper()}: the points do not surround the centre (an angular gap of "
            f"{np.degrees(_largest_gap(np.arctan2(dy, dx))):.1f} deg); the "
            f"{'minimum-zone' if kind == 'mzc' else 'maximum-inscribed'} circle is only "
            "defined for a closed (or nearly closed) profile."
        )
    r0 = float(np.mean(r))
    work = np.zeros(0, dtype=np.int64)
    converged = False
    it = 0
    step_tol = tol_mm * max(1.0, r0)
    box_mm = 0.2 * r0  # trust region for the centre step, shrunk when a step fails
    obj_c = _objective(kind, r)
    for it in range(1, max_iter + 1):
        r, dx, dy = _radii(xy, c)
        if np.any(r == 0):
            raise ComputationError(f"{kind.upper()}: a point coincides with the centre.")
        ux, uy = dx / r, dy / r
        dev = r - r0
        # scale the LP to O(1) numbers; the floor keeps the trust region (in scaled
        # units) finite for profiles that are round to rounding error
        sc = max(float(np.max(np.abs(dev - np.median(dev)))), 1e-6 * max(1.0, r0))
        s = dev / sc
        if it == 1:  # seed the working set; later steps inherit it and grow it on demand
            work = _sector_extremes(np.arctan2(dy, dx), s, 32)
        d, lo, hi, work = _lp_step(kind, s, ux, uy, work, box_mm / sc)
        # Fast exit: the LP's active constraints name the contact points; the centre
        # equidistant from them is the exact optimum if it passes the optimality test.
        lin = s - ux * d[0] - uy * d[1]
        act_out = np.flatnonzero(hi - lin <= 1e-7) if kind != "mic" else np.zeros(0, int)
        act_in = np.flatnonzero(lin - lo <= 1e-7) if kind != "mcc" else np.zeros(0, int)
        if act_out.size <= 4 and act_in.size <= 4:
            best = _best_candidate(kind, xy, _candidate_centres(kind, xy, act_out, act_in))
            if best is not None and _certified(kind, xy, best[1], best[2]):
                c, r = best[1], best[2]
                return CircleFit(kind, c, _fit_radius(kind, r), r, it, True)
        lp_value = {"mzc": hi - lo, "mcc": hi, "mic": -lo}[kind]
        # improvement the linear model predicts (mm); ~0 means d = 0 is optimal too,
        # i.e. the current centre already satisfies the first-order conditions
        predicted = (_objective(kind, s) - lp_value) * sc
        d = d * sc
        if predicted <= 1e-9 * sc + 1e-13 * max(1.0, r0):
            converged = True
            break
        r_new, dxn, dyn = _radii(xy, c + d)
        if kind in ("mzc", "mic") and _largest_gap(np.arctan2(dyn, dxn)) >= np.pi:
            raise ComputationError(
                f"{kind.upper()}: the centre leaves the region the points surround (the "
                f"profile of {xy.shape[0]} points is too sparse or too far from round); the "
                f"{'minimum-zone' if kind == 'mzc' else 'maximum-inscribed'} circle is not "
                "defined for it."
            )
        obj_new = _objective(kind, r_new)
        if obj_new < obj_c:
            c, obj_c = c + d, obj_new
            if float(np.hypot(*d)) <= step_tol:
                converged = True
                break
        else:  # the linearisation overreached (or the step is degenerate): shrink
            box_mm = 0.25 * float(np.max(np.abs(d)))
            if box_mm <= step_tol:
                converged = True
                break
    r, _, _ = _radii(xy, c)
    c, r = _polish(kind, xy, c, r)
    return CircleFit(kind, c, _fit_radius(kind, r), r, it, converged)


def _fit_radius(kind: str, r: np.ndarray) -> float:
    if kind == "mzc":
        return float(0.5 * (r.max() + r.min()))
    if kind == "mcc":
        return float(r.max())
    return float(r.min())


def _contacts(r: np.ndarray, outer: bool, tol: float, k: int = 4) -> np.ndarray:
    """Indices of up to ``k`` points within ``tol`` of the largest (smallest) radius."""
    ext = r.max() if outer else r.min()
    idx = np.flatnonzero(np.abs(r - ext) <= tol)
    if idx.size > k:
        idx = idx[np.argsort(np.abs(r[idx] - ext))[:k]]
    return idx


def _candidate_centres(kind: str, xy: np.ndarray, out: np.ndarray, inn: np.ndarray) -> np.ndarray:
    """Centres equidistant from sets of contact points, (K, 2) mm.

    MCC: midpoints and circumcentres of outer contacts; MIC: the same of inner ones;
    MZC: meeting points of the perpendicular bisector of two outer contacts with that
    of two inner contacts.
    """
    cands = []
    if kind in ("mcc", "mic"):
        idx = out if kind == "mcc" else inn
        for i, j in itertools.combinations(idx, 2):
            cands.append(0.5 * (xy[i] + xy[j]))
        for i, j, k in itertools.combinations(idx, 3):
            A = 2.0 * np.array([xy[j] - xy[i], xy[k] - xy[i]])
            if abs(np.linalg.det(A)) > 1e-12 * float(np.sum(A * A)):
                b = [xy[j] @ xy[j] - xy[i] @ xy[i], xy[k] @ xy[k] - xy[i] @ xy[i]]
                cands.append(np.linalg.solve(A, b))
    else:
        for i, j in itertools.combinations(out, 2):
            for k, m in itertools.combinations(inn, 2):
                A = 2.0 * np.array([xy[j] - xy[i], xy[m] - xy[k]])
                if abs(np.linalg.det(A)) > 1e-12 * float(np.sum(A * A)):
                    b = [xy[j] @ xy[j] - xy[i] @ xy[i], xy[m] @ xy[m] - xy[k] @ xy[k]]
                    cands.append(np.linalg.solve(A, b))
    C = np.array(cands).reshape(-1, 2)
    return C[np.all(np.isfinite(C), axis=1)]


def _certified(kind: str, xy: np.ndarray, c: np.ndarray, r: np.ndarray) -> bool:
    """Whether centre ``c`` (with exact radii ``r``) meets the exact optimality conditions.

    Contacts are the points within rounding error of the extreme radii. MCC: the origin
    lies in the convex hull of the outer contact directions (no angular gap between
    them beyond 180 deg); MIC: the same for at least 3 inner contacts, strictly (two
    opposite contacts leave a direction in which the inscribed circle still grows);
    MZC: outer and inner contact directions alternate around the centre at least
    twice each (the convex hulls of the two direction sets meet: the alternation
    criterion of the minimum zone).
    """
    R = max(1.0, float(r.mean()))
    tol = 1e-12 * R + 1e-9 * float(r.max() - r.min())
    out = np.flatnonzero(r >= r.max() - tol)
    inn = np.flatnonzero(r <= r.min() + tol)
    if out.size > 16 or inn.size > 16:  # a flat top: leave it to the LP iteration
        return False
    ang = np.arctan2(xy[:, 1] - c[1], xy[:, 0] - c[0])
    if kind in ("mcc", "mic"):
        idx = out if kind == "mcc" else inn
        if idx.size < (2 if kind == "mcc" else 3):
            return False
        gap = _largest_gap(ang[idx])
        return gap <= np.pi * (1 + 1e-9) if kind == "mcc" else gap < np.pi * (1 - 1e-9)
    if out.size < 2 or inn.size < 2 or np.intersect1d(out, inn).size:
        return False
    a = np.r_[ang[out], ang[inn]]
    lab = np.r_[np.ones(out.size), np.zeros(inn.size)][np.argsort(a)]
    changes = int(np.sum(lab != np.roll(lab, 1)))
    return changes >= 4


def _best_candidate(kind: str, xy: np.ndarray, C: np.ndarray):
    """(objective, centre, radii) of the best of candidate centres C (K, 2), or None."""
    if C.size == 0:
        return None
    D = np.hypot(xy[None, :, 0] - C[:, None, 0], xy[None, :, 1] - C[:, None, 1])
    obj = {"mzc": D.max(1) - D.min(1), "mcc": D.max(1), "mic": -D.min(1)}[kind]
    b = int(np.argmin(obj))
    return float(obj[b]), C[b], D[b]


def _polish(kind: str, xy: np.ndarray, c: np.ndarray, r: np.ndarray):
    """Exact finish on the contact points of a converged minimax fit.

    The linear program fixes the centre only to first order; where the contacts leave a
    direction free to first order (two diametrically opposite contacts, as in the MCC of
    an oval) the centre may sit off the optimum by a distance whose cost is second
    order. Here the candidate centres equidistant from the contacts
    (:func:`_candidate_centres`) are tried and the best is kept if it lowers the exact
    objective.
    """
    span = max(float(r.max() - r.min()), 1e-12 * max(1.0, float(r.mean())))
    tol = 1e-6 * span
    C = _candidate_centres(kind, xy, _contacts(r, True, tol), _contacts(r, False, tol))
    C = C[np.hypot(*(C - c).T) <= 10 * span] if C.size else C
    best = _best_candidate(kind, xy, C)
    if best is not None and best[0] < _objective(kind, r):
        return best[1], best[2]
    return c, r


def _objective(kind: str, r: np.ndarray) -> float:
    if kind == "mzc":
        return float(r.max() - r.min())
    if kind == "mcc":
        return float(r.max())
    return float(-r.min())


def _start(t: np.ndarray, r: np.ndarray, start_mm) -> np.ndarray:
    if start_mm is not None:
        return np.asarray(start_mm, dtype=float).reshape(2)
    return lsc(t, r).centre_mm


def mzc(
    angle_rad, radius_mm, *, start_mm=None, tol_mm: float = 1e-12, max_iter: int = 30
) -> CircleFit:
    """Minimum-zone circle: concentric circles of least radial separation enclosing the profile.

    Parameters
    ----------
    angle_rad, radius_mm:
        (N,) profile about the nominal centre (rad, mm), N >= 3, surrounding the centre.
    start_mm:
        (2,) starting centre, mm; default the LSC centre.
    tol_mm:
        Also stop when the centre step is below ``tol_mm * max(1, R)`` mm.

    Returns
    -------
    CircleFit
        ``roundness_mm`` is the MZC roundness (zone width); ``radius_mm`` the mid-zone
        radius.
    """
    t, r = _check_profile(angle_rad, radius_mm)
    xy = np.column_stack([r * np.cos(t), r * np.sin(t)])
    return _minimax("mzc", xy, _start(t, r, start_mm), tol_mm, max_iter)


def mcc(
    angle_rad, radius_mm, *, start_mm=None, tol_mm: float = 1e-12, max_iter: int = 30
) -> CircleFit:
    """Minimum circumscribed circle: the smallest circle that contains every point.

    Same parameters as :func:`mzc`; ``radius_mm`` is the circle's radius (= the largest
    point distance from its centre). Convex problem, so the fixed point is global.
    """
    t, r = _check_profile(angle_rad, radius_mm)
    xy = np.column_stack([r * np.cos(t), r * np.sin(t)])
    return _minimax("mcc", xy, _start(t, r, start_mm), tol_mm, max_iter)


def mic(
    angle_rad, radius_mm, *, start_mm=None, tol_mm: float = 1e-12, max_iter: int = 30
) -> CircleFit:
    """Maximum inscribed circle: the largest circle inside the profile (no point inside it).

    Same parameters as :func:`mzc`; ``radius_mm`` is the circle's radius (= the smallest
    point distance from its centre). The profile must surround the centre.
    """
    t, r = _check_profile(angle_rad, radius_mm)
    xy = np.column_stack([r * np.cos(t), r * np.sin(t)])
    return _minimax("mic", xy, _start(t, r, start_mm), tol_mm, max_iter)


def fit_all(angle_rad, radius_mm, omitted: dict[str, str] | None = None) -> dict[str, CircleFit]:
    """Every fit of one profile, sharing the LSC centre as the minimax starting point.

    Returns ``{"re", "lsc", "mzc", "mcc", "mic"}`` -> :class:`CircleFit`. MZC and MIC
    are left out of the dict when they cannot be computed (the profile does not
    surround its centre); the reason is stored in ``omitted`` (a dict the caller
    passes) under the same key.
    """
    t, r = _check_profile(angle_rad, radius_mm)
    xy = np.column_stack([r * np.cos(t), r * np.sin(t)])
    out = {"re": paper_re(t, r), "lsc": _lsc_xy(xy)}
    c0 = out["lsc"].centre_mm
    for kind in ("mzc", "mcc", "mic"):
        try:
            out[kind] = _minimax(kind, xy, c0, 1e-12, 30)
        except ComputationError as exc:
            if kind == "mcc":
                raise
            if omitted is not None:
                omitted[kind] = str(exc)
    return out
