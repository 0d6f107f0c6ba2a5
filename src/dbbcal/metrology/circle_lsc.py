"""The fitted circle of a profile (:class:`CircleFit`), profile conversions, the paper's
RE and the least-squares circle (LSC): the closed-form and Gauss-Newton fits of
:mod:`dbbcal.metrology.circle` (which documents the methods and re-exports these names).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from dbbcal.errors import ComputationError, InputError

__all__ = ["CircleFit", "lsc", "lsc_equal_spacing", "paper_re", "profile_to_xy",
           "xy_to_profile"]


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
