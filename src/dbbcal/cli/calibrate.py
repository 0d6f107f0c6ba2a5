"""``dbbcal calibrate``: campaign in, calibrated robot + report out; several campaigns
(or ``--list FILE``): a fleet, each robot's folder under ``--out`` with ``fleet.csv`` and
``fleet.html``.

Only wiring: the options make a :class:`~dbbcal.identification.config.CalibrationConfig` and a
:class:`~dbbcal.workflow.calibration_job.CalibrationJob`; one campaign is calibrated into
one folder by :func:`dbbcal.workflow.calibration_job.calibrate_into` (through
:func:`dbbcal.calibrate`), a fleet by :func:`dbbcal.workflow.fleet.run_fleet` (the same
function per robot), the folders written by :mod:`dbbcal.report.folders`.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import click

from dbbcal.cli.common import (
    MAX_ITERATIONS,
    MAX_NOISE_MM,
    MAX_RANGE_MM,
    NOISE_WHY,
    RANGE_WHY,
    allow_outside_data_option,
    check_paths,
    force_option,
    guard_paths,
    json_option,
    noise_options,
    out_option,
    plausible,
    progress_reporter,
    quiet_option,
    range_option,
    seed_option,
    timestamped,
    warn,
)
from dbbcal.errors import ComputationError, InputError
from dbbcal.identification.config import LOSSES, CalibrationConfig
from dbbcal.identification.families.choose import LOST_MOTION_FLANKS
from dbbcal.identification.families.spec import FAMILY_NAMES
from dbbcal.identification.priors import read_priors
from dbbcal.report.folders import render_report_folder, write_failure_folder, write_fleet_folder
from dbbcal.run_folder import open_run_folder
from dbbcal.workflow.calibration_job import CalibrationJob, FolderWriters, calibrate_into
from dbbcal.workflow.fleet import fleet_entries, read_fleet_list, run_fleet
from dbbcal.workflow.verdict import CHANGE_SIGN_NOTE


def _families_arg(text: str) -> tuple[str, ...]:
    """``--families`` as a tuple of names ('none': ()); an unknown name is bad input."""
    names = tuple(t.strip() for t in text.split(",") if t.strip())
    if names in ((), ("none",)):
        return ()
    bad = [n for n in names if n not in FAMILY_NAMES]
    if bad:
        raise InputError(f"--families {text!r}: unknown family {bad[0]!r}; give a comma "
                         f"list of {', '.join(FAMILY_NAMES)}, or none")
    return names


def _checked_numbers(range_mm: float, eps: float, iterations: int, noise_mm: float | None,
                     max_std_mm: float | None,
                     polar_range: str | None) -> tuple[float, float] | None:
    """Bad input (exit 2) for an implausible --range, --eps, --iterations, --noise,
    --max-std or --polar-range, and for --noise without --max-std; returns the polar
    range (:func:`_polar_range`)."""
    plausible("--range", range_mm, 0, MAX_RANGE_MM, "mm", why=RANGE_WHY)
    plausible("--eps", eps, 0, 1, "rad", why="a step bound beyond 1 rad is no bound")
    plausible("--iterations", iterations, 1, MAX_ITERATIONS, lo_open=False)
    for opt, v in (("--noise", noise_mm), ("--max-std", max_std_mm)):
        plausible(opt, v, 0, MAX_NOISE_MM, "mm", why=NOISE_WHY)
    polar_range_um = _polar_range(polar_range)
    if noise_mm is not None and max_std_mm is None:
        raise InputError("--noise needs --max-std: the noise rule holds the combinations "
                         "whose standard error at that noise exceeds --max-std")
    return polar_range_um


@click.command("calibrate")
@click.argument("campaign_files", metavar="CAMPAIGN.toml...", nargs=-1,
                type=click.Path(dir_okay=False))
@click.option("--list", "list_file", default=None, metavar="FILE",
              help="A fleet: calibrate the campaigns listed in FILE (one TOML path a line, "
              "'#' comment lines; relative to FILE), besides those named.")
@click.option("--workers", type=int, default=None,
              help="Fleet: local worker processes (default: the CPU count).")
@click.option("--scheduler", default=None, metavar="ADDRESS",
              help="Fleet: run on this Dask distributed scheduler instead.")
@out_option("Output folder (default: a new dbbcal-calibration-YYYYmmdd-HHMMSS, or "
            "dbbcal-fleet-... for a fleet).")
@click.option("--method", type=click.Choice(["lm", "paper"]), default="lm", show_default=True,
              help="lm: Levenberg-Marquardt over the identifiable parameters; paper: the "
              "paper's iterative least squares.")
@click.option("--base-tool", "include_base_tool", is_flag=True,
              help="Also consider the base and tool parameters (default: joint parameters).")
@click.option("--bar-offset", is_flag=True,
              help="Fit one bar-length offset shared by all DBB set-ups (then a common "
              "scale of all lengths is not observable).")
@click.option("--loss", type=click.Choice(LOSSES), default="linear", show_default=True,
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
@noise_options("The noise rule: a fixed reading noise (1 sigma, mm) with which the "
               "parameter columns whose standard error exceeds --max-std are held (the "
               "columns rule); needs --max-std. Default: the noise is estimated from the "
               "data.",
               "Standard error (mm at the arm's reach; default 0.05) that labels a "
               "combination well determined (and the gauge's tolerance); with --noise, "
               "the noise rule's limit.")
@click.option("--rule", type=click.Choice(["auto", "columns"]), default="auto",
              show_default=True,
              help="lm: auto = candidates to the structural rank, the smallest within one "
              "standard error of the lowest cross-validated error (at least 8 folds), "
              "rigid gauge fixed over the validity domain; columns = the version-1 fit of "
              "every parameter the rank analysis calls identifiable.")
@click.option("--strict", is_flag=True,
              help="Exit 1 and write no calibrated robot when the result is implausible "
              "(parameter changes beyond 5 mm or 1 deg, centre balls beyond 5 mm), not "
              "only warn.")
@click.option("--priors", "priors_file", default=None, metavar="FILE",
              help="Manufacturing-tolerance priors (TOML, docs/formats.md) for a MAP fit "
              "of the default rule; recorded in results.json.")
@click.option("--families", "families", default=",".join(FAMILY_NAMES), show_default=True,
              metavar="LIST",
              help="Parameter families beyond geometry tried on top of the chosen "
              "geometry, each kept only if cross-validation accepts it (comma list of "
              f"{', '.join(FAMILY_NAMES)}; 'none' for the geometry only).")
@click.option("--lost-motion-flank", "lost_motion_flank",
              type=click.Choice(LOST_MOTION_FLANKS), default=LOST_MOTION_FLANKS[0],
              show_default=True,
              help="The lost-motion family's flank on a gravity-loaded joint: superposed = a "
              "motion and a torque-sign term on each joint that holds a link; net = one "
              "net-torque term (backlash with Coulomb friction, its friction level chosen "
              "from a grid) on each joint with a compliance pair (docs/method.md 4.4).")
@click.option("--thermal", is_flag=True,
              help="Remove the thermal growth that repeated circles (repeat_of, "
              "start_time) show from the readings before the fit (always reported).")
@range_option("DBB measuring range, +-mm; readings beyond it are rejected as bad input.")
@seed_option("Random seed, recorded in results.json (the calibration itself draws no "
             "random numbers: a run is repeatable with or without it).")
@allow_outside_data_option("Accept data files outside the campaign's folder (absolute or "
                           "../ paths).")
@click.option("--polar-range", "polar_range", default=None, metavar="LO,HI",
              help="Radial scale of every polar plot of the report, um (e.g. -200,200); "
              "default the extremes of the worst circle.")
@force_option("Replace an earlier run of this verb in --out (only the files its manifest lists).")
@json_option("Print results.json to stdout.")
@quiet_option()
@guard_paths(inputs=("campaign_files", "list_file", "priors_file"), outputs=("out_dir",),
             folders=("out_dir",))
def calibrate(campaign_files: tuple[str, ...], list_file: str | None, workers: int | None,
              scheduler: str | None, out_dir: str | None, method: str,
              include_base_tool: bool, bar_offset: bool, loss: str, eps: float,
              iterations: int, joints: str, noise_mm: float | None, max_std_mm: float | None,
              rule: str, strict: bool, range_mm: float, seed: int, polar_range: str | None,
              force: bool, as_json: bool, quiet: bool, allow_outside_data: bool = False,
              priors_file: str | None = None, families: str = "",
              thermal: bool = False, lost_motion_flank: str = "superposed") -> None:
    """Calibrate the robot of a campaign from its circle tests (or a fleet of robots).

    Reads CAMPAIGN.toml and its CSVs (every problem is reported with the file, the row or
    key and the fix: exit 2), analyses identifiability, identifies the identifiable
    parameters together with every set-up's centre ball, and writes to --out:
    report.html, results.json, calibrated_robot.toml and figures/.

    By default only the combinations the data determine are fitted (noise estimated
    from the residuals, correlation along each circle, floored at the bar's
    specification), leave-set-ups-out cross-validation picks how many, and the rigid
    placement the bar cannot see is left at the nominal's (docs/method.md).

    Exit 1 and no calibrated_robot.toml when the calibration fails or must not be used
    (nothing identifiable, no convergence, held-out set-ups not better than nominal:
    status not-applied, --strict and implausible): the folder then still holds what was
    learned (identifiability, cross-validation, report). Exit 2 when the logged joints do
    not belong to the campaign's robot.

    A fleet (several campaigns, or --list): every robot is calibrated with the same
    options (a campaign's own priors = "FILE" key applies to it alone) into --out/NAME/
    (NAME its campaign's folder name, made unique with -2, -3, ...), exactly what a run of
    that campaign alone writes, on --workers local processes or the Dask --scheduler;
    --out/fleet.csv and fleet.html compare them. One robot's failure never stops the
    others. Exit 0 when all were calibrated, 1 when any was not, 2 for bad fleet input.

    \b
    Examples:
      dbbcal calibrate examples/epson-30-planes/campaign.toml --out cal
      dbbcal calibrate campaign.toml --out cal --method paper --iterations 5
      dbbcal calibrate campaign.toml --out cal --force --quiet --json > results.json
      dbbcal calibrate line1/*/campaign.toml --out plant --workers 4
      dbbcal calibrate --list robots.txt --out plant --scheduler tcp://host:8786
    """

    polar_range_um = _checked_numbers(range_mm, eps, iterations, noise_mm, max_std_mm,
                                      polar_range)
    # the paper's method has no robust loss: --loss is ignored with it (and recorded)
    config = CalibrationConfig(
        method=method, include_base_tool=include_base_tool, bar_offset=bar_offset,
        loss=loss if method == "lm" else "linear", eps=eps, iterations=iterations,
        joints=joints, rule=rule, noise_mm=noise_mm, max_std_mm=max_std_mm,
        range_mm=range_mm, strict=strict, priors=priors_file,
        families=_families_arg(families), thermal=thermal,
        lost_motion_flank=lost_motion_flank)
    if priors_file is not None:              # a bad priors file is bad input before any work

        read_priors(priors_file)
    options = {"method": method, "include_base_tool": include_base_tool,
               "bar_offset": bar_offset, "loss": loss, "eps": eps, "iterations": iterations,
               "joints": joints, "noise_mm": noise_mm, "max_std_mm": max_std_mm,
               "rule": config.effective_rule, "strict": strict, "range_mm": range_mm,
               "seed": seed, "priors": priors_file, "families": list(config.families),
               "thermal": thermal, "lost_motion_flank": lost_motion_flank}
    job = CalibrationJob(config, options, allow_outside_data, polar_range_um)
    if list_file is not None or len(campaign_files) > 1:
        _fleet(list(campaign_files), list_file, job, workers, scheduler, out_dir, force,
               as_json, quiet)
        return
    if not campaign_files:
        raise InputError("no campaign given: dbbcal calibrate CAMPAIGN.toml --out DIR (or "
                         "several campaigns, or --list FILE, for a fleet).")
    if workers is not None or scheduler is not None:
        raise InputError("--workers and --scheduler are for a fleet (several campaigns or "
                         "--list FILE); one campaign is calibrated in this process.")
    _single(campaign_files[0], job, out_dir, force, as_json, quiet)


def _writers() -> FolderWriters:
    return FolderWriters(report=render_report_folder, failure=write_failure_folder)


def _single(campaign_file: str, job: CalibrationJob, out_dir: str | None, force: bool,
            as_json: bool, quiet: bool) -> None:
    """One campaign into one folder (the folder checked and locked before the work)."""
    if out_dir is None:
        out_dir = timestamped("dbbcal-calibration")
    run = open_run_folder(out_dir, force, "calibrate")
    with progress_reporter(quiet or as_json) as progress:
        outcome = calibrate_into(run.path, campaign_file, job, _writers(), progress=progress)
    run.commit()
    results_text = run.final(outcome.written["results.json"]).read_text(encoding="utf-8")
    if outcome.state == "failed":
        if as_json:
            click.echo(results_text, nl=False)
        raise ComputationError(f"{campaign_file}: calibration failed: {outcome.reason} "
                               f"(the analysis and the report are in {out_dir})")
    for w in outcome.warnings:
        warn(w)
    if as_json:
        click.echo(results_text, nl=False)
    elif not quiet:
        click.echo(_human(json.loads(results_text), out_dir))
    if outcome.reason:
        raise ComputationError(f"{campaign_file}: {outcome.reason}; no calibrated_robot.toml "
                               f"was written (the report is in {out_dir})")


def _fleet(campaign_files: list[str], list_file: str | None, job: CalibrationJob,
           workers: int | None, scheduler: str | None, out_dir: str | None, force: bool,
           as_json: bool, quiet: bool) -> None:
    """Every campaign into out_dir/NAME/, then fleet.csv, fleet.json and fleet.html."""
    if workers is not None and workers < 1:
        raise InputError(f"--workers {workers}: give at least 1.")
    if list_file is not None:
        listed = read_fleet_list(list_file)
        check_paths({"list_file": listed}, {"out_dir": out_dir}, folders=("out_dir",))
        campaign_files += listed
    entries = fleet_entries(campaign_files)
    if out_dir is None:
        out_dir = timestamped("dbbcal-fleet")
    run = open_run_folder(out_dir, force, "calibrate")
    with progress_reporter(quiet or as_json) as progress:
        result = run_fleet(entries, job, _writers(), run.path, workers=workers,
                           scheduler=scheduler, progress=progress)
        write_fleet_folder(result, run.path)
    run.commit()
    if as_json:
        click.echo(run.final(run.path / "fleet.json").read_text(encoding="utf-8"), nl=False)
    elif not quiet:
        click.echo(result.summary())
        click.echo(f"wrote {out_dir}/fleet.csv, fleet.json, fleet.html and one folder per "
                   "robot")
    if not result.ok:
        bad = [r.name for r in result.rows if r.state != "calibrated"]
        raise ComputationError(f"{len(bad)} of {len(result.rows)} robots not calibrated: "
                               f"{', '.join(bad)} (fleet.csv in {out_dir} says why)")


def _polar_range(text: str | None) -> tuple[float, float] | None:
    if text is None:
        return None
    try:
        lo, hi = (float(v) for v in text.split(","))
    except ValueError:
        lo = hi = math.nan
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < 0 < hi) or max(-lo, hi) > 1e5:
        raise InputError(f"--polar-range {text!r}: give LO,HI in um with -100000 <= LO < 0 < "
                         "HI <= 100000, e.g. --polar-range -200,200")
    return lo, hi


def _human(res: dict, out_dir: str) -> str:
    ident = res["identifiability"]
    rms = res["residual_rms_mm"]
    tr = res.get("trust") or {}
    n_all = len(ident['identifiable']) + len(ident['unidentifiable'])
    st = res.get("status", {})
    lines = [f"verdict: {st.get('verdict', st.get('state', ''))}"]
    if tr:
        lines += [f"structural rank {ident['rank']} of {n_all} parameters; fitted "
                  f"combinations: {tr['fitted_combinations']} (standard error below "
                  f"{1e3 * tr['max_std_mm']:g} um at the noise of the data: "
                  f"{tr['candidates_at_noise']} of {tr.get('candidates', '?')} candidates; "
                  "chosen by cross-validation, the fewest within one standard error of "
                  "the lowest held-out error)",
                  f"held at nominal: {', '.join(res.get('held_at_nominal', [])) or '-'}"]
    else:
        lines += [
            f"structural rank {ident['rank']} of {n_all} parameters; fitted: "
            f"{', '.join(ident['identifiable'])}",
            f"held at nominal: {', '.join(ident['unidentifiable']) or '-'}"]
    lines += [
        f"residual RMS: {1e3 * rms['before']:.3f} um before, {1e3 * rms['after']:.3f} um after",
    ]
    for d, b in (res.get("headline") or {}).get("by_direction", {}).items():
        lines.append(f"mean ISO 230-4 G, {d.upper()}: {1e3 * b['G_mean_before_mm']:.2f} um "
                     f"measured, {1e3 * b['G_mean_after_mm']:.2f} um predicted after "
                     f"({_signed(b.get('G_change_pct'))}; worse on {len(b['G_worse'])} of "
                     f"{b['circles']})")
    s = res.get("summary")
    if s:
        lines.append(f"mean roundness error RE: {1e3 * s['re_mean_before_mm']:.2f} um measured, "
                     f"{1e3 * s['re_mean_after_predicted_mm']:.2f} um predicted after "
                     f"compensation ({_signed(s.get('re_change_predicted_pct'))})")
    cv = tr.get("cross_validation") or {}
    if cv.get("held_out_rms_mm"):
        h = cv["held_out_rms_mm"]
        folds = cv.get("folds") or {}
        lines.append(f"held out (cross-validation, {folds.get('count', '?')} folds, "
                     f"{folds.get('kind', '?')}): "
                     f"{1e3 * h['before']:.3f} um nominal, {1e3 * h['after']:.3f} um "
                     f"calibrated; {tr['fitted_combinations']} fitted combination(s)"
                     + _families_text(tr, res.get("families")))
    if s or (res.get("headline") or {}).get("by_direction"):
        lines.append(CHANGE_SIGN_NOTE)
    lines.append(f"solver: {'converged' if res['converged'] else 'NOT converged'} "
                 f"({res['message']})")
    if st.get("model_written", True):
        lines.append(f"wrote {out_dir}/report.html, results.json, calibrated_robot.toml (and "
                     ".txt: the table and the controller corrections), figures/")
    else:
        lines.append(f"wrote {out_dir}/report.html, results.json, figures/ (no "
                     "calibrated_robot.toml)")

    virtual = (Path(res.get("campaign", ".")).parent / "truth.json").exists()
    lines.append(f"open {out_dir}/report.html; " + (
        "the campaign was written by the virtual cell (truth.json beside it): the robot is "
        "simulated" if virtual else "the robot is the one the campaign's files measured"))
    return "\n".join(lines)


def _families_text(trust: dict, families: dict | None = None) -> str:
    """`` and the families compliance (4 of 8 combinations), ...``: the accepted families
    of results.json ``trust`` with the combinations their last accepted trial fitted, a
    family whose results.json ``families`` entry has ``in_model`` false (the servo) marked
    as the campaign's nuisance; "" when none."""
    trials = {r["family"]: r for r in (trust.get("cross_validation") or {}).get("families", [])
              if r.get("accepted")}
    names = trust.get("families") or []
    if not names:
        return ""
    parts = []
    for n in names:
        r = trials.get(n, {})
        of = r.get("combination_std_mm")
        what = [] if of is None else [f"{r.get('combinations_fitted', '?')} of {len(of)} "
                                      "combinations"]
        if not ((families or {}).get(n) or {}).get("in_model", True):
            what.insert(0, "a nuisance of the campaign, not in the model")
        parts.append(f"{n} ({'; '.join(what)})" if what else n)
    return " and the families " + ", ".join(parts)


def _signed(pct) -> str:
    return "n/a" if pct is None else f"{pct:+.1f} %"


if __name__ == "__main__":  # pragma: no cover
    sys.exit(calibrate())
