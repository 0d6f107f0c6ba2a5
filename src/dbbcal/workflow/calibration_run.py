"""The steps of a calibration run, shared by :func:`dbbcal.calibrate` and ``dbbcal
calibrate``: the campaign made ready (joint choice, nominal inverse kinematics with a
progress bar, the logged-joint check), the identification with the config's options,
and what a failed identification still knows (the identifiability at the nominal model).

Progress protocols: ``say`` receives a line of text per step (and per solver
iteration); ``wrap`` is ``(iterable, label) -> iterable`` around the steps that iterate
(a progress bar, or a pass-through).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field, replace

from dbbcal.errors import ComputationError
from dbbcal.workflow.config import CalibrationConfig

__all__ = ["Attempt", "PreparedCampaign", "attempt_calibration", "nominal_identifiability",
           "prepare_campaign", "resolve_joints", "without_logged_joints"]

Say = Callable[[str], None]
Wrap = Callable[[Iterable, str], Iterator]


def without_logged_joints(campaign):
    """The campaign with the CSVs' joint columns dropped (joints by nominal IK)."""
    circles = [replace(c, data=replace(c.data, joints_deg=None), joints_rad=None,
                       joints_source="") for c in campaign.circles]
    return replace(campaign, circles=circles)


def resolve_joints(campaign, wrap: Wrap | None = None):
    """The campaign with every circle's and line's nominal-IK joints (where it has none),
    one circle at a time so that ``wrap`` can show the progress: the same joints as
    :meth:`~dbbcal.calibration.campaign.Campaign.resolved`, which it calls per circle."""
    todo = [c for c in campaign.circles if c.joints_rad is None]
    todo_lines = [ln for ln in campaign.lines if ln.joints_rad is None]
    if not todo and not todo_lines:
        return campaign
    circles = {c.name: c for c in campaign.circles}
    for c in (wrap(todo, "inverse kinematics of the circles") if wrap else todo):
        one = replace(campaign, circles=[c], lines=[])
        circles[c.name] = one.resolved().circles[0]
    lines = {ln.name: ln for ln in campaign.lines}
    for ln in todo_lines:
        one = replace(campaign, circles=[], lines=[ln])
        lines[ln.name] = one.resolved().lines[0]
    return replace(campaign, circles=[circles[c.name] for c in campaign.circles],
                   lines=[lines[ln.name] for ln in campaign.lines])


def nominal_identifiability(campaign, config: CalibrationConfig, **options):
    """The :class:`~dbbcal.calibration.identifiability.IdentifiabilityResult` of a
    (resolved) campaign at the nominal model, over the parameters ``config`` considers;
    ``options`` go to :func:`~dbbcal.calibration.identifiability.identifiability`."""
    from dbbcal.calibration.identifiability import identifiability
    from dbbcal.calibration.observations import ObservationModel, blocks_from_campaign

    robot = campaign.robot
    cols = range(robot.params.size) if config.include_base_tool else range(robot.n_kinematic)
    obs = ObservationModel(robot, blocks_from_campaign(campaign), columns=list(cols),
                           bar_offset=config.bar_offset)
    return identifiability(obs, **options)


@dataclass(frozen=True)
class PreparedCampaign:
    """A campaign ready to calibrate: joints resolved as ``config.joints`` says, and
    ``joint_check`` (:func:`~dbbcal.calibration.consistency.check_logged_joints`: do the
    logged joints belong to the campaign's robot)."""

    campaign: object
    joint_check: dict


def prepare_campaign(path: str | os.PathLike, config: CalibrationConfig, *,
                     allow_outside_data: bool = False, say: Say | None = None,
                     wrap: Wrap | None = None) -> PreparedCampaign:
    """Read the campaign TOML at ``path`` (bad input: :class:`~dbbcal.errors.InputError`
    naming the file, row or key), apply ``config.joints``, resolve the joints by nominal
    inverse kinematics where needed and check the logged ones."""
    from dbbcal.calibration.consistency import check_logged_joints
    from dbbcal.workflow.front import read_campaign

    if say:
        say(f"reading {path}")
    campaign = resolve_joints(read_campaign(path, config,
                                            allow_outside_data=allow_outside_data), wrap)
    return PreparedCampaign(campaign, check_logged_joints(campaign))


@dataclass(frozen=True)
class Attempt:
    """The outcome of :func:`attempt_calibration`: the
    :class:`~dbbcal.calibration.identify.CalibrationResult` (None when the identification
    failed) with its plausibility ``warnings`` and ``refused`` (why the model must not be
    used, "" if it may); or ``error`` (why it failed) with the nominal ``identifiability``
    (None when that failed too)."""

    result: object = None
    warnings: list[str] = field(default_factory=list)
    refused: str = ""
    error: str = ""
    identifiability: object = None


def attempt_calibration(campaign, config: CalibrationConfig, *,
                        say: Say | None = None) -> Attempt:
    """Identify a (resolved) campaign's robot with ``config`` and judge the result
    (:mod:`dbbcal.workflow.plausibility`); a :class:`~dbbcal.errors.ComputationError` of
    the solver is returned as ``error`` with what the analysis at the nominal model
    still knows, so that a report of the failure can be written."""
    from dbbcal.calibration.identify import calibrate_campaign
    from dbbcal.workflow.plausibility import plausibility_warnings, refusal

    if say:
        say(f"{len(campaign.circles)} circle(s), {len(campaign.lines)} line(s), "
            f"{campaign.n_readings} readings; identifying ({config.method})")
    try:
        result = calibrate_campaign(campaign, config.method, progress=say,
                                    **config.identify_options())
    except ComputationError as exc:
        ident = None
        try:
            ident = nominal_identifiability(campaign, config)
        except ComputationError:
            pass
        return Attempt(error=str(exc), identifiability=ident)
    warnings = plausibility_warnings(result, campaign)
    return Attempt(result, warnings, refusal(result, warnings, config.strict, config.method))
