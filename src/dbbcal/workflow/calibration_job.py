"""One campaign calibrated into one folder: what ``dbbcal calibrate CAMPAIGN --out DIR``
writes, shared by the single run and every robot of a fleet (:mod:`dbbcal.workflow.fleet`),
so that the two write the same bytes.

The steps: read the campaign (the campaign's own ``priors`` key, where it has one, in place
of the options' priors file), resolve and check its joints, calibrate through the front
door :func:`dbbcal.calibrate`, and write the folder: the report and the data files of a
calibration (``report.html``, ``figures/``, ``results.json`` and, when the model may be
used, ``calibrated_robot.toml``), or the report of a calibration that failed. The folder
writers live in :mod:`dbbcal.report.folders`, a layer above this one: the caller hands
them in (:class:`FolderWriters`).

The calibration's verdict (:mod:`dbbcal.workflow.verdict`, made once by the front door) is
the run's: under ``--strict`` any warning refuses the model, which is written as refused
(no ``calibrated_robot.toml``, exit 1), not raised
(:attr:`~dbbcal.workflow.results.Calibration.refused`).
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from dbbcal.errors import ComputationError
from dbbcal.identification.config import CalibrationConfig
from dbbcal.progress import Progress, note
from dbbcal.workflow.api import calibrate
from dbbcal.workflow.calibration_run import (
    campaign_config,
    nominal_identifiability,
    prepare_campaign,
)
from dbbcal.workflow.outcomes import line_figures

__all__ = ["STATES", "CalibrationJob", "CampaignRun", "FolderWriters", "calibrate_into"]

STATES = ("calibrated", "not-applied", "failed")
"""What became of a campaign: a model written; a result written without a model (the
verdict's ``not-applied`` or ``refused``: nothing applied, not converged, residuals worse,
or a warning under ``--strict``); no result (bad input, nothing identifiable, a solver
failure)."""


@dataclass(frozen=True)
class FolderWriters:
    """The writers of a calibration's folder (the report layer's, handed in by the
    caller): ``report(calibration, folder, *, progress, extra, campaign_file,
    options, polar_range_um)`` and ``failure(folder, campaign, reason, *, identifiability,
    lines, force, extra)``, i.e. :func:`dbbcal.report.folders.render_report_folder` and
    :func:`~dbbcal.report.folders.write_failure_folder`. Module-level functions, so that
    a job pickles for worker processes."""

    report: Callable
    failure: Callable


@dataclass(frozen=True)
class CalibrationJob:
    """The options of a run, applied to every campaign of it.

    Attributes
    ----------
    config:
        The :class:`~dbbcal.identification.config.CalibrationConfig` (a campaign's own priors
        file replaces ``config.priors`` for that campaign).
    options:
        The options as recorded in results.json and the model's provenance (``priors``
        is set per campaign to the file used).
    allow_outside_data:
        Accept data files outside a campaign's folder.
    polar_range_um:
        The radial scale (low, high) of every polar plot, um; None: the worst circle's.
    """

    config: CalibrationConfig
    options: dict = field(default_factory=dict)
    allow_outside_data: bool = False
    polar_range_um: tuple[float, float] | None = None


@dataclass(frozen=True)
class CampaignRun:
    """What :func:`calibrate_into` did with one campaign.

    ``state`` is one of :data:`STATES` (``failed`` here means the calibration itself
    failed: a failure report was written); ``reason`` why it is not ``calibrated`` ("" if
    it is); ``warnings`` the verdict's (every warning); ``results`` the results.json written;
    ``written`` ``{label: path}`` of every file written (in the folder given).
    """

    campaign: str
    state: str
    reason: str
    warnings: tuple[str, ...]
    results: dict
    written: dict


def _checked_priors(config: CalibrationConfig, campaign) -> None:
    """Read the priors file of ``config`` and check it against the campaign's robot (every
    considered parameter has its sigma): InputError naming the file and key, before any
    computation."""
    priors = config.resolved_priors()
    if priors is None:
        return
    robot = campaign.robot
    considered = robot.params.size if config.include_base_tool else robot.n_kinematic
    priors.for_model(robot, robot.param_names[:considered])


def calibrate_into(folder: str | os.PathLike, campaign_file: str | os.PathLike,
                   job: CalibrationJob, writers: FolderWriters, *,
                   progress: Progress | None = None) -> CampaignRun:
    """Calibrate the campaign ``campaign_file`` with ``job`` and write its whole folder
    into ``folder`` (created; existing files are replaced: the caller owns the folder,
    e.g. a :class:`~dbbcal.run_folder.RunFolder`'s staging folder).

    Raises
    ------
    InputError
        Bad campaign, data or priors (nothing is written then).
    """
    prepared = prepare_campaign(campaign_file, job.config,
                                allow_outside_data=job.allow_outside_data, progress=progress)
    campaign = prepared.campaign
    config = campaign_config(campaign, job.config)
    _checked_priors(config, campaign)
    options = dict(job.options)
    if "priors" in options:                  # the file used: the campaign's own, or the run's
        options["priors"] = config.to_json_dict()["priors"]
    extra = {"campaign": str(campaign_file), "robot": campaign.robot.name,
             "options": options, "joint_check": prepared.joint_check}
    try:
        cal = calibrate(campaign, config, progress=progress)
    except ComputationError as exc:
        return _failure(folder, campaign_file, campaign, config, str(exc), extra, writers)
    note(progress, "writing the report")
    written = writers.report(cal, folder, progress=progress, extra=extra,
                             campaign_file=campaign_file, options=options,
                             polar_range_um=job.polar_range_um)
    refused = cal.refused
    state = "calibrated" if not refused else "not-applied"
    return CampaignRun(str(campaign_file), state, refused, tuple(cal.warnings),
                       _results(written), dict(written))


def _failure(folder, campaign_file, campaign, config, reason: str, extra: dict,
             writers: FolderWriters) -> CampaignRun:
    """The folder of a calibration that failed, with what the analysis at the nominal
    model still knows."""
    try:
        ident = nominal_identifiability(campaign, config)
    except ComputationError:
        ident = None
    written = writers.failure(folder, campaign, reason, identifiability=ident,
                              lines=line_figures(campaign), force=True, extra=extra)
    return CampaignRun(str(campaign_file), "failed", reason, (), _results(written),
                       dict(written))


def _results(written: dict) -> dict:
    return json.loads(Path(written["results.json"]).read_text(encoding="utf-8"))
