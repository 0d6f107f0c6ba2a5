"""``dbbcal calibrate``: campaign in, calibrated robot + report out.

Only wiring: reading and validation (:mod:`dbbcal.calibration.campaign`), identification
(:func:`dbbcal.calibration.identify.calibrate_campaign`), the report
(:mod:`dbbcal.report.calibration_report`).
"""

from __future__ import annotations

import datetime as _dt
import json
import math
import sys
from dataclasses import replace

import click

from dbbcal.cli.verify import progress_wrapper
from dbbcal.errors import ComputationError, InputError
from dbbcal.run_folder import open_run_folder

_LOSSES = ("linear", "soft_l1", "huber", "cauchy", "arctan")


def _resolve_with_progress(campaign, quiet: bool):
    """The campaign with every circle's and line's nominal-IK joints, one set-up at a time
    so that a progress bar can follow (the library's ``Campaign.resolved`` per set-up)."""
    todo = [c for c in campaign.circles if c.joints_rad is None]
    todo_lines = [ln for ln in campaign.lines if ln.joints_rad is None]
    if not todo and not todo_lines:
        return campaign
    wrap = progress_wrapper(quiet)
    circles = {c.name: c for c in campaign.circles}
    for c in wrap(todo, "inverse kinematics of the circles"):
        one = replace(campaign, circles=[c], lines=[])
        circles[c.name] = one.resolved().circles[0]
    lines = {ln.name: ln for ln in campaign.lines}
    for ln in todo_lines:
        one = replace(campaign, circles=[], lines=[ln])
        lines[ln.name] = one.resolved().lines[0]
    return replace(campaign, circles=[circles[c.name] for c in campaign.circles],
                   lines=[lines[ln.name] for ln in campaign.lines])


def _without_logged_joints(campaign):
    """The campaign with the CSVs' joint columns dropped (joints by nominal IK)."""
    circles = [replace(c, data=replace(c.data, joints_deg=None), joints_rad=None,
                       joints_source="") for c in campaign.circles]
    return replace(campaign, circles=circles)


def _identifiability_only(campaign, include_base_tool: bool, bar_offset: bool):
    """The identifiability analysis at the nominal model (what a failed fit still knows)."""
    from dbbcal.calibration.identifiability import identifiability
    from dbbcal.calibration.observations import ObservationModel, blocks_from_campaign

    robot = campaign.robot
    cols = range(robot.params.size) if include_base_tool else range(robot.n_kinematic)
    obs = ObservationModel(robot, blocks_from_campaign(campaign), columns=list(cols),
                           bar_offset=bar_offset)
    return identifiability(obs)


@click.command("calibrate")
@click.argument("campaign_file", metavar="CAMPAIGN.toml", type=click.Path(dir_okay=False))
@click.option("--out", "out_dir", type=click.Path(file_okay=False), default=None,
              help="Output folder (default: a new dbbcal-calibration-YYYYmmdd-HHMMSS).")
@click.option("--method", type=click.Choice(["lm", "paper"]), default="lm", show_default=True,
              help="lm: Levenberg-Marquardt over the identifiable parameters; paper: the "
              "paper's iterative least squares.")
@click.option("--base-tool", "include_base_tool", is_flag=True,
              help="Also consider the base and tool parameters (default: joint parameters).")
@click.option("--bar-offset", is_flag=True,
              help="Fit one bar-length offset shared by all DBB set-ups (then a common "
              "scale of all lengths is not observable).")
@click.option("--loss", type=click.Choice(_LOSSES), default="linear", show_default=True,
              help="lm: robust loss of the residuals (soft_l1, huber, ... down-weight "
              "outliers).")
@click.option("--eps", type=float, default=0.01, show_default=True,
              help="paper: step bound max|eta| (rad; lengths relative to the arm's reach).")
@click.option("--iterations", type=int, default=10, show_default=True,
              help="paper: number of iterations.")
@click.option("--joints", "joints", type=click.Choice(["log", "ik"]), default="log",
              show_default=True,
              help="log: the CSVs' q1..qN when present, else the nominal inverse kinematics "
              "of the commanded points; ik: always the nominal inverse kinematics.")
@click.option("--noise", "noise_mm", type=float, default=None, metavar="MM",
              help="Reading noise (1 sigma, mm) for the identifiability noise rule; needs "
              "--max-std.")
@click.option("--max-std", "max_std_mm", type=float, default=None, metavar="MM",
              help="Largest acceptable standard error of a fitted combination (mm at the "
              "arm's reach); worse ones are held at nominal.")
@click.option("--strict", is_flag=True,
              help="Exit 1 when the result is implausible (parameter changes beyond 5 mm or "
              "1 deg, centre balls beyond 5 mm), not only warn.")
@click.option("--range", "range_mm", type=float, default=1.0, show_default=True,
              help="DBB measuring range, +-mm; readings beyond it are rejected as bad input.")
@click.option("--seed", type=int, default=0, show_default=True,
              help="Random seed, recorded in results.json (the calibration itself draws no "
              "random numbers: a run is repeatable with or without it).")
@click.option("--allow-outside-data", is_flag=True,
              help="Accept data files outside the campaign's folder (absolute or ../ paths).")
@click.option("--force", is_flag=True, help="Write into an existing non-empty --out folder.")
@click.option("--json", "as_json", is_flag=True, help="Print results.json to stdout.")
@click.option("--quiet", is_flag=True, help="No progress; print only errors (and --json).")
def calibrate(campaign_file: str, out_dir: str | None, method: str, include_base_tool: bool,
              bar_offset: bool, loss: str, eps: float, iterations: int, joints: str,
              noise_mm: float | None, max_std_mm: float | None, strict: bool,
              range_mm: float, seed: int, force: bool, as_json: bool, quiet: bool,
              allow_outside_data: bool = False) -> None:
    """Calibrate the robot of a campaign from its circle tests.

    Reads CAMPAIGN.toml and its CSVs (every problem is reported with the file, the row or
    key and the fix: exit 2), analyses identifiability, identifies the identifiable
    parameters together with every set-up's centre ball, and writes to --out:
    report.html, results.json, calibrated_robot.toml and figures/.

    Exit 1 when the calibration fails (nothing identifiable, no convergence): the
    folder then still holds what was learned (identifiability, iterations, report).

    \b
    Examples:
      dbbcal calibrate examples/epson-30-planes/campaign.toml --out cal
      dbbcal calibrate campaign.toml --out cal --method paper --iterations 5
      dbbcal calibrate campaign.toml --out cal --force --quiet --json > results.json
    """
    from dbbcal.calibration.campaign import read_campaign
    from dbbcal.calibration.identify import calibrate_campaign
    from dbbcal.report.calibration_report import (
        plausibility_warnings,
        write_calibration_report,
        write_failure_report,
    )

    if not (math.isfinite(range_mm) and range_mm > 0):
        raise InputError(f"--range {range_mm!r}: must be a positive number of mm")
    if not (math.isfinite(eps) and eps > 0):
        raise InputError(f"--eps {eps!r}: must be a positive number")
    if iterations < 1:
        raise InputError(f"--iterations {iterations}: must be at least 1")
    for opt, v in (("--noise", noise_mm), ("--max-std", max_std_mm)):
        if v is not None and not (math.isfinite(v) and v > 0):
            raise InputError(f"{opt} {v!r}: must be a positive number of mm")
    if (noise_mm is None) != (max_std_mm is None):
        raise InputError("--noise and --max-std go together: the noise rule holds the "
                         "combinations whose standard error at that noise exceeds --max-std")
    if out_dir is None:
        out_dir = "dbbcal-calibration-" + _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    run = open_run_folder(out_dir, force, "calibrate")  # checked and locked before the work
    quiet_progress = quiet or as_json

    def say(text: str) -> None:
        if not quiet_progress:
            click.echo(text, err=True)

    say(f"reading {campaign_file}")
    campaign = read_campaign(campaign_file, resolve=False, range_mm=range_mm,
                             allow_outside_data=allow_outside_data)
    if joints == "ik":
        campaign = _without_logged_joints(campaign)
    campaign = _resolve_with_progress(campaign, quiet_progress)
    say(f"{len(campaign.circles)} circle(s), {len(campaign.lines)} line(s), "
        f"{campaign.n_readings} readings; identifying ({method})")
    options = {"method": method, "include_base_tool": include_base_tool,
               "bar_offset": bar_offset, "loss": loss, "eps": eps, "iterations": iterations,
               "joints": joints, "noise_mm": noise_mm, "max_std_mm": max_std_mm,
               "strict": strict, "range_mm": range_mm, "seed": seed}
    extra = {"campaign": str(campaign_file), "robot": campaign.robot.name,
             "options": options}
    kwargs = {"include_base_tool": include_base_tool, "bar_offset": bar_offset,
              "progress": say if not quiet_progress else None}
    if noise_mm is not None:
        kwargs.update(noise_mm=noise_mm, max_std_mm=max_std_mm)
    if method == "lm":
        kwargs["loss"] = loss
    else:
        kwargs.update(eps=eps, n_iter=iterations)
    try:
        result = calibrate_campaign(campaign, method, **kwargs)
    except ComputationError as exc:
        ident = None
        try:
            ident = _identifiability_only(campaign, include_base_tool, bar_offset)
        except ComputationError:
            pass
        written = write_failure_report(run.path, campaign, str(exc), identifiability=ident,
                                       force=True, extra=extra)
        run.commit()
        if as_json:
            click.echo(run.final(written["results.json"]).read_text(encoding="utf-8"), nl=False)
        raise ComputationError(f"{campaign_file}: calibration failed: {exc} "
                               f"(the analysis and the report are in {out_dir})") from None
    warnings = plausibility_warnings(result, campaign)
    say("writing the report")
    written = write_calibration_report(run.path, result, campaign, force=True, extra=extra,
                                       progress=progress_wrapper(quiet_progress),
                                       warnings=warnings)
    from dbbcal.calibration.provenance import write_calibrated_robot

    write_calibrated_robot(run.path, result, campaign, campaign_file, options=options)
    run.commit()
    written = {k: run.final(v) for k, v in written.items()}
    for w in warnings:
        click.echo(f"dbbcal: warning: {w}", err=True)
    if as_json:
        click.echo(written["results.json"].read_text(encoding="utf-8"), nl=False)
    elif not quiet:
        click.echo(_human(json.loads(written["results.json"].read_text(encoding="utf-8")),
                          out_dir))
    if not result.converged:
        raise ComputationError(f"{campaign_file}: the {method} solver did not converge "
                               f"({result.message}); what it reached is in {out_dir}")
    if result.residual_rms_after_mm > result.residual_rms_before_mm * (1 + 1e-9):
        raise ComputationError(f"{campaign_file}: the fit made the residuals worse "
                               f"({result.residual_rms_before_mm:.6g} -> "
                               f"{result.residual_rms_after_mm:.6g} mm RMS); the result in "
                               f"{out_dir} must not be used")
    if strict and warnings:
        raise ComputationError(f"{campaign_file}: implausible result (--strict): "
                               + "; ".join(warnings))


def _human(res: dict, out_dir: str) -> str:
    ident = res["identifiability"]
    rms = res["residual_rms_mm"]
    lines = [
        f"identifiable: {ident['rank']} of "
        f"{len(ident['identifiable']) + len(ident['unidentifiable'])} parameters "
        f"({', '.join(ident['identifiable'])})",
        f"held at nominal: {', '.join(ident['unidentifiable']) or '-'}",
        f"residual RMS: {1e3 * rms['before']:.3f} um before, {1e3 * rms['after']:.3f} um after",
    ]
    s = res.get("summary")
    if s:
        lines.append(f"mean roundness error RE: {1e3 * s['re_mean_before_mm']:.2f} um measured, "
                     f"{1e3 * s['re_mean_after_predicted_mm']:.2f} um predicted after "
                     "compensation")
    lines.append(f"status: {'converged' if res['converged'] else 'NOT converged'} "
                 f"({res['message']})")
    lines.append(f"wrote {out_dir}/report.html, results.json, calibrated_robot.toml (and .txt: "
                 "the table and the controller corrections), figures/")
    from pathlib import Path

    virtual = (Path(res.get("campaign", ".")).parent / "truth.json").exists()
    lines.append(f"open {out_dir}/report.html; " + (
        "the campaign was written by the virtual cell (truth.json beside it): the robot is "
        "simulated" if virtual else "the robot is the one the campaign's files measured"))
    return "\n".join(lines)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(calibrate())
