"""Everything the calibration report shows, computed in one call: the per-circle and
per-set-up outcomes, the headline, the parameter table, the convergence series, the
interferometer figures, the workspace change and the verdict (the judged classes and the
plausibility warnings: :mod:`dbbcal.workflow.verdict`). The report
(:func:`dbbcal.report.calibration_report.write_calibration_report`) renders a
:class:`CalibrationOutcomes` and computes nothing."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from functools import cached_property, partial
from itertools import pairwise
from typing import TYPE_CHECKING

import numpy as np

from dbbcal.errors import DbbcalError
from dbbcal.workflow.circle_figure_changes import circle_figure_changes
from dbbcal.workflow.combination_shares import combination_shares
from dbbcal.workflow.fitted_parameters import fitted_parameters
from dbbcal.workflow.judged import calibration_classes
from dbbcal.workflow.outcomes import (
    CircleOutcome,
    HeldOutPrediction,
    LineFigures,
    SetupOutcome,
    circle_outcomes,
    convergence_series,
    group_setups,
    held_out_predictions,
    identified_setup,
    line_figures,
    param_table,
)
from dbbcal.workflow.plausibility import plausibility_warnings
from dbbcal.workflow.pose_outcomes import kind_residuals, pose_outcomes, tool_point_table
from dbbcal.workflow.prediction import ParameterCovariance, predicted_figures
from dbbcal.workflow.setup_diagnostics import setup_diagnostics
from dbbcal.workflow.verdict import JudgedClass, Verdict, judge_calibration
from dbbcal.workflow.workspace import WorkspaceChange, workspace_change

if TYPE_CHECKING:
    from dbbcal.workflow.fitted_parameters import FittedParameters

__all__ = ["CalibrationOutcomes", "calibration_outcomes", "convergence_runs"]


@dataclass
class CalibrationOutcomes:
    """What a calibration means for its campaign (mm, rad).

    Attributes
    ----------
    circles, setups:
        :class:`~dbbcal.workflow.outcomes.CircleOutcome` per circle and
        :class:`~dbbcal.workflow.outcomes.SetupOutcome` per set-up (CCW + CW).
    circle_figure_changes:
        :func:`~dbbcal.workflow.circle_figure_changes.circle_figure_changes` of them
        (results.json ``headline``; its ``worse_first`` are the verdict's sentences of the
        classes that got worse).
    residual_before_mm, residual_after_mm:
        (m,) all residuals, unweighted, in-sample.
    params:
        :func:`~dbbcal.workflow.outcomes.param_table` of the result.
    convergence:
        (||S|| series, accepted flags), :func:`~dbbcal.workflow.outcomes.convergence_series`.
    lines:
        :class:`~dbbcal.workflow.outcomes.LineFigures` per interferometer line.
    workspace:
        :class:`~dbbcal.workflow.workspace.WorkspaceChange` or None (``workspace_note``
        says why).
    verdict:
        The :class:`~dbbcal.workflow.verdict.Verdict` (:func:`~dbbcal.workflow.verdict.
        judge_calibration` of :func:`~dbbcal.workflow.judged.calibration_classes` and the
        plausibility warnings): the one source of the state, the exit code and every
        warning.
    shares:
        ``{circle: [CombinationShare]}``,
        :func:`~dbbcal.workflow.combination_shares.combination_shares` (what each fitted
        combination does to each circle; {} without combinations).
    predictions:
        The predicted figures of each circle with their standard uncertainty.
    diagnostics:
        :class:`~dbbcal.workflow.setup_diagnostics.SetupDiagnostics` per set-up: the ranked
        lists of what each error source contributes to the measured circles. Computed on
        first use by ``diagnostics_of`` (the ranked fits cost about as much as the
        identification: a caller that reads only the verdict and the figures, such as the
        virtual cell's draws, does not pay for them); [] when ``diagnostics_of`` is None.
    fitted:
        :class:`~dbbcal.workflow.fitted_parameters.FittedParameters`: the fitted
        combinations and the parameter changes they imply, each with its status.
    poses, kinds, tool_points:
        :class:`~dbbcal.workflow.pose_outcomes.PoseOutcome` per pose set and station, the
        residual RMS of each kind of reading on its own
        (:func:`~dbbcal.workflow.pose_outcomes.kind_residuals`) and the tool points
        (:func:`~dbbcal.workflow.pose_outcomes.tool_point_table`).
    """

    circles: list[CircleOutcome]
    setups: list[SetupOutcome]
    circle_figure_changes: dict
    residual_before_mm: np.ndarray
    residual_after_mm: np.ndarray
    params: dict
    convergence: tuple[list[float], list[bool]]
    lines: list[LineFigures] = field(default_factory=list)
    workspace: WorkspaceChange | None = None
    workspace_note: str = ""
    verdict: Verdict | None = None
    shares: dict = field(default_factory=dict)
    predictions: dict = field(default_factory=dict)
    """``{circle: {"re": FigurePrediction, "G": FigurePrediction}}``: each circle's
    predicted 'after' figures with their uncertainty (:mod:`dbbcal.workflow.prediction`)."""
    diagnostics_of: Callable[[], list] | None = field(default=None, repr=False)
    convergence_runs: list = field(default_factory=list)
    """[(label, ||S|| series, accepted flags)], one per solver run
    (:func:`convergence_runs`)."""
    fitted: FittedParameters | None = None
    poses: list = field(default_factory=list)
    kinds: dict = field(default_factory=dict)
    tool_points: dict = field(default_factory=dict)

    @cached_property
    def diagnostics(self) -> list:
        """The set-ups' :class:`~dbbcal.workflow.setup_diagnostics.SetupDiagnostics`,
        made by ``diagnostics_of`` on first use (class docstring)."""
        return [] if self.diagnostics_of is None else list(self.diagnostics_of())

    @property
    def warnings(self) -> list[str]:
        """Every warning of the verdict (plausibility, then each class that got worse)."""
        return [] if self.verdict is None else list(self.verdict.warnings)

    def __repr__(self) -> str:
        return (f"CalibrationOutcomes({len(self.circles)} circles in {len(self.setups)} "
                f"set-ups, {len(self.lines)} lines, {len(self.poses)} pose sets, "
                f"{self.verdict!r})")


def convergence_runs(result) -> list[tuple[str, list[float], list[bool]]]:
    """The convergence series of a calibration result split into its solver runs
    (the default fit solves more than once, e.g. all candidate combinations and then the
    ones kept): a run starts where ||S|| rises, which no step of a run does (the paper's
    method records ||S|| before each step, LM after accepted ones only). Each run is
    labelled by its iterations; the start (before the first run) and the final ||S||
    (after the last) are added as :func:`~dbbcal.workflow.outcomes.convergence_series`
    adds them."""
    norms, flags = convergence_series(result)
    bounds = [0] + [k for k in range(1, len(norms))
                    if norms[k] > norms[k - 1] * (1 + 1e-9)] + [len(norms)]
    out = []
    for m, (a, b) in enumerate(pairwise(bounds)):
        if b - a < 1:
            continue
        label = (f"solver run {m + 1} (points {a}-{b - 1})" if len(bounds) > 2
                 else "solver run")
        out.append((label, norms[a:b], flags[a:b]))
    return out


def calibration_outcomes(result, campaign, *,
                         held_out: Mapping[str, HeldOutPrediction] | None = None,
                         workspace: bool = True, diagnostics: bool = True,
                         strict: bool = False, extra_classes: Sequence[JudgedClass] = (),
                         plausibility: Sequence[str] | None = None) -> CalibrationOutcomes:
    """The :class:`CalibrationOutcomes` of ``result`` (a
    :class:`~dbbcal.identification.identify.CalibrationResult`) on ``campaign``.

    ``held_out``: ``{circle name: HeldOutPrediction}`` of a cross-validation (default the
    result's ``held_out`` attribute, if any); ``workspace``: compute the workspace map;
    ``diagnostics``: the ranked diagnostics of the set-ups; ``strict``: any warning
    refuses the model (``--strict``); ``extra_classes``: judged classes of other parts of
    the calibration (families, pose kinds) for the verdict; ``plausibility``: the
    plausibility warnings (default
    :func:`~dbbcal.workflow.plausibility.plausibility_warnings` of the result).
    """
    nuis, bar_offset_mm = identified_setup(result)
    held = dict(held_out) if held_out is not None else held_out_predictions(result)
    circles, r_before, r_after = circle_outcomes(campaign, result.calibrated, nuis,
                                                 bar_offset_mm, held_out=held,
                                                 families=getattr(result, "families", ()))
    setups = group_setups(campaign, circles)
    ws, note = None, ""
    if workspace and circles:
        try:
            ws = workspace_change(campaign, result.calibrated)
            if ws is None:
                note = "the circles do not share one plane"
        except DbbcalError as exc:  # an aid only: an IK grid failure must not stop it
            note = str(exc)
    poses = pose_outcomes(result, campaign, r_before, r_after)
    verdict = judge_calibration(result, calibration_classes(result, circles, setups, poses),
                                plausibility_warnings(result, campaign)
                                if plausibility is None else plausibility, strict=strict,
                                extra_classes=extra_classes)
    head = circle_figure_changes(circles, setups)
    head["worse_first"] = [c.sentence() for c in verdict.worse]
    resolved = campaign.resolved()
    predictions = {}
    if circles:
        circ_only = replace(resolved, lines=[], poses=[])
        predictions = predicted_figures(
            circ_only, result.calibrated, ParameterCovariance.from_result(result),
            residuals={o.name: o.residual_after_mm for o in circles},
            sources={o.name: o.after_source for o in circles},
            known={o.name: (o.angle_rad, o.radius_after_mm, o.after.re_mm, o.after.G_mm)
                   for o in circles})
    return CalibrationOutcomes(circles, setups, head, r_before, r_after,
                               param_table(result), convergence_series(result),
                               line_figures(campaign), ws, note, verdict,
                               combination_shares(result, campaign), predictions,
                               diagnostics_of=(partial(setup_diagnostics, campaign, setups)
                                               if diagnostics else None),
                               convergence_runs=convergence_runs(result),
                               fitted=fitted_parameters(result, resolved),
                               poses=poses,
                               kinds=kind_residuals(result, campaign, r_before, r_after),
                               tool_points=tool_point_table(result, campaign))
