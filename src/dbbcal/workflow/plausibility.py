"""Plausibility of a calibration result: a fit that explains the data but is physically
implausible (parameters or centre balls moved by more than real errors). Whether the
result may be used, and every other warning, is the verdict's
(:mod:`dbbcal.workflow.verdict`), which takes these warnings in."""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "PLAUSIBLE_CENTRE_SHIFT_MM",
    "PLAUSIBLE_CHANGE_DEG",
    "PLAUSIBLE_CHANGE_MM",
    "plausibility_warnings",
]


PLAUSIBLE_CHANGE_MM = 5.0
"""A length change beyond this (mm) is flagged: manufacturing and assembly errors of
industrial arms are tenths of a millimetre, so a change of several millimetres means a
degenerate fit (a weakly determined parameter ran away), not a robot error."""
PLAUSIBLE_CHANGE_DEG = 1.0
"""An angle change beyond this (deg) is flagged, for the same reason (real errors are
hundredths of a degree)."""
PLAUSIBLE_CENTRE_SHIFT_MM = 5.0
"""An identified centre ball this far (mm) from its nominal position is flagged: the set-up
puts it within about a millimetre."""


def plausibility_warnings(result, campaign) -> list[str]:
    """Warnings about a result that fits the data but is physically implausible: a
    parameter changed by more than
    :data:`PLAUSIBLE_CHANGE_MM` / :data:`PLAUSIBLE_CHANGE_DEG`, or an identified centre ball
    lies more than :data:`PLAUSIBLE_CENTRE_SHIFT_MM` from its nominal position (the
    campaign's ``centre``)."""
    out = []
    robot = result.nominal
    points = {f"{p}:{c}" for p in getattr(campaign, "tool_points", {}) for c in "xyz"}
    big = []
    for i in result.robot_params:           # the families' own plausibility: their std
        n, v0, v = result.param_names[i], result.nominal_values[i], result.identified_values[i]
        d = float(v - v0)
        if n not in robot.param_index and n not in points:
            continue                      # a parameter family's: its own units and checks
        if n in points or robot.is_length[robot.param_index[n]]:
            if abs(d) > PLAUSIBLE_CHANGE_MM:
                big.append(f"{n} {d:+.4g} mm")
        elif abs(math.degrees(d)) > PLAUSIBLE_CHANGE_DEG:
            big.append(f"{n} {math.degrees(d):+.4g} deg")
    if big:
        out.append("implausibly large parameter changes (" + ", ".join(big) + "): the fit is "
                   "probably degenerate (a weakly determined parameter ran away); do not "
                   "compensate with this model. Try --joints ik, --noise/--max-std, or add "
                   "set-ups (dbbcal identifiability)")
    nominal = {c.name: np.asarray(c.centre_mm, float) for c in campaign.circles}
    far = []
    for name, c in result.centres_mm().items():
        if name in nominal:
            shift = float(np.linalg.norm(np.asarray(c) - nominal[name]))
            if shift > PLAUSIBLE_CENTRE_SHIFT_MM:
                far.append(f"{name} {shift:.4g} mm")
    if far:
        out.append("identified centre balls implausibly far from their nominal positions ("
                   + ", ".join(far[:6]) + (f" and {len(far) - 6} more" if len(far) > 6 else "")
                   + "): a set-up places them within about a millimetre; the fit is probably "
                   "degenerate")
    return out
