"""``dbbcal compensate``: corrected joint commands for a robot program.

Only wiring: :func:`dbbcal.calibration.compensate.compensate_program` and the joint-program
CSV of :mod:`dbbcal.calibration.compensate`.
"""

from __future__ import annotations

from pathlib import Path

import click
import numpy as np

from dbbcal.errors import ComputationError, InputError
from dbbcal.fileio import json_text

CHUNK = 2000  # points per inverse-kinematics batch (one progress step each)


def _nominal_for(model_path: Path, nominal: str | None):
    """The nominal robot: --nominal, else ``nominal_robot.toml`` beside the model (as
    ``dbbcal calibrate`` writes it)."""
    from dbbcal.kinematics import load_robot

    if nominal is not None:
        return load_robot(nominal), nominal
    beside = model_path.parent / "nominal_robot.toml"
    if beside.exists():
        return load_robot(beside), str(beside)
    raise InputError(f"{model_path}: which nominal robot was calibrated? No "
                     f"nominal_robot.toml beside it; pass --nominal (a preset such as "
                     "epson-c4-a901, or the robot TOML the campaign named)")


def _details_csv(res, names) -> str:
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


def _mode(calibrated, model_path, position_only: bool, full_pose: bool) -> tuple[bool, str]:
    """Position-only or full pose, and why (from the flags, else the model's metadata)."""
    from dbbcal.calibration.compensate import measures_orientation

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
            click.echo(f"dbbcal: warning: {model_path} was identified from {kinds}, which "
                       "never measured the tool orientation; --full-pose corrects the "
                       "orientation by what the model extrapolates", err=True)
        return False, "--full-pose"
    if measured is False:
        return True, (f"the model was identified from {kinds}, which never measured the "
                      "tool orientation")
    if measured is None:
        click.echo(f"dbbcal: note: {model_path} does not record what it was identified from "
                   "(no [calibration] observation_kinds); correcting full poses as before. "
                   "A model identified from ball-bar data never measured the orientation: "
                   "pass --position-only for it", err=True)
        return False, "the model does not record its observation kinds"
    return False, f"the model was identified from {kinds}, which measured orientation"


def _domain_check(calibrated, model_path, nom, program, labels, strict: bool):
    """Check the program against the model's validity domain (if it records one): warn on
    stderr, or refuse with ``strict``. Returns the summary entry for the JSON."""
    from dbbcal.calibration.validity import ValidityDomain, check_rows

    doc = calibrated.metadata.get("validity_domain")
    if doc is None:
        if strict:
            click.echo(f"dbbcal: note: {model_path} records no validity domain; --strict has "
                       "nothing to check it against", err=True)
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
    click.echo(f"dbbcal: warning: {text} (--strict refuses such programs)", err=True)
    return entry


@click.command("compensate")
@click.option("--model", "model_path", required=True, type=click.Path(dir_okay=False),
              help="The calibrated robot TOML (calibrated_robot.toml of dbbcal calibrate).")
@click.option("--program", "program_path", required=True, type=click.Path(dir_okay=False),
              help="Joint program CSV: q1..qN in degrees, optional name and time_s columns.")
@click.option("--out", "out_path", required=True, type=click.Path(dir_okay=False),
              help="Corrected program CSV (same format and columns as --program).")
@click.option("--nominal", default=None,
              help="The nominal robot (preset or TOML); default nominal_robot.toml beside "
              "--model.")
@click.option("--position-only", is_flag=True,
              help="Correct the tool-point position only (minimum-norm joint correction). "
              "Default for models identified from data without orientation (ball bar).")
@click.option("--full-pose", is_flag=True,
              help="Correct position and orientation even if the model's data never "
              "measured orientation.")
@click.option("--strict", is_flag=True,
              help="Refuse (exit 1, nothing written) a program that leaves the model's "
              "validity domain, instead of warning.")
@click.option("--max-correction-deg", type=float, default=0.5, show_default=True,
              help="Refuse points whose correction of any joint exceeds this (deg; mm for "
              "a prismatic joint).")
@click.option("--details", "details_path", type=click.Path(dir_okay=False), default=None,
              help="Also write per-point corrections dq1..dqN (deg), remaining errors and "
              "reasons to this CSV.")
@click.option("--tol", "--tol-mm", "tol_mm", type=float, default=1e-9, show_default=True,
              help="Position tolerance of the Newton-Raphson correction, mm.")
@click.option("--force", is_flag=True, help="Replace existing --out / --details files.")
@click.option("--json", "as_json", is_flag=True, help="Print the summary as JSON.")
@click.option("--quiet", is_flag=True, help="No progress; print only errors (and --json).")
def compensate(model_path: str, program_path: str, out_path: str, nominal: str | None,
               position_only: bool, full_pose: bool, strict: bool, max_correction_deg: float,
               details_path: str | None, tol_mm: float, force: bool, as_json: bool,
               quiet: bool) -> None:
    """Correct the joint commands of a robot program with a calibrated model.

    For every point, Newton-Raphson finds the joints with which the CALIBRATED robot
    reaches what the NOMINAL model promised for the program's joints: the tool-point
    position only (minimum-norm correction) when the model was identified from ball-bar
    data, which never measured orientation, else the full pose. The corrected program
    keeps the columns of the input (name, time_s, q1..qN in degrees).

    \b
    Refused:
      joints beyond the robot's limits       bad input, exit 2
      unreachable, near a singularity, or a  named; nothing written, exit 1
        correction above --max-correction-deg
        or 10x what the model's change needs
      rows outside the model's validity      warning on stderr; with --strict
        domain (if the model records one)      exit 1, nothing written

    \b
    Examples:
      dbbcal compensate --model cal/calibrated_robot.toml --program path.csv --out path_cal.csv
      dbbcal compensate --model cal.toml --nominal epson-c4-a901 --program p.csv \\
          --out p2.csv --details corrections.csv --json --strict
    """
    from dbbcal.calibration.compensate import (
        CORRECTION_RATIO,
        SINGULAR_TOL,
        CompensationResult,
        check_joint_limits,
        compensate_program,
        read_program_csv,
        write_program_csv,
    )
    from dbbcal.cli.verify import progress_wrapper
    from dbbcal.fileio import atomic_write_text, check_writable
    from dbbcal.kinematics import load_robot

    if not (np.isfinite(tol_mm) and tol_mm > 0):
        raise InputError(f"--tol (--tol-mm) {tol_mm!r}: must be a positive number of mm")
    if not (np.isfinite(max_correction_deg) and max_correction_deg > 0):
        raise InputError(f"--max-correction-deg {max_correction_deg!r}: must be a positive "
                         "number of degrees")
    mp = Path(model_path)
    if not mp.exists():
        raise InputError(f"--model {mp}: no such file; give the calibrated_robot.toml that "
                         "dbbcal calibrate wrote")
    if Path(out_path).resolve() == Path(program_path).resolve():
        raise InputError(f"--out {out_path}: is the input program; write the corrected "
                         "program to another file")
    check_writable(out_path, force)
    if details_path is not None:
        if Path(details_path).resolve() in (Path(out_path).resolve(),
                                            Path(program_path).resolve()):
            raise InputError(f"--details {details_path}: is --out or --program; give the "
                             "details their own file")
        check_writable(details_path, force)
    calibrated = load_robot(mp)
    nom, nominal_src = _nominal_for(mp, nominal)
    if nom.param_names != calibrated.param_names:
        raise InputError(f"--model {mp} and the nominal robot {nominal_src} do not have the "
                         "same joints and conventions; give the nominal robot that was "
                         "calibrated (--nominal)")
    use_position, why_mode = _mode(calibrated, mp, position_only, full_pose)
    program = read_program_csv(program_path, n_joints=nom.n_joints)
    n = program.q_rad.shape[0]
    labels = program.labels()
    check_joint_limits(nom, program.q_rad, labels, source=str(program_path))
    domain = _domain_check(calibrated, mp, nom, program, labels, strict)
    names = program.names or [f"point {i + 1}" for i in range(n)]
    parts = []
    wrap = progress_wrapper(quiet or as_json)
    for start in wrap(list(range(0, n, CHUNK)), "correcting joint commands"):
        sl = slice(start, min(n, start + CHUNK))
        parts.append(compensate_program(nom, calibrated, program.q_rad[sl],
                                        position_only=use_position, names=labels[sl],
                                        tol_mm=tol_mm, check_limits=False,
                                        max_correction_deg=max_correction_deg))
    res = CompensationResult.concatenate(parts)
    if details_path is not None:
        atomic_write_text(details_path, _details_csv(res, names), force=force)
    fails = res.failures
    corr = np.degrees(np.abs(res.corrections))
    summary = {
        "program": str(program_path), "model": str(mp), "nominal": nominal_src,
        "points": int(n), "corrected": int(res.ok.sum()),
        "position_only": bool(use_position), "mode_reason": why_mode,
        "observation_kinds": list(calibrated.metadata.get("observation_kinds", ())) or None,
        "bounds": {"max_correction_deg": max_correction_deg, "singular_tol": SINGULAR_TOL,
                   "correction_ratio": CORRECTION_RATIO},
        "validity_domain": domain,
        "max_correction_deg": [float(v) for v in corr.max(axis=0)],
        "max_pos_err_mm": float(res.pos_err_mm[res.ok].max()) if res.ok.any() else None,
        "max_rot_err_rad": float(res.rot_err_rad[res.ok].max()) if res.ok.any() else None,
        "failures": [{"index": i, "name": names[i], "reason": why} for i, _, why in fails],
        "out": None if fails else str(out_path),
        "details": details_path,
    }
    if not fails:
        write_program_csv(out_path, program.with_joints(res.q), force=force)
    if as_json:
        click.echo(json_text(summary, indent=2))
    elif not quiet:
        click.echo(res.summary())
        click.echo(f"{'position only' if use_position else 'full pose'}: {why_mode}")
        if not fails:
            click.echo(f"largest correction per joint (deg): "
                       f"{', '.join(f'{v:.4g}' for v in summary['max_correction_deg'])}")
            click.echo(f"wrote {out_path}")
    if fails:
        shown = ", ".join(f"{nm} ({why})" for _, nm, why in fails[:10])
        more = "" if len(fails) <= 10 else f" and {len(fails) - 10} more"
        raise ComputationError(
            f"{program_path}: {len(fails)} of {n} point(s) cannot be corrected: {shown}{more}."
            f" Nothing was written to {out_path}; move those points into reach, away from "
            "the joint limits and singularities, or check the model (a correction above "
            "the bounds means a model or nominal robot that does not fit)"
            + (f" (details in {details_path})" if details_path else ""))
