"""The steps of a calibration run, shared by :func:`dbbcal.calibrate` and ``dbbcal
calibrate``: the campaign made ready (joint choice, nominal inverse kinematics with a
progress bar, the logged-joint check), the identification with the config's options,
and what a failed identification still knows (the identifiability at the nominal model).

Progress: the one protocol of :mod:`dbbcal.progress` (``progress(label, done, total)``;
a line of text per step and per solver iteration, a count over the circles).
"""

from __future__ import annotations

import os
import warnings
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np

from dbbcal.campaign import read_campaign
from dbbcal.campaign.campaign import Campaign
from dbbcal.campaign.logged_joints import check_logged_joints
from dbbcal.errors import ComputationError, InputError
from dbbcal.identification.blocks import blocks_from_campaign
from dbbcal.identification.config import CalibrationConfig
from dbbcal.identification.identifiability import IdentifiabilityResult, identifiability
from dbbcal.identification.identify import calibrate_campaign, campaign_columns, campaign_extensions
from dbbcal.identification.observations import ObservationModel
from dbbcal.identification.result import CalibrationResult
from dbbcal.progress import Progress, note, track
from dbbcal.workflow.calibration_outcomes import calibration_outcomes
from dbbcal.workflow.results import Calibration, Identifiability, RunOutcome
from dbbcal.workflow.verdict import Verdict

if TYPE_CHECKING:
    from dbbcal.workflow.calibration_outcomes import CalibrationOutcomes

__all__ = [
    "JudgedIdentification",
    "PreparedCampaign",
    "calibration_from_judged",
    "campaign_config",
    "identify_and_judge",
    "nominal_identifiability",
    "prepare_campaign",
    "read_for_config",
    "resolve_joints",
    "without_logged_joints",
]


def campaign_config(campaign, config: CalibrationConfig) -> CalibrationConfig:
    """The config of ``campaign``'s calibration: ``config``, with the campaign's own priors
    file (its ``priors`` key, :attr:`~dbbcal.campaign.campaign.Campaign.priors_file`) in
    place of the config's where it has one. InputError (naming the campaign) when the
    config's method or rule uses no priors."""
    own = getattr(campaign, "priors_file", None)
    if own is None or own == config.priors:
        return config
    try:
        return config.replace(priors=own)
    except InputError as exc:
        raise InputError(f"{campaign.source}: priors = {own!r}: {exc}") from None


def without_logged_joints(campaign):
    """The campaign with the CSVs' joint columns dropped (joints by nominal IK)."""
    circles = [replace(c, data=replace(c.data, joints_deg=None), joints_rad=None,
                       joints_source="") for c in campaign.circles]
    return replace(campaign, circles=circles)


def read_for_config(path: str | os.PathLike, config: CalibrationConfig, *,
                    allow_outside_data: bool = False, range_check: bool = True):
    """The campaign TOML at ``path`` read (joints not resolved) as ``config`` says: the
    DBB measuring range ``config.range_mm`` checked unless ``range_check`` is False, the
    logged joints dropped for ``config.joints == "ik"`` (:func:`dbbcal.read_campaign`)."""
    campaign = read_campaign(path, resolve=False,
                             range_mm=config.range_mm if range_check else None,
                             allow_outside_data=allow_outside_data)
    return without_logged_joints(campaign) if config.joints == "ik" else campaign


def resolve_joints(campaign, progress: Progress | None = None):
    """The campaign with every circle's and line's nominal-IK joints (where it has none),
    one circle at a time so that ``progress`` can count them: the same joints as
    :meth:`~dbbcal.campaign.Campaign.resolved`, which it calls per circle."""
    todo = [c for c in campaign.circles if c.joints_rad is None]
    todo_lines = [ln for ln in campaign.lines if ln.joints_rad is None]
    if not todo and not todo_lines:
        return campaign
    circles = {c.name: c for c in campaign.circles}
    for c in track(todo, "inverse kinematics of the circles", progress):
        one = replace(campaign, circles=[c], lines=[])
        circles[c.name] = one.resolved().circles[0]
    lines = {ln.name: ln for ln in campaign.lines}
    for ln in todo_lines:
        one = replace(campaign, circles=[], lines=[ln])
        lines[ln.name] = one.resolved().lines[0]
    return replace(campaign, circles=[circles[c.name] for c in campaign.circles],
                   lines=[lines[ln.name] for ln in campaign.lines])


def nominal_identifiability(campaign, config: CalibrationConfig, **options):
    """The :class:`~dbbcal.identification.identifiability.IdentifiabilityResult` of a
    (resolved) campaign at the nominal model, over the parameters ``config`` considers;
    ``options`` go to :func:`~dbbcal.identification.identifiability.identifiability`."""
    robot = campaign.robot
    obs = ObservationModel(robot, blocks_from_campaign(campaign),
                           columns=campaign_columns(campaign, config.include_base_tool),
                           bar_offset=config.bar_offset,
                           extensions=campaign_extensions(campaign))
    return identifiability(obs, **options)


@dataclass(frozen=True)
class PreparedCampaign:
    """A campaign ready to calibrate: joints resolved as ``config.joints`` says, and
    ``joint_check`` (:func:`~dbbcal.campaign.logged_joints.check_logged_joints`: do the
    logged joints belong to the campaign's robot)."""

    campaign: Campaign
    joint_check: dict


def prepare_campaign(path: str | os.PathLike, config: CalibrationConfig, *,
                     allow_outside_data: bool = False,
                     progress: Progress | None = None) -> PreparedCampaign:
    """Read the campaign TOML at ``path`` (bad input: :class:`~dbbcal.errors.InputError`
    naming the file, row or key), apply ``config.joints``, resolve the joints by nominal
    inverse kinematics where needed and check the logged ones."""
    note(progress, f"reading {path}")
    campaign = resolve_joints(read_for_config(path, config,
                                              allow_outside_data=allow_outside_data), progress)
    return PreparedCampaign(campaign, check_logged_joints(campaign))


@dataclass(frozen=True)
class JudgedIdentification:
    """The outcome of :func:`identify_and_judge`: the
    :class:`~dbbcal.identification.identify.CalibrationResult` (None when the identification
    failed) with its ``outcomes`` (:class:`~dbbcal.workflow.calibration_outcomes.
    CalibrationOutcomes`) and their ``verdict`` (:class:`~dbbcal.workflow.verdict.Verdict`:
    ``warnings`` and ``refused`` are read from it); or ``error`` (why it failed) with the
    nominal ``identifiability`` (None when that failed too)."""

    result: CalibrationResult | None = None
    outcomes: CalibrationOutcomes | None = None
    error: str = ""
    identifiability: IdentifiabilityResult | None = None

    @property
    def verdict(self):
        """The verdict of the result (a ``failed`` one when the identification failed)."""
        if self.outcomes is None:
            return Verdict("failed", refusal=self.error or "the calibration failed")
        return self.outcomes.verdict

    @property
    def warnings(self) -> list[str]:
        """Every warning of the verdict."""
        return list(self.verdict.warnings)

    @property
    def refused(self) -> str:
        """Why the model must not be used ("" if it may)."""
        return self.verdict.refusal


def identify_and_judge(campaign, config: CalibrationConfig, *,
                       progress: Progress | None = None, with_identifiability: bool = True,
                       extra_classes=()) -> JudgedIdentification:
    """Identify a (resolved) campaign's robot with ``config`` and judge the result: its
    outcomes and their verdict (:func:`~dbbcal.workflow.calibration_outcomes.
    calibration_outcomes`, with ``config.strict`` and the ``extra_classes`` other parts
    judged); a :class:`~dbbcal.errors.ComputationError` of the solver is returned as
    ``error`` with what the analysis at the nominal model still knows (unless
    ``with_identifiability`` is False), so that a report of the failure can be
    written."""
    note(progress, f"{len(campaign.circles)} circle(s), {len(campaign.lines)} line(s), "
         f"{campaign.n_readings} readings; identifying ({config.method})")
    try:
        result = calibrate_campaign(campaign, config=config, progress=progress)
    except ComputationError as exc:
        ident = None
        try:
            if with_identifiability:
                ident = nominal_identifiability(campaign, config)
        except ComputationError:
            pass
        return JudgedIdentification(error=str(exc), identifiability=ident)
    note(progress, "judging the result (per-circle outcomes, verdict)")
    outcomes = calibration_outcomes(result, campaign, strict=config.strict,
                                    extra_classes=extra_classes)
    return JudgedIdentification(result, outcomes)


def calibration_from_judged(judged: JudgedIdentification, campaign, config: CalibrationConfig):
    """The :class:`~dbbcal.workflow.results.Calibration` of a successful ``judged``
    identification on the (resolved) ``campaign``: its outcomes (each circle's 'after' from the
    cross-validation fold that held it out, where there is one) and their verdict, one
    :class:`~dbbcal.workflow.results.RunOutcome` per circle and interferometer line. What
    :func:`dbbcal.calibrate` returns and ``dbbcal calibrate`` writes."""


    if judged.result is None:
        raise ComputationError(judged.error or "the calibration failed")
    result = judged.result
    outcomes = judged.outcomes
    by_name = {o.name: o for o in outcomes.circles}
    runs = []
    for name in result.block_names:
        rb, ra = result.block_rms_before_mm[name], result.block_rms_after_mm[name]
        o = by_name.get(name)
        if o is None:
            runs.append(RunOutcome(name, "line", rb, ra))
            continue
        runs.append(RunOutcome(
            name, o.kind, o.residual_rms_before_mm, o.residual_rms_after_mm,
            centre_mm=np.asarray(o.centre_mm, float),
            identified_centre_mm=o.identified_centre_mm, re_before_mm=o.re_before_mm,
            re_after_predicted_mm=o.re_after_mm, g_before_mm=o.g_before_mm,
            g_after_predicted_mm=o.g_after_mm, angle_rad=o.angle_rad,
            radius_before_mm=o.radius_before_mm, radius_after_mm=o.radius_after_mm))
    return Calibration(result, campaign, config, Identifiability(result.identifiability, config),
                       tuple(runs), outcomes.verdict, setups=tuple(outcomes.setups),
                       residuals_before_mm=outcomes.residual_before_mm, outcomes=outcomes)


_DEPRECATED = {"Attempt": "JudgedIdentification", "attempt_calibration": "identify_and_judge",
               "calibration_of": "calibration_from_judged"}
"""The names of this module's first version (docs/api.md listed them), now deprecated."""


def __getattr__(name: str):
    if name in _DEPRECATED:
        new = _DEPRECATED[name]
        warnings.warn(f"dbbcal.workflow.calibration_run.{name} is deprecated; use {new}",
                      DeprecationWarning, stacklevel=2)
        return globals()[new]
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
