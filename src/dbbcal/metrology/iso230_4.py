"""ISO 230-4 circular-test figures: G, F_max/F_min, hysteresis H, bidirectional G(b).

Profiles are (angle_rad (N,), radius_mm (N,)) about the nominal centre, as in
:mod:`dbbcal.metrology.circle`. Definitions (ISO 230-4:2005, clause 3):

* circular deviation G: the minimum radial separation of two concentric circles that
  enclose the actual path, centred on the least-squares circle (``centre="lsc"``, the
  default) or chosen to minimise the separation (``centre="mzc"``);
* radial deviation F: actual minus nominal radius about the nominal centre (the
  centre ball of the set-up); F_max and F_min are its extremes;
* circular hysteresis H: the largest radial difference between the clockwise and
  counter-clockwise paths at the same angle, both about the least-squares centre of
  the two paths taken together;
* bidirectional circular deviation G(b): G of the two paths taken together.
"""

from __future__ import annotations

import numpy as np

from dbbcal.errors import InputError
from dbbcal.metrology.circle import _check_profile, lsc, mzc, xy_to_profile

__all__ = [
    "bidirectional_circular_deviation",
    "circular_deviation",
    "circular_hysteresis",
    "radial_deviation",
]


def _centre_fit(t: np.ndarray, r: np.ndarray, centre: str):
    if centre == "lsc":
        return lsc(t, r)
    if centre == "mzc":
        return mzc(t, r)
    raise InputError(f"ISO 230-4: centre must be 'lsc' or 'mzc'; got {centre!r}.")


def circular_deviation(angle_rad, radius_mm, centre: str = "lsc") -> float:
    """Circular deviation G, mm: radial width of the path about the LSC (or MZC) centre."""
    t, r = _check_profile(angle_rad, radius_mm)
    return _centre_fit(t, r, centre).roundness_mm


def radial_deviation(radius_mm, nominal_radius_mm: float) -> tuple[float, float]:
    """Radial deviation extremes (F_max, F_min), mm: actual minus nominal radius.

    ``radius_mm`` (N,) are distances from the nominal centre; for DBB data
    ``radius - nominal`` is the reading itself.
    """
    r = np.asarray(radius_mm, dtype=float)
    if r.ndim != 1 or r.size == 0 or not np.all(np.isfinite(r)):
        raise InputError("radial_deviation: radius_mm must be a non-empty 1-D finite array.")
    f = r - float(nominal_radius_mm)
    return float(f.max()), float(f.min())


def _joint_profile(cw_angle, cw_radius, ccw_angle, ccw_radius):
    t1, r1 = _check_profile(cw_angle, cw_radius)
    t2, r2 = _check_profile(ccw_angle, ccw_radius)
    return t1, r1, t2, r2, np.r_[t1, t2], np.r_[r1, r2]


def _about(t: np.ndarray, r: np.ndarray, c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return xy_to_profile(np.column_stack([r * np.cos(t), r * np.sin(t)]), c)


def circular_hysteresis(cw_angle, cw_radius, ccw_angle, ccw_radius) -> float:
    """Circular hysteresis H, mm, from a clockwise and a counter-clockwise run.

    Both paths are taken about the least-squares centre of the two together; each
    path's radius is interpolated linearly (periodically in angle) at the other's
    sample angles, and H is the largest absolute difference. Both runs should cover
    the full circle; across a gap the interpolation bridges it linearly.
    """
    t1, r1, t2, r2, ta, ra = _joint_profile(cw_angle, cw_radius, ccw_angle, ccw_radius)
    c = lsc(ta, ra).centre_mm
    a1, q1 = _about(t1, r1, c)
    a2, q2 = _about(t2, r2, c)
    o1 = np.argsort(a1)
    o2 = np.argsort(a2)
    d12 = q1 - np.interp(a1, a2[o2], q2[o2], period=2 * np.pi)
    d21 = q2 - np.interp(a2, a1[o1], q1[o1], period=2 * np.pi)
    return float(max(np.abs(d12).max(), np.abs(d21).max()))


def bidirectional_circular_deviation(
    cw_angle, cw_radius, ccw_angle, ccw_radius, centre: str = "lsc"
) -> float:
    """Bidirectional circular deviation G(b), mm: G of the CW and CCW paths together."""
    *_, ta, ra = _joint_profile(cw_angle, cw_radius, ccw_angle, ccw_radius)
    return _centre_fit(ta, ra, centre).roundness_mm
