"""The verdict of the virtual experiment (``dbbcal demo``): what got worse after
compensation, judged as every verification is (:mod:`dbbcal.workflow.verdict`), and the
signed changes of its figures (the summaries' ``change_pct``).

Classes (measured on the virtual robot, before and after compensation): the roundness
error RE of the planes (each plane a member), the spread (std) of RE over the planes,
each interferometer axis's range and std, the planes held out of the fit and the circles
off the plane (each a member). Changes are ``100 (after - before) / before``: a reduction
is negative.
"""

from __future__ import annotations

from dbbcal.workflow.judged import measured_classes
from dbbcal.workflow.verdict import JudgedClass, Verdict, judge_classes

__all__ = ["experiment_verdict"]


def _planes(planes, scope: str) -> list[JudgedClass]:
    if not planes:
        return []
    layout = {"circles": [{"name": p.name, "re_before_mm": p.re_before_mm,
                           "re_after_mm": p.re_after_mm, "G_before_mm": None,
                           "G_after_mm": None} for p in planes]}
    out = [c for c in measured_classes(layout) if c.figure == "RE"]
    return [JudgedClass(c.kind, c.figure, scope, c.before, c.after, c.members,
                        c.worse_members, c.after_source) for c in out]


def experiment_verdict(result) -> Verdict:
    """The verdict of an :class:`~dbbcal.simulate.experiment.ExperimentResult`."""
    s = result.summary
    classes = _planes(result.planes, "planes")
    if len(result.planes) > 1:
        classes.append(JudgedClass("figure", "std of RE", "planes", s["re_std_before_mm"],
                                   s["re_std_after_mm"]))
    for ax, d in result.interferometer_summary().items():
        for fig in ("range", "std"):
            classes.append(JudgedClass("line", fig, f"interferometer {ax.upper()}",
                                       d[f"{fig}_before_mm"], d[f"{fig}_after_mm"]))
    held = [p for p in result.planes if not p.calibrated]
    if held and len(held) < len(result.planes):
        classes += _planes(held, "planes held out of the fit")
    classes += _planes(result.offplane, "circles off the calibration plane")
    return judge_classes(classes)
