"""The minimax roundness fits of a profile: minimum-zone (MZC), minimum circumscribed
(MCC) and maximum inscribed (MIC) circles, by the limacon linear program with constraint
generation and an exact optimality certificate (the method is described in
:mod:`dbbcal.metrology.circle`, which re-exports these names).
"""

from __future__ import annotations

import itertools

import numpy as np
from scipy.optimize import linprog

from dbbcal.errors import ComputationError
from dbbcal.metrology.circle_lsc import CircleFit, _check_profile, _radii, lsc

__all__ = ["mcc", "mic", "minimax_fit", "mzc"]

_HIGHS_OPTIONS = {
    "primal_feasibility_tolerance": 1e-10,
    "dual_feasibility_tolerance": 1e-10,
    "presolve": False,
}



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


def _profile_fit(kind: str, angle_rad, radius_mm, start_mm, tol_mm: float,
                 max_iter: int) -> CircleFit:
    """The ``kind`` fit of a profile from ``start_mm`` (default the LSC centre)."""
    t, r = _check_profile(angle_rad, radius_mm)
    xy = np.column_stack([r * np.cos(t), r * np.sin(t)])
    start = (lsc(t, r).centre_mm if start_mm is None
             else np.asarray(start_mm, dtype=float).reshape(2))
    return _minimax(kind, xy, start, tol_mm, max_iter)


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
    return _profile_fit("mzc", angle_rad, radius_mm, start_mm, tol_mm, max_iter)


def mcc(
    angle_rad, radius_mm, *, start_mm=None, tol_mm: float = 1e-12, max_iter: int = 30
) -> CircleFit:
    """Minimum circumscribed circle: the smallest circle that contains every point.

    Same parameters as :func:`mzc`; ``radius_mm`` is the circle's radius (= the largest
    point distance from its centre). Convex problem, so the fixed point is global.
    """
    return _profile_fit("mcc", angle_rad, radius_mm, start_mm, tol_mm, max_iter)


def mic(
    angle_rad, radius_mm, *, start_mm=None, tol_mm: float = 1e-12, max_iter: int = 30
) -> CircleFit:
    """Maximum inscribed circle: the largest circle inside the profile (no point inside it).

    Same parameters as :func:`mzc`; ``radius_mm`` is the circle's radius (= the smallest
    point distance from its centre). The profile must surround the centre.
    """
    return _profile_fit("mic", angle_rad, radius_mm, start_mm, tol_mm, max_iter)


def minimax_fit(kind: str, xy: np.ndarray, start_mm: np.ndarray) -> CircleFit:
    """The ``kind`` (``"mzc"``, ``"mcc"``, ``"mic"``) fit of the (N, 2) points ``xy`` (mm)
    from the centre ``start_mm`` (2,) mm, with the default tolerances of :func:`mzc`."""
    return _minimax(kind, xy, start_mm, 1e-12, 30)
