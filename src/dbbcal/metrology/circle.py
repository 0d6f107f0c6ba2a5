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

The fits live in :mod:`~dbbcal.metrology.circle_lsc` (CircleFit, RE, LSC) and
:mod:`~dbbcal.metrology.circle_minimax` (MZC, MCC, MIC); this module re-exports them and
holds :func:`fit_all`.
"""

from __future__ import annotations

import numpy as np

from dbbcal.errors import ComputationError
from dbbcal.metrology.circle_data import arc_coverage_deg, is_open_arc
from dbbcal.metrology.circle_lsc import (
    CircleFit,
    _check_profile,
    _lsc_xy,
    lsc,
    lsc_equal_spacing,
    paper_re,
    profile_to_xy,
    xy_to_profile,
)
from dbbcal.metrology.circle_minimax import (  # noqa: F401 (_certified: for the tests)
    _certified,
    mcc,
    mic,
    minimax_fit,
    mzc,
)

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


def fit_all(angle_rad, radius_mm, omitted: dict[str, str] | None = None, *,
            open_arc: bool | None = None) -> dict[str, CircleFit]:
    """Every fit of one profile, sharing the LSC centre as the minimax starting point.

    Returns ``{"re", "lsc", "mzc", "mcc", "mic"}`` -> :class:`CircleFit`. MZC and MIC
    are left out of the dict when they cannot be computed (the profile does not
    surround its centre), MCC and MIC when the samples are an open arc (``open_arc``;
    None: :func:`~dbbcal.metrology.circle_data.is_open_arc` of the angles): the smallest
    circle around a partial profile, or the largest inside it, is not the form of the
    circle. The reason is stored in ``omitted`` (a dict the caller passes) under the same
    key.
    """
    t, r = _check_profile(angle_rad, radius_mm)
    xy = np.column_stack([r * np.cos(t), r * np.sin(t)])
    out = {"re": paper_re(t, r), "lsc": _lsc_xy(xy)}
    c0 = out["lsc"].centre_mm
    deg = np.degrees(t)
    if open_arc is None:
        open_arc = is_open_arc(deg)
    for kind in ("mzc", "mcc", "mic"):
        if open_arc and kind != "mzc":
            if omitted is not None:
                word = "circumscribed" if kind == "mcc" else "inscribed"
                omitted[kind] = (f"an open arc ({arc_coverage_deg(deg):.1f} deg of 360): the "
                                 f"{'minimum' if kind == 'mcc' else 'maximum'} {word} "
                                 "circle of a partial profile is not the circle's form")
            continue
        try:
            out[kind] = minimax_fit(kind, xy, c0)
        except ComputationError as exc:
            if kind == "mcc":
                raise
            if omitted is not None:
                omitted[kind] = str(exc)
    return out
