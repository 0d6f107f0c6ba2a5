"""Compensating a program file with a calibrated robot file (what ``dbbcal compensate``
does): the nominal robot, the correction mode (position only or full pose, from the
model's metadata), the check against the model's validity domain, the correction in
chunks (a progress step each) and the summary that ``--json`` prints.

:func:`dbbcal.compensate` does the same for objects in memory; this module adds what a
robot file records (observation kinds, validity domain) and the safety checks of the
command line (docs/method.md, section 5).

Messages: ``notify(text, level)`` receives the warnings (``level`` "warning") and notes
("note") on the way, in order; ``progress`` is the :data:`dbbcal.progress.Progress`
of the chunks.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dbbcal.compensation.calibrated_robot import read_calibrated
from dbbcal.compensation.family_correction import compensate_program_with_families
from dbbcal.compensation.joint_correction import (
    CORRECTION_RATIO,
    SINGULAR_TOL,
    CompensationResult,
    check_joint_limits,
    compensate_program,
    measures_orientation,
    read_program_csv,
)
from dbbcal.compensation.program_csv import JointProgram
from dbbcal.compensation.validity import ValidityDomain, check_rows
from dbbcal.errors import ComputationError, InputError
from dbbcal.kinematics import load_robot
from dbbcal.progress import Progress, track

__all__ = ["CHUNK", "FileCompensation", "compensate_file", "correction_mode",
           "details_csv", "domain_check", "nominal_for"]

CHUNK = 2000
"""Points per inverse-kinematics batch (one progress step each)."""

Notify = Callable[[str, str], None]


def _silent(text: str, level: str = "warning") -> None:
    pass


def nominal_for(model_path: Path, nominal: str | None):
    """The nominal robot and where it came from: ``nominal`` (a preset or TOML), else
    ``nominal_robot.toml`` beside the model (as ``dbbcal calibrate`` writes it)."""
    if nominal is not None:
        return load_robot(nominal), nominal
    beside = model_path.parent / "nominal_robot.toml"
    if beside.exists():
        return load_robot(beside), str(beside)
    raise InputError(f"{model_path}: which nominal robot was calibrated? No "
                     f"nominal_robot.toml beside it; pass --nominal (a preset such as "
                     "epson-c4-a901, or the robot TOML the campaign named)")


def details_csv(res, names) -> str:
    """The per-point CSV of ``--details``: corrections dq1..dqN (deg), remaining errors,
    the smallest singular value, the correction the model's change needs, ok, reason."""
    n = res.q.shape[1]
    cols = (["name"] + [f"dq{k}_deg" for k in range(1, n + 1)]
            + ["pos_err_mm", "rot_err_rad", "sigma_min", "needed_deg", "ok", "reason"])
    out = [",".join(cols)]
    dq = np.degrees(res.corrections)
    for i in range(res.q.shape[0]):
        row = [names[i]] + [repr(float(v)) for v in dq[i]]
        row += [repr(float(res.pos_err_mm[i])), repr(float(res.rot_err_rad[i])),
                repr(float(res.sigma_min[i])), repr(float(np.degrees(res.needed_rad[i]))),
                "1" if res.ok[i] else "0", res.reasons[i].replace(",", ";")]
        out.append(",".join(row))
    return "\n".join(out) + "\n"


def correction_mode(calibrated, model_path, position_only: bool, full_pose: bool,
                    notify: Notify = _silent) -> tuple[bool, str]:
    """Position-only or full pose, and why (from the flags, else the model's metadata)."""
    if position_only and full_pose:
        raise InputError("--position-only and --full-pose exclude each other; give one")
    try:
        measured = measures_orientation(calibrated)
    except InputError as exc:
        raise InputError(f"--model {model_path}: {exc}") from None
    kinds = list(calibrated.metadata.get("observation_kinds", ()))
    if position_only:
        return True, "--position-only"
    if full_pose:
        if measured is False:
            notify(f"{model_path} was identified from {kinds}, which never measured the tool "
                   "orientation; --full-pose corrects the orientation by what the model "
                   "extrapolates", "warning")
        return False, "--full-pose"
    if measured is False:
        return True, (f"the model was identified from {kinds}, which never measured the "
                      "tool orientation")
    if measured is None:
        notify(f"{model_path} does not record what it was identified from (no "
               "[calibration] observation_kinds); correcting full poses as before. A model "
               "identified from ball-bar data never measured the orientation: pass "
               "--position-only for it", "note")
        return False, "the model does not record its observation kinds"
    return False, f"the model was identified from {kinds}, which measured orientation"


def domain_check(calibrated, model_path, nom, program, labels, strict: bool,
                 notify: Notify = _silent) -> dict:
    """Check the program against the model's validity domain (if it records one): a
    warning, or with ``strict`` a :class:`~dbbcal.errors.ComputationError`. Returns the
    summary entry of the JSON."""
    doc = calibrated.metadata.get("validity_domain")
    if doc is None:
        if strict:
            notify(f"{model_path} records no validity domain; --strict has nothing to check "
                   "it against", "note")
        return {"checked": False}
    try:
        domain = ValidityDomain.from_dict(doc, "calibration.validity_domain")
    except ValueError as exc:
        raise InputError(f"--model {model_path}: [calibration]: {exc}") from None
    check = check_rows(domain, nom, program.q_rad, limit=50)
    msgs = check.messages(labels)
    entry = {"checked": True, "domain": domain.describe(),
             "rows_outside": len(check.outside), "program": check.plane or None,
             "outside": msgs}
    if check.inside:
        return entry
    more = len(check.outside) + bool(check.plane) - 5
    shown = "; ".join(msgs[:5]) + (f"; and {more} more" if more > 0 else "")
    text = (f"{program.source}: {len(check.outside)} of {len(labels)} row(s)"
            f"{' and the program as a whole' if check.plane else ''} leave the validity "
            f"domain of {model_path} ({domain.describe()}): {shown}. The model was not "
            "tested there and may make those points worse")
    if strict:
        raise ComputationError(text + "; --strict: nothing was written")
    notify(f"{text} (--strict refuses such programs)", "warning")
    return entry


@dataclass(frozen=True)
class FileCompensation:
    """What :func:`compensate_file` found: the corrected ``program`` (a
    :class:`~dbbcal.compensation.joint_correction.JointProgram`, rad), the per-point ``result``
    (:class:`~dbbcal.compensation.joint_correction.CompensationResult`), the point ``names``,
    the correction mode and why, and ``summary`` (the ``--json`` document, without
    ``out`` and ``details``)."""

    program: JointProgram
    result: CompensationResult
    names: list[str]
    position_only: bool
    mode_reason: str
    summary: dict

    @property
    def failures(self) -> list[tuple[int, str, str]]:
        return self.result.failures


def _summary(program_path, mp: Path, nominal_src: str, point: str | None, n: int,
             res: CompensationResult, names: list[str], use_position: bool, why_mode: str,
             calibrated, max_correction_deg: float, domain: dict) -> dict:
    """The ``--json`` document of :func:`compensate_file` (without the families' keys)."""

    corr = np.degrees(np.abs(res.corrections))
    summary = {
        "program": str(program_path), "model": str(mp), "nominal": nominal_src,
        "point": point,
        "points": int(n), "corrected": int(res.ok.sum()),
        "position_only": bool(use_position), "mode_reason": why_mode,
        "observation_kinds": list(calibrated.metadata.get("observation_kinds", ())) or None,
        "bounds": {"max_correction_deg": max_correction_deg, "singular_tol": SINGULAR_TOL,
                   "correction_ratio": CORRECTION_RATIO},
        "validity_domain": domain,
        "max_correction_deg": [float(v) for v in corr.max(axis=0)],
        "max_pos_err_mm": float(res.pos_err_mm[res.ok].max()) if res.ok.any() else None,
        "max_rot_err_rad": float(res.rot_err_rad[res.ok].max()) if res.ok.any() else None,
        "failures": [{"index": i, "name": names[i], "reason": why}
                     for i, _, why in res.failures],
    }
    return summary


def _models_at_point(mp: Path, nominal: str | None, point: str | None):
    """``(calibrated robot with its families, nominal RobotModel, where the nominal came
    from)`` of :func:`compensate_file`, both at the named tool ``point`` when one is given
    (InputError for an unknown point or a nominal robot that does not match)."""

    with_families = read_calibrated(mp)
    calibrated = with_families.robot
    nom, nominal_src = nominal_for(mp, nominal)
    if nom.param_names != calibrated.param_names:
        raise InputError(f"--model {mp} and the nominal robot {nominal_src} do not have the "
                         "same joints and conventions; give the nominal robot that was "
                         "calibrated (--nominal)")
    if point is not None:
        try:
            with_families = with_families.at_point(point)
        except InputError as exc:
            raise InputError(f"--point {point}: {exc}") from None
        if point not in nom.tool_points:
            nom = nom.with_tool_points({**nom.tool_points,
                                        point: calibrated.tool_points[point]})
        nom = nom.at_point(point)
    return with_families, nom, nominal_src


def compensate_file(model_path: str | os.PathLike, program_path: str | os.PathLike, *,
                    nominal: str | None = None, position_only: bool = False,
                    full_pose: bool = False, strict: bool = False,
                    max_correction_deg: float = 0.5, tol_mm: float = 1e-9,
                    payload_kg: float | None = None, notify: Notify = _silent,
                    progress: Progress | None = None,
                    point: str | None = None) -> FileCompensation:
    """Correct the joint commands of the program CSV at ``program_path`` with the
    calibrated robot TOML at ``model_path`` (degrees in the files; docs/formats.md).

    A model file with ``[families]`` (:func:`~dbbcal.compensation.calibrated_robot.
    read_calibrated`) is inverted with its families: the approach of every joint is that
    of the program's own motion (its row order), the payload ``payload_kg`` (default: none
    added to the tool point's lumped mass the model was calibrated with).

    ``point``: correct the program for that named tool point of the model's
    ``[tool_points]`` instead of the tool point (the nominal robot's own entry of that name
    when it has one, else the calibrated point: the point is where the calibration found
    it, the nominal kinematics is what the program was written for).

    Raises :class:`~dbbcal.errors.InputError` for bad files (joints beyond the limits,
    a nominal robot that does not match) and :class:`~dbbcal.errors.ComputationError`
    for a program outside the validity domain with ``strict``. Points that cannot be
    corrected are not raised: they are in ``failures``.
    """
    mp = Path(model_path)
    with_families, nom, nominal_src = _models_at_point(mp, nominal, point)
    calibrated = with_families.robot
    use_position, why_mode = correction_mode(calibrated, mp, position_only, full_pose, notify)
    program = read_program_csv(program_path, n_joints=nom.n_joints)
    n = program.q_rad.shape[0]
    labels = program.labels()
    check_joint_limits(nom, program.q_rad, labels, source=str(program_path))
    domain = domain_check(calibrated, mp, nom, program, labels, strict, notify)
    names = program.names or [f"point {i + 1}" for i in range(n)]
    starts = list(range(0, n, CHUNK))
    parts = []
    fams = with_families.families
    context = with_families.context(program.q_rad, payload_kg) if fams else None
    if payload_kg is not None and not any(f.name == "compliance" for f in fams):
        notify(f"--payload {payload_kg:g} kg: {mp} has no compliance family; the payload "
               "changes nothing", "note")
    for start in track(starts, "correcting joint commands", progress):
        sl = slice(start, min(n, start + CHUNK))
        if fams:
            parts.append(compensate_program_with_families(
                nom, with_families, program.q_rad[sl], position_only=use_position,
                names=labels[sl], tol_mm=tol_mm, check_limits=False,
                max_correction_deg=max_correction_deg, context=context.take(sl)))
            continue
        parts.append(compensate_program(nom, calibrated, program.q_rad[sl],
                                        position_only=use_position, names=labels[sl],
                                        tol_mm=tol_mm, check_limits=False,
                                        max_correction_deg=max_correction_deg))
    res = CompensationResult.concatenate(parts)
    summary = _summary(program_path, mp, nominal_src, point, n, res, names, use_position,
                       why_mode, calibrated, max_correction_deg, domain)
    if fams:
        summary["families"] = with_families.family_names
        summary["payload_kg"] = payload_kg
    return FileCompensation(program.with_joints(res.q), res, names, use_position, why_mode,
                            summary)
