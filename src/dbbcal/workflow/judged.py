"""The classes a verdict judges (:class:`~dbbcal.workflow.verdict.JudgedClass`), built from
a calibration's outcomes (:func:`calibration_classes`) and from measured before/after
figures (:func:`measured_classes`: ``dbbcal verify``, the demo).

A calibration's classes: the in-sample residual RMS (refusing: a fit that makes it worse
failed), the cross-validation's held-out residual RMS (each held-out set-up a member),
ISO 230-4 G and the paper's RE of the circles of each direction (each circle a member),
the hysteresis H of the set-ups, the 3-D error of each pose set (each pose a member) and
the residual RMS of each interferometer line. The
circles' "after" is the calibration's prediction (held out where the cross-validation
supplies it), and every class says so.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from dbbcal.workflow.verdict import JudgedClass, is_worse

__all__ = ["calibration_classes", "measured_classes", "prediction_source"]


def _mean(v) -> float | None:
    v = [float(x) for x in v if x is not None]
    return float(np.mean(v)) if v else None


def _worse_members(pairs) -> tuple[str, ...]:
    """The names of ``(name, before, after)`` whose figure got worse."""
    return tuple(name for name, b, a in pairs if is_worse(b, a))


def prediction_source(outcomes) -> str:
    """What the 'after' of these circle outcomes is: ``"predicted, held out"``,
    ``"predicted, in-sample"`` or both."""
    held = {bool(o.held_out) for o in outcomes}
    if held == {True}:
        return "predicted, held out"
    if held == {False}:
        return "predicted, in-sample"
    return "predicted, held out where the cross-validation supplies it, else in-sample"


def _circle_classes(circles) -> list[JudgedClass]:
    out = []
    directions = sorted({o.direction for o in circles}, key=lambda d: (d != "ccw", d))
    for d in directions:
        group = [o for o in circles if o.direction == d]
        src = prediction_source(group)
        for fig, get_b, get_a in (("G", lambda o: o.g_before_mm, lambda o: o.g_after_mm),
                                  ("RE", lambda o: o.re_before_mm, lambda o: o.re_after_mm)):
            out.append(JudgedClass(
                "circles", fig, f"{d.upper()} circles", _mean(map(get_b, group)),
                _mean(map(get_a, group)), len(group),
                _worse_members((o.name, get_b(o), get_a(o)) for o in group), src))
    return out


def _pose_classes(poses) -> list[JudgedClass]:
    """The 3-D error of each pose set and station (each pose a member): after is the
    held-out prediction where the cross-validation gives one, else in-sample."""
    out = []
    for p in poses:
        held = p.error_held_out_mm is not None
        after = np.asarray(p.error_held_out_mm if held else p.error_after_mm, float)
        before = np.asarray(p.error_before_mm, float)
        out.append(JudgedClass(
            "pose set", "3-D error", f"poses of {p.name}", _mean(before), _mean(after),
            int(before.size), _worse_members((f"{p.name}#{i + 1}", b, a)
                                             for i, (b, a) in enumerate(zip(before, after,
                                                                            strict=True))),
            "predicted, held out" if held else "predicted, in-sample"))
    return out


def calibration_classes(result, circles: Sequence = (), setups: Sequence = (),
                        poses: Sequence = ()) -> list[JudgedClass]:
    """The judged classes of a calibration (module docstring): ``result`` a
    :class:`~dbbcal.identification.identify.CalibrationResult`, ``circles`` its
    :class:`~dbbcal.workflow.outcomes.CircleOutcome` list, ``setups`` its
    :class:`~dbbcal.workflow.outcomes.SetupOutcome` list and ``poses`` its
    :class:`~dbbcal.workflow.pose_outcomes.PoseOutcome` list (the 3-D error of each pose
    set and station)."""
    out = [JudgedClass("residuals", "residual RMS", "all readings",
                       float(result.residual_rms_before_mm),
                       float(result.residual_rms_after_mm),
                       after_source="in-sample", refuses=True)]
    cv = (result.combination_fit.cv if result.combination_fit is not None else None) or {}
    held = cv.get("held_out_rms_mm")
    if held and result.applied:
        by = cv.get("by_setup", {})
        out.append(JudgedClass("held-out", "residual RMS", "held-out set-ups",
                               held.get("before"), held.get("after"), len(by),
                               tuple(cv.get("setups_worse", ())), "cross-validated"))
    out += _circle_classes(list(circles))
    pairs = [s for s in setups if s.H_before_mm is not None and s.H_after_mm is not None]
    if pairs:
        out.append(JudgedClass("set-ups", "hysteresis H", "set-ups",
                               _mean(s.H_before_mm for s in pairs),
                               _mean(s.H_after_mm for s in pairs), len(pairs),
                               _worse_members((s.name, s.H_before_mm, s.H_after_mm)
                                              for s in pairs),
                               prediction_source([o for s in pairs for o in s.runs])))
    out += _pose_classes(poses)
    names = {o.name for o in circles} | {p.name for p in poses}
    for n in result.block_names:
        if n in names or n not in result.block_rms_before_mm:
            continue
        out.append(JudgedClass("line", "residual RMS", f"line {n}",
                               float(result.block_rms_before_mm[n]),
                               float(result.block_rms_after_mm[n]), after_source="in-sample"))
    return out


def measured_classes(results: dict, source: str = "measured") -> list[JudgedClass]:
    """The judged classes of measured before/after figures in the layout of
    :func:`~dbbcal.workflow.verification.evaluate_verification`: RE and G of the circles
    (each circle a member), the spread (std) of RE over the circles, each interferometer
    axis's range and std, each ISO 9283 pose file's AP and RP (each pose a member).
    Classes without a 'before' are left out."""
    out = []
    circles = [c for c in results.get("circles", []) if "re_before_mm" in c]
    if circles:
        for fig, key in (("RE", "re"), ("G", "G")):
            out.append(JudgedClass(
                "circles", fig, "circles", _mean(c[f"{key}_before_mm"] for c in circles),
                _mean(c[f"{key}_after_mm"] for c in circles), len(circles),
                _worse_members((c["name"], c[f"{key}_before_mm"], c[f"{key}_after_mm"])
                               for c in circles), source))
        s = results.get("summary", {})
        if len(circles) > 1 and "re_std_before_mm" in s:
            out.append(JudgedClass("figure", "std of RE", "circles", s["re_std_before_mm"],
                                   s["re_std_after_mm"], after_source=source))
    for name, e in results.get("interferometer", {}).items():
        if "range_before_mm" not in e:
            continue
        for fig in ("range", "std"):
            out.append(JudgedClass("line", fig, f"interferometer {name}",
                                   e[f"{fig}_before_mm"], e[f"{fig}_after_mm"],
                                   after_source=source))
    for name, e in results.get("poses", {}).items():
        poses = [p for p in e.get("poses", []) if "AP_before_mm" in p]
        if not poses:
            continue
        for fig in ("AP", "RP"):
            out.append(JudgedClass(
                "poses", fig, f"poses of {name}", _mean(p[f"{fig}_before_mm"] for p in poses),
                _mean(p[f"{fig}_after_mm"] for p in poses), len(poses),
                _worse_members((p["pose"], p[f"{fig}_before_mm"], p[f"{fig}_after_mm"])
                               for p in poses), source))
    return out
