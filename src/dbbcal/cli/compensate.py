"""``dbbcal compensate``: corrected joint commands for a robot program.

Only wiring: :func:`dbbcal.workflow.compensation_run.compensate_file` corrects a joint
CSV (the nominal robot, the mode, the validity domain, the chunks) and
:func:`dbbcal.workflow.program_compensation.compensate_program_file` a controller program
(SPEL+, RAPID, KRL, URScript, by file type); this writes the corrected program, the
details CSV and prints the summary.
"""

from __future__ import annotations

from pathlib import Path

import click

from dbbcal.cli.common import (
    PAYLOAD_WHY,
    force_option,
    guard_paths,
    json_option,
    plausible,
    progress_reporter,
    quiet_option,
    warn,
)
from dbbcal.compensation.joint_correction import write_program_csv
from dbbcal.errors import ComputationError, InputError
from dbbcal.fileio import (
    MAX_PAYLOAD_KG,
    atomic_write_bytes,
    atomic_write_text,
    check_writable,
    json_text,
)
from dbbcal.workflow.compensation_run import compensate_file, details_csv
from dbbcal.workflow.program_compensation import (
    compensate_program_file,
    is_program,
    output_paths,
    program_details_csv,
)


def _write_and_report(done, program_path: str, out_path: str, details_path: str | None,
                      force: bool, as_json: bool, quiet: bool) -> None:
    """Write the corrected program (only when every point was corrected) and the details,
    print the summary; ComputationError (exit 1) naming the points that cannot be
    corrected."""

    res, names, n = done.result, done.names, done.result.ok.size
    if details_path is not None:
        atomic_write_text(details_path, details_csv(res, names), force=force)
    fails = done.failures
    summary = {**done.summary, "out": None if fails else str(out_path),
               "details": details_path}
    if not fails:
        write_program_csv(out_path, done.program, force=force)
    if as_json:
        click.echo(json_text(summary, indent=2))
    elif not quiet:
        click.echo(res.summary())
        click.echo(f"{'position only' if done.position_only else 'full pose'}: "
                   f"{done.mode_reason}")
        if not fails:
            click.echo(f"largest correction per joint (deg): "
                       f"{', '.join(f'{v:.4g}' for v in summary['max_correction_deg'])}")
            click.echo(f"wrote {out_path}")
    if fails:
        shown = _first_failures(fails)
        raise ComputationError(
            f"{program_path}: {len(fails)} of {n} point(s) cannot be corrected: {shown}."
            f" Nothing was written to {out_path}; move those points into reach, away from "
            "the joint limits and singularities, or check the model (a correction above "
            "the bounds means a model or nominal robot that does not fit)"
            + (f" (details in {details_path})" if details_path else ""))


@click.command("compensate")
@click.option("--model", "model_path", required=True, type=click.Path(dir_okay=False),
              help="The calibrated robot TOML (calibrated_robot.toml of dbbcal calibrate).")
@click.option("--program", "program_path", required=True, type=click.Path(dir_okay=False),
              help="Joint program CSV (q1..qN in degrees, optional name and time_s), or a "
              "controller program: SPEL+ .prg (with the .pts it loads), RAPID .mod/.modx/"
              ".sys, KRL .src (with its .dat), URScript .script/.urscript.")
@click.option("--out", "out_path", required=True, type=click.Path(),
              help="Corrected program (same format as --program). A KRL pair or a SPEL+ "
              "program with point files is written into the folder --out (or --out's "
              "folder when it names the program's file) under the names the program "
              "requires.")
@click.option("--frames", "frames_path", type=click.Path(dir_okay=False), default=None,
              help="A file of the program's language defining the tools and frames it uses "
              "but does not define: KRL $config.dat (TOOL_DATA, BASE_DATA), a RAPID module "
              "(tooldata, wobjdata), SPEL+ TLSet/Local statements.")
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
@click.option("--point", "point", default=None,
              help="Correct the program for this named tool point of the model's "
              "[tool_points] (e.g. a reflector a pose campaign fitted) instead of its tool "
              "point.")
@click.option("--tol", "--tol-mm", "tol_mm", type=float, default=1e-9, show_default=True,
              help="Position tolerance of the Newton-Raphson correction, mm.")
@click.option("--payload", "payload_kg", type=float, default=None,
              help="The payload the robot carries on this program, kg: a model with a "
              "compliance family (calibrated at known payloads) corrects its deflection. "
              "Default: the payload the model was calibrated with (its tool point's "
              "lumped mass).")
@force_option("Replace existing --out / --details files.")
@json_option("Print the summary as JSON.")
@quiet_option()
@guard_paths(inputs=("model_path", "program_path", "nominal", "frames_path"),
             outputs=("out_path", "details_path"))
def compensate(model_path: str, program_path: str, out_path: str, frames_path: str | None,
               nominal: str | None, position_only: bool, full_pose: bool, strict: bool,
               max_correction_deg: float, details_path: str | None, point: str | None,
               tol_mm: float, payload_kg: float | None, force: bool, as_json: bool,
               quiet: bool) -> None:
    """Correct the joint commands of a robot program with a calibrated model.

    For every point, Newton-Raphson finds the joints with which the CALIBRATED robot
    reaches what the NOMINAL model promised for the program's joints: the tool-point
    position only (minimum-norm correction) when the model was identified from ball-bar
    data, which never measured orientation, else the full pose. The corrected program
    keeps the columns of the input (name, time_s, q1..qN in degrees).

    A model with parameter families ([families] in its file: gravity compliance,
    transmission error, lost motion) is inverted with them: the direction each joint
    approaches a point from is that of the program's own motion (a CSV's row order, a
    controller program's targets in the order they are first used), the payload
    --payload.

    A controller program (by file type: SPEL+, RAPID, KRL, URScript) has its targets
    corrected where they are written and every other byte kept: joint targets get the
    corrected joints; Cartesian targets (read in their work object / base with the
    program's tool) are shifted so that the controller's nominal model reaches the
    corrected joints. Configuration data must still match. What the filter cannot
    interpret (Offs, RelTool, variable frames, unknown instructions with a target) is
    refused with its file and line, exit 2. docs/formats.md has the conventions.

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
      dbbcal compensate --model cal/calibrated_robot.toml --program drill.csv \\
          --point SMR1 --out drill_cal.csv
      dbbcal compensate --model cal/calibrated_robot.toml --program weld.mod --out weld_cal.mod
      dbbcal compensate --model cal/calibrated_robot.toml --program weld_seam.src \\
          --frames '$config.dat' --out corrected/
    """

    plausible("--tol (--tol-mm)", tol_mm, 0, 1, "mm", why="a tolerance above 1 mm corrects nothing")
    plausible("--max-correction-deg", max_correction_deg, 0, 180, "deg")
    plausible("--payload", payload_kg, 0, MAX_PAYLOAD_KG, "kg", lo_open=False,
              why=PAYLOAD_WHY)
    mp = Path(model_path)
    if not mp.exists():
        raise InputError(f"--model {mp}: no such file; give the calibrated_robot.toml that "
                         "dbbcal calibrate wrote")
    if is_program(program_path):
        if point is not None:
            raise InputError(f"--point {point}: goes with a joint CSV program; a controller "
                             "program's targets are for the tool it names (give its "
                             "targets as joints in a CSV to correct them for a named point)")
        _compensate_program(mp, program_path, out_path, frames_path, nominal, position_only,
                            full_pose, strict, max_correction_deg, details_path, tol_mm,
                            payload_kg, force, as_json, quiet)
        return
    if frames_path is not None:
        raise InputError("--frames goes with a controller program; a joint CSV has no "
                         "tools or frames")
    check_writable(out_path, force)
    if details_path is not None:
        check_writable(details_path, force)
    with progress_reporter(quiet or as_json) as progress:
        done = compensate_file(mp, program_path, nominal=nominal,
                               position_only=position_only, full_pose=full_pose,
                               strict=strict, max_correction_deg=max_correction_deg,
                               tol_mm=tol_mm, payload_kg=payload_kg, notify=warn,
                               progress=progress, point=point)
    _write_and_report(done, program_path, out_path, details_path, force, as_json, quiet)


def _compensate_program(mp: Path, program_path: str, out_path: str, frames_path, nominal,
                        position_only, full_pose, strict, max_correction_deg, details_path,
                        tol_mm, payload_kg, force, as_json, quiet) -> None:
    """``compensate`` of a controller program: check the outputs, correct, write all
    files (or none), print the summary."""
    given = [Path(program_path)] + ([Path(frames_path)] if frames_path else [])

    def check_outputs(names: list[str], read: list[Path]) -> None:
        """Refuse the outputs before the correction is computed."""
        paths = output_paths(out_path, names, given + read)
        for p in paths.values():
            check_writable(p, force)
        if details_path is not None:
            if Path(details_path).resolve() in {p.resolve()
                                                for p in [*paths.values(), *given, *read]}:
                raise InputError(f"--details {details_path}: is an output or input file; "
                                 "give the details their own file")
            check_writable(details_path, force)

    done = compensate_program_file(mp, program_path, nominal=nominal, frames=frames_path,
                                   position_only=position_only, full_pose=full_pose,
                                   strict=strict, max_correction_deg=max_correction_deg,
                                   tol_mm=tol_mm, payload_kg=payload_kg, notify=warn,
                                   check_outputs=check_outputs)
    paths = output_paths(out_path, list(done.files), given + done.inputs)  # checked above
    if details_path is not None:
        atomic_write_text(details_path, program_details_csv(done.rows), force=force)
    fails = done.failures
    if not fails:
        for name, data in done.files.items():
            paths[name].parent.mkdir(parents=True, exist_ok=True)
            atomic_write_bytes(paths[name], data, force=force)
    written = [str(paths[n]) for n in done.files] if not fails else None
    summary = {**done.summary, "out": written, "details": details_path}
    if as_json:
        click.echo(json_text(summary, indent=2))
    elif not quiet:
        s = done.summary
        click.echo(f"{s['language']}: {s['corrected']} of {s['targets']} target(s) corrected "
                   f"({s['joint_targets']} joint, {s['cartesian_targets']} Cartesian); "
                   f"{'position only' if s['position_only'] else 'full pose'}: "
                   f"{s['mode_reason']}")
        if not fails:
            click.echo("largest correction per joint (deg): "
                       + ", ".join(f"{v:.4g}" for v in s["max_correction_deg"])
                       + f"; largest target shift {s['max_shift_mm']:.4g} mm")
            click.echo(f"read back: joints within {s['reread']['max_joint_diff_deg']:.2g} "
                       f"deg, Cartesian targets within "
                       f"{s['reread']['max_cartesian_pos_err_mm']:.2g} mm")
            click.echo(f"wrote {', '.join(written)}")
    if fails:
        shown = _first_failures(fails)
        raise ComputationError(
            f"{program_path}: {len(fails)} of {done.summary['targets']} target(s) cannot be "
            f"corrected: {shown}. Nothing was written to {out_path}; move those "
            "targets into reach, away from the joint limits and singularities, or check "
            "the model" + (f" (details in {details_path})" if details_path else ""))


def _first_failures(fails: list[tuple[int, str, str]], limit: int = 10) -> str:
    """The first ``limit`` points that could not be corrected, ``name (why)``, and how many
    more there are."""
    shown = ", ".join(f"{nm} ({why})" for _, nm, why in fails[:limit])
    return shown + ("" if len(fails) <= limit else f" and {len(fails) - limit} more")
