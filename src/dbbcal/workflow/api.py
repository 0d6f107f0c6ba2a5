"""The front door: read, analyse, calibrate, compensate, verify, from Python.

::

    import dbbcal
    campaign = dbbcal.read_campaign("examples/epson-30-planes/campaign.toml")
    config = dbbcal.CalibrationConfig(method="lm")
    print(dbbcal.analyse(campaign, config).summary())
    cal = dbbcal.calibrate(campaign, config)
    dbbcal.write_report(cal, "cal")                # what `dbbcal calibrate` writes
    new = dbbcal.compensate(cal, "program.csv")    # corrected joint commands
    new.write("program-compensated.csv")
    ver = dbbcal.verify(["after/campaign.toml"], before=["before/campaign.toml"])

Each function takes a campaign (a :class:`~dbbcal.campaign.Campaign` or the
path of its TOML) and a :class:`~dbbcal.identification.config.CalibrationConfig`, and returns a
result object of :mod:`dbbcal.workflow.results`. They are built on the library's public
functions (``read_campaign``, ``identifiability``, ``calibrate_campaign``,
``compensate_program``, the verification evaluation), so they give the numbers the
command line gives (``tests/workflow/test_api.py`` checks it against ``dbbcal
calibrate``'s results.json). Walk-through: docs/api.md.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Sequence

import numpy as np

from dbbcal.arguments import (
    array_argument,
    flag_argument,
    joints_argument,
    number_argument,
    path_argument,
    type_name,
)
from dbbcal.campaign import Campaign
from dbbcal.compensation.calibrated_robot import CalibratedRobot
from dbbcal.compensation.family_correction import compensate_program_with_families
from dbbcal.compensation.joint_correction import (
    JointProgram,
    compensate_program,
    read_program_csv,
)
from dbbcal.errors import ComputationError, InputError, InputTypeError
from dbbcal.fileio import MAX_JOINT_DEG, MAX_LENGTH_MM, MAX_PAYLOAD_KG
from dbbcal.identification.config import CalibrationConfig
from dbbcal.kinematics import RobotModel, load_robot
from dbbcal.progress import Progress
from dbbcal.workflow.calibration_run import (
    calibration_from_judged,
    campaign_config,
    identify_and_judge,
    nominal_identifiability,
    read_for_config,
    without_logged_joints,
)
from dbbcal.workflow.results import (
    Calibration,
    CompensatedProgram,
    Identifiability,
    Verification,
)
from dbbcal.workflow.verification import evaluate_verification, load_inputs
from dbbcal.workflow.verification_run import check_comparable
from dbbcal.workflow.verify_prediction import add_predictions, read_calibration_folder

__all__ = ["analyse", "calibrate", "compensate", "read_campaign", "verify"]

PathLike = str | os.PathLike


def read_campaign(path: PathLike, config: CalibrationConfig | None = None, *,
                  allow_outside_data: bool = False, range_check: bool = True):
    """Read and validate a campaign TOML and its data files (docs/formats.md).

    The joints are not resolved yet (the nominal inverse kinematics runs when a function
    needs them). ``config`` supplies the DBB measuring range (``range_mm``) and which
    joints to use (``joints``: ``"ik"`` drops the CSVs' logged joints).
    ``allow_outside_data`` accepts data files outside the campaign's folder (absolute or
    ``../`` paths); ``range_check=False`` skips the measuring-range check of the readings
    (an analysis of the commanded geometry, as ``dbbcal identifiability``, needs none).

    Raises
    ------
    InputTypeError
        An argument of the wrong type (``path`` not a str or os.PathLike, ``config`` not a
        CalibrationConfig, a flag not a bool).
    MissingInputError
        No such campaign file.
    InputError
        Naming the file, the row or key, and the fix.
    """
    path = path_argument(path, "read_campaign: path")
    return read_for_config(path, _config(config),
                           allow_outside_data=flag_argument(
                               allow_outside_data, "read_campaign: allow_outside_data"),
                           range_check=flag_argument(range_check, "read_campaign: range_check"))


def _campaign(campaign, config: CalibrationConfig):
    """A resolved Campaign from a Campaign or a path, with the config's joint choice."""
    if isinstance(campaign, str | os.PathLike):
        campaign = read_campaign(campaign, config)
    elif not isinstance(campaign, Campaign):
        raise InputTypeError(f"campaign: expected a Campaign or the path of a campaign TOML, "
                             f"got {type_name(campaign)}; read one with dbbcal.read_campaign.")
    elif config.joints == "ik":
        campaign = without_logged_joints(campaign)
    return campaign.resolved()


def _config(config) -> CalibrationConfig:
    if config is None:
        return CalibrationConfig()
    if not isinstance(config, CalibrationConfig):
        raise InputTypeError(f"config: expected a dbbcal.CalibrationConfig, got "
                             f"{type_name(config)}.")
    return config


def _progress(progress) -> Progress | None:
    if progress is not None and not callable(progress):
        raise InputTypeError(f"progress: expected None or a callable progress(label, done, "
                             f"total), got {type_name(progress)}.")
    return progress


def analyse(campaign, config: CalibrationConfig | None = None) -> Identifiability:
    """Which parameters ``campaign`` can determine, at the nominal model (what
    ``dbbcal identifiability`` prints): rank, identifiable and unidentifiable parameters,
    the relations of the unidentifiable ones, conditioning."""
    cfg = _config(config)
    camp = _campaign(campaign, cfg)
    return Identifiability(nominal_identifiability(camp, cfg, **cfg.analysis_options()), cfg)


def calibrate(campaign, config: CalibrationConfig | None = None, *,
              progress: Progress | None = None) -> Calibration:
    """Identify the robot of ``campaign``: the identifiable parameters with every set-up's
    centre ball (and interferometer zero), the per-set-up outcomes and the plausibility
    warnings (what ``dbbcal calibrate`` computes: :func:`identify_and_judge
    <dbbcal.workflow.calibration_run.identify_and_judge>`, then :func:`calibration_from_judged
    <dbbcal.workflow.calibration_run.calibration_from_judged>`). ``.write(folder)`` writes its data
    files; :func:`dbbcal.write_report` the whole folder ``dbbcal calibrate`` writes.

    ``progress``: a :data:`dbbcal.progress.Progress` (a line of text per step and per
    solver iteration).

    The result's ``verdict`` is the one ``dbbcal calibrate`` exits by: ``applied`` (the
    model may be used), ``state``, ``warnings`` (plausibility, and every judged class
    that got worse), ``refused`` (why not). A fit that applied nothing, did not converge,
    made the residuals worse or, with ``config.strict``, has any warning is returned with
    ``applied`` False (compensation then refuses it), as the command writes no model.

    A campaign's own priors file (its ``priors`` key) takes the place of ``config.priors``
    for it (:func:`~dbbcal.workflow.calibration_run.campaign_config`; the result's
    ``config`` says which was used).

    Raises
    ------
    InputError
        Bad campaign or config.
    ComputationError
        Nothing identifiable or a solver failure.
    """
    cfg = _config(config)
    progress = _progress(progress)
    camp = _campaign(campaign, cfg)
    cfg = campaign_config(camp, cfg)
    judged = identify_and_judge(camp, cfg, progress=progress, with_identifiability=False)
    if judged.error:
        raise ComputationError(judged.error)
    return calibration_from_judged(judged, camp, cfg)


def compensate(calibration_or_model, program=None, nominal=None, *, q_deg=None, q_rad=None,
               position_only: bool = False, tol_mm: float = 1e-9,
               tol_rad: float = 1e-9, payload_kg: float | None = None) -> CompensatedProgram:
    """Corrected joint commands: reach with the calibrated model what the nominal one
    promised at each command of ``program`` (Newton-Raphson through the model).

    Parameters
    ----------
    calibration_or_model:
        A :class:`~dbbcal.workflow.results.Calibration` (its nominal robot is used; one
        that was not applied raises; its parameter families are inverted with the
        geometry), or a calibrated :class:`~dbbcal.RobotModel` or
        :class:`~dbbcal.compensation.calibrated_robot.CalibratedRobot` (then ``nominal``
        is required).
    program:
        A :class:`~dbbcal.compensation.joint_correction.JointProgram` or the path of a
        program CSV (degrees; docs/formats.md). An (N, n) array here is deprecated: it
        means radians, as before, with a :class:`DeprecationWarning`.
    q_deg, q_rad:
        Instead of ``program``: the (N, n) joint commands in degrees or in radians (mm for
        a prismatic joint either way).
    nominal:
        The nominal robot (a RobotModel, a preset name or a robot TOML path).
    position_only, tol_mm, tol_rad:
        Correct the tool-point position only; tolerances of the inverse kinematics.
    payload_kg:
        The payload the program carries (a model with a compliance family), kg.

    Raises
    ------
    ComputationError
        The calibration was not applied (its verdict's state is not ``calibrated``: it
        applied nothing, did not converge, made the residuals worse, or was refused under
        ``strict``). A calibration with warnings is compensated with, and its warnings
        are repeated as a :class:`UserWarning`.
    InputTypeError
        An argument of the wrong type (not a Calibration or RobotModel, a program that is
        not a path, JointProgram or array of numbers).
    InputError
        No nominal robot for a bare model, a program that does not fit the robot (shape,
        NaN, beyond +-100,000 deg), a tolerance that is not a positive number up to 1.
    """
    position_only = flag_argument(position_only, "compensate: position_only")
    tol_mm = number_argument(tol_mm, "compensate: tol_mm", lo=0, lo_open=True, hi=1, unit="mm")
    tol_rad = number_argument(tol_rad, "compensate: tol_rad", lo=0, lo_open=True, hi=1,
                              unit="rad")
    if payload_kg is not None:
        payload_kg = number_argument(payload_kg, "compensate: payload_kg", lo=0,
                                     lo_open=False, hi=MAX_PAYLOAD_KG, unit="kg")
    model, nominal, geometry = _models(calibration_or_model, nominal)
    program = _program(program, q_deg, q_rad, nominal)
    names = program.names or [f"point {i + 1}" for i in range(program.q_rad.shape[0])]
    if getattr(model, "families", ()):
        res = compensate_program_with_families(nominal, model, program.q_rad,
                                               position_only=position_only, names=names,
                                               tol_mm=tol_mm, tol_rad=tol_rad,
                                               payload_kg=payload_kg)
    else:
        res = compensate_program(nominal, geometry, program.q_rad,
                                 position_only=position_only, names=names, tol_mm=tol_mm,
                                 tol_rad=tol_rad)
    return CompensatedProgram(program.with_joints(res.q), res)


def _models(calibration_or_model, nominal):
    """``(model, nominal, geometry)`` of :func:`compensate`: the calibrated model (a
    RobotModel or CalibratedRobot), the nominal RobotModel and the model's geometry."""
    if isinstance(calibration_or_model, Calibration):
        cal = calibration_or_model
        if not cal.applied:
            raise ComputationError(f"this calibration was not applied ({cal.state}: "
                                   f"{cal.refused}); do not compensate with it: fix the "
                                   "campaign and calibrate again")
        if cal.warnings:
            warnings.warn("compensating with a calibration that has warnings: "
                          + "; ".join(cal.warnings), UserWarning, stacklevel=3)
        model = cal.model
        nominal = cal.nominal if nominal is None else nominal
    elif isinstance(calibration_or_model, RobotModel | CalibratedRobot):
        model = calibration_or_model
        if nominal is None:
            raise InputError("compensate: a bare calibrated model needs nominal= (the robot "
                             "that was calibrated: a RobotModel, preset name or robot TOML).")
    else:
        raise InputTypeError(f"compensate: expected a Calibration or a RobotModel, got "
                             f"{type_name(calibration_or_model)}.")
    if not isinstance(nominal, RobotModel):
        nominal = load_robot(nominal)
    geometry = getattr(model, "robot", model)
    if nominal.param_names != geometry.param_names:
        raise InputError("compensate: the calibrated and the nominal model do not have the "
                         "same joints and conventions; give the nominal robot that was "
                         "calibrated.")
    return model, nominal, geometry


def _program(program, q_deg, q_rad, nominal) -> JointProgram:
    """``program`` (a JointProgram, a program CSV path, or, deprecated, joint commands in
    rad) or ``q_deg`` / ``q_rad`` as a checked JointProgram of the nominal robot's
    joints."""
    n_joints = nominal.n_joints
    if program is not None and not isinstance(program, str | os.PathLike | JointProgram):
        if q_deg is not None or q_rad is not None:
            raise InputError("compensate: give the joint commands once: q_deg= or q_rad=")
        warnings.warn("compensate: joint commands as the program argument are deprecated: "
                      "they mean radians, as before; say so with q_rad= (or give degrees "
                      "with q_deg=)", DeprecationWarning, stacklevel=3)
        q_rad = program
        program = None
    if program is None:
        program = joints_argument("compensate", nominal.prismatic, q_rad=q_rad, q_deg=q_deg)
    elif q_deg is not None or q_rad is not None:
        raise InputError("compensate: give the program or q_deg= / q_rad=, not both")
    if isinstance(program, str | os.PathLike):
        return read_program_csv(path_argument(program, "compensate: program"),
                                n_joints=n_joints)
    if isinstance(program, JointProgram):
        q = program.q_rad
    else:
        q = program
    q = array_argument(q, "compensate: program", ndim=(2,), columns=n_joints, unit="rad",
                       bound=float(np.radians(MAX_JOINT_DEG)))
    return program if isinstance(program, JointProgram) else JointProgram(q_rad=q)


def _paths(value, name: str, *, empty_ok: bool = False) -> list:
    """One path or a sequence of paths (str or os.PathLike), checked."""
    if isinstance(value, str | os.PathLike):
        return [path_argument(value, name)]
    if isinstance(value, bytes) or not isinstance(value, Sequence | set | frozenset | tuple):
        raise InputTypeError(f"{name}: expected a path or a list of paths, got "
                             f"{type_name(value)}.")
    out = [path_argument(v, f"{name}[{k}]") for k, v in enumerate(value)]
    if not out and not empty_ok:
        raise InputError(f"{name}: no files; give at least one circle CSV, interferometer CSV "
                         "or campaign TOML.")
    return out


def verify(after: PathLike | Sequence[PathLike], before: PathLike | Sequence[PathLike] | None
           = None, campaign=None, *, length_mm: float | None = None,
           range_mm: float = 1.0, calibration: PathLike | None = None) -> Verification:
    """Figures of measurements taken after compensation (what ``dbbcal verify`` prints):
    per circle RE and ISO 230-4 G, their mean and std, per interferometer axis the range,
    std and ISO 230-2 figures, per ISO 9283 pose AP and RP; with ``before`` the same
    before, the signed changes and a warning per judged class that got worse; with
    ``calibration`` (the folder ``dbbcal calibrate`` wrote) each figure's prediction, its
    uncertainty and the verdict (:mod:`dbbcal.workflow.verify_prediction`).

    ``after`` / ``before``: circle CSVs, interferometer CSVs, ISO 9283 pose CSVs or
    campaign TOMLs (one path or several), paired by name, else by order. ``campaign`` (a
    Campaign or its path) gives the nominal bar length of circle CSVs without a ``#
    nominal_length_mm`` line, as ``length_mm`` does (mm, at most 100,000); ``range_mm``
    the DBB measuring range (mm, at most 100).

    Raises
    ------
    InputTypeError
        An argument of the wrong type (a path that is not a str or os.PathLike).
    InputError
        No files, a file that is not a circle, interferometer or pose CSV or campaign,
        numbers out of their ranges, nothing to verify, a ``calibration`` folder that
        wrote no model.
    """
    after = _paths(after, "verify: after")
    before = None if before is None else _paths(before, "verify: before")
    if length_mm is not None:
        length_mm = number_argument(length_mm, "verify: length_mm", lo=0, lo_open=True,
                                    hi=MAX_LENGTH_MM, unit="mm")
    range_mm = number_argument(range_mm, "verify: range_mm", lo=0, lo_open=True, hi=100,
                               unit="mm")
    if campaign is not None and not isinstance(campaign, Campaign | str | os.PathLike):
        raise InputTypeError(f"verify: campaign: expected a Campaign or the path of a "
                             f"campaign TOML, got {type_name(campaign)}.")
    if campaign is not None and length_mm is None:
        if isinstance(campaign, str | os.PathLike):
            campaign = read_campaign(campaign, CalibrationConfig(range_mm=range_mm))
        length_mm = float(campaign.bar_length_mm)
    cal = None
    if calibration is not None:
        cal = read_calibration_folder(path_argument(calibration, "verify: calibration"))
    a_in = load_inputs(after, length_mm, range_mm)
    b_in = load_inputs(before, length_mm, range_mm) if before is not None else None
    check_comparable(a_in, b_in)
    results = evaluate_verification(a_in, b_in)
    if not results["circles"] and not results["interferometer"] and not results["poses"]:
        raise InputError("nothing to verify: no circle tests, interferometer runs or pose "
                         "files in the inputs")
    if cal is not None:
        add_predictions(results, cal, before or [], a_in, b_in, range_mm=range_mm)
    return Verification(results, a_in, b_in)
