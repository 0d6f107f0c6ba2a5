"""``dbbcal compensate``: corrected joint commands for a robot program.

Only wiring: :func:`dbbcal.calibration.compensate.compensate_program` and the joint-program
CSV of :mod:`dbbcal.calibration.compensate`.
"""

from __future__ import annotations

import json
from pathlib import Path

import click
import numpy as np

from dbbcal.errors import ComputationError, InputError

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
    cols = ["name"] + [f"dq{k}_deg" for k in range(1, n + 1)] + ["pos_err_mm", "rot_err_rad",
                                                                 "ok", "reason"]
    out = [",".join(cols)]
    dq = np.degrees(res.corrections)
    for i in range(res.q.shape[0]):
        row = [names[i]] + [repr(float(v)) for v in dq[i]]
        row += [repr(float(res.pos_err_mm[i])), repr(float(res.rot_err_rad[i])),
                "1" if res.ok[i] else "0", res.reasons[i].replace(",", ";")]
        out.append(",".join(row))
    return "\n".join(out) + "\n"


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
              help="Correct the tool-point position only (orientation left free).")
@click.option("--details", "details_path", type=click.Path(dir_okay=False), default=None,
              help="Also write per-point corrections dq1..dqN (deg), remaining errors and "
              "reasons to this CSV.")
@click.option("--tol", "--tol-mm", "tol_mm", type=float, default=1e-9, show_default=True,
              help="Position tolerance of the Newton-Raphson correction, mm.")
@click.option("--force", is_flag=True, help="Replace existing --out / --details files.")
@click.option("--json", "as_json", is_flag=True, help="Print the summary as JSON.")
@click.option("--quiet", is_flag=True, help="No progress; print only errors (and --json).")
def compensate(model_path: str, program_path: str, out_path: str, nominal: str | None,
               position_only: bool, details_path: str | None, tol_mm: float, force: bool,
               as_json: bool, quiet: bool) -> None:
    """Correct the joint commands of a robot program with a calibrated model.

    For every point, Newton-Raphson finds the joints with which the CALIBRATED robot
    reaches the pose the NOMINAL model promised for the program's joints. The corrected
    program keeps the columns of the input (name, time_s, q1..qN in degrees). If a point
    cannot be corrected (reach, joint limits, singular) the points are named, nothing is
    written and the exit code is 1.

    \b
    Examples:
      dbbcal compensate --model cal/calibrated_robot.toml --program path.csv --out path_cal.csv
      dbbcal compensate --model cal.toml --nominal epson-c4-a901 --program p.csv \\
          --out p2.csv --details corrections.csv --json
    """
    from dbbcal.calibration.compensate import (
        CompensationResult,
        compensate_program,
        read_program_csv,
        write_program_csv,
    )
    from dbbcal.cli.verify import progress_wrapper
    from dbbcal.fileio import atomic_write_text, check_writable
    from dbbcal.kinematics import load_robot

    if not (np.isfinite(tol_mm) and tol_mm > 0):
        raise InputError(f"--tol (--tol-mm) {tol_mm!r}: must be a positive number of mm")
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
    program = read_program_csv(program_path, n_joints=nom.n_joints)
    n = program.q_rad.shape[0]
    names = program.names or [f"point {i + 1}" for i in range(n)]
    parts = []
    wrap = progress_wrapper(quiet or as_json)
    for start in wrap(list(range(0, n, CHUNK)), "correcting joint commands"):
        sl = slice(start, min(n, start + CHUNK))
        parts.append(compensate_program(nom, calibrated, program.q_rad[sl],
                                        position_only=position_only, names=names[sl],
                                        tol_mm=tol_mm))
    res = CompensationResult(
        q=np.concatenate([p.q for p in parts]),
        q_nominal=np.concatenate([p.q_nominal for p in parts]),
        pos_err_mm=np.concatenate([p.pos_err_mm for p in parts]),
        rot_err_rad=np.concatenate([p.rot_err_rad for p in parts]),
        ok=np.concatenate([p.ok for p in parts]),
        reasons=[r for p in parts for r in p.reasons], names=names)
    if details_path is not None:
        atomic_write_text(details_path, _details_csv(res, names), force=force)
    fails = res.failures
    corr = np.degrees(np.abs(res.corrections))
    summary = {
        "program": str(program_path), "model": str(mp), "nominal": nominal_src,
        "points": int(n), "corrected": int(res.ok.sum()),
        "position_only": bool(position_only),
        "max_correction_deg": [float(v) for v in corr.max(axis=0)],
        "max_pos_err_mm": float(res.pos_err_mm[res.ok].max()) if res.ok.any() else None,
        "max_rot_err_rad": float(res.rot_err_rad[res.ok].max()) if res.ok.any() else None,
        "failures": [{"index": i, "name": nm, "reason": why} for i, nm, why in fails],
        "out": None if fails else str(out_path),
        "details": details_path,
    }
    if not fails:
        write_program_csv(out_path, program.with_joints(res.q), force=force)
    if as_json:
        click.echo(json.dumps(summary, indent=2))
    elif not quiet:
        click.echo(res.summary())
        if not fails:
            click.echo(f"largest correction per joint (deg): "
                       f"{', '.join(f'{v:.4g}' for v in summary['max_correction_deg'])}")
            click.echo(f"wrote {out_path}")
    if fails:
        shown = ", ".join(f"{nm} ({why})" for _, nm, why in fails[:10])
        more = "" if len(fails) <= 10 else f" and {len(fails) - 10} more"
        raise ComputationError(
            f"{program_path}: {len(fails)} of {n} point(s) cannot be corrected: {shown}{more}."
            f" Nothing was written to {out_path}; move those points into reach or away from "
            "the joint limits" + (f" (details in {details_path})" if details_path else ""))
