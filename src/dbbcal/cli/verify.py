"""``dbbcal verify``: circle tests and interferometer runs after compensation, compared
with the same measurements before. Computation in :mod:`dbbcal.workflow.verification`, the report in
:mod:`dbbcal.report.verification`."""

from __future__ import annotations

import click

from dbbcal.cli.common import (
    LENGTH_WHY,
    MAX_RANGE_MM,
    RANGE_WHY,
    guard_paths,
    plausible,
    progress_reporter,
)
from dbbcal.errors import ComputationError, InputError
from dbbcal.fileio import MAX_LENGTH_MM, json_text
from dbbcal.report.folders import render_report_folder
from dbbcal.run_folder import open_run_folder
from dbbcal.workflow.results import Verification
from dbbcal.workflow.verdict import CHANGE_SIGN_NOTE, format_change
from dbbcal.workflow.verification import VerificationInputs, evaluate_verification, load_inputs
from dbbcal.workflow.verification_run import check_comparable, iso9283_figures, worse_after
from dbbcal.workflow.verify_prediction import add_predictions, read_calibration_folder


def _iso9283_alone(iso9283_path: str, before: bool, calibration_dir: str | None,
                   out_dir: str | None, force: bool, as_json: bool, quiet: bool) -> None:
    """``dbbcal verify --iso9283 FILE`` without AFTER measurements: the one file's figures
    (printed, and the report folder with --out)."""
    if before or calibration_dir:
        raise InputError(f"{'--before' if before else '--calibration'} goes with AFTER "
                         "measurements; --iso9283 alone evaluates one file (give the "
                         "pose files as AFTER and --before to compare or predict them)")
    run = open_run_folder(out_dir, force, "verify") if out_dir is not None else None
    res = _print_iso9283(iso9283_path, as_json, quiet)
    if run is not None:
        empty = {"circles": [], "summary": {}, "interferometer": {}, "poses": {},
                 "warnings": [], "iso9283": res}
        render_report_folder(Verification(empty, VerificationInputs()), run.path)
        run.commit()


@click.command("verify")
@click.argument("after", nargs=-1, type=click.Path(dir_okay=False))
@click.option("--before", "before", multiple=True, type=click.Path(dir_okay=False),
              help="The same measurement before calibration (repeatable): circle CSV, "
              "interferometer CSV or campaign TOML. Paired with AFTER by name, else by order.")
@click.option("--length", "length_mm", type=float, default=None,
              help="Nominal bar length, mm, for circle CSVs without a "
              "'# nominal_length_mm' line (campaigns carry their own).")
@click.option("--range", "range_mm", type=float, default=1.0, show_default=True,
              help="DBB measuring range, +-mm; readings beyond it are rejected.")
@click.option("--out", "out_dir", type=click.Path(file_okay=False), default=None,
              help="Also write report.html, results.json and figures/ into this folder.")
@click.option("--force", is_flag=True,
              help="Replace an earlier run of this verb in --out (only the files its "
              "manifest lists).")
@click.option("--json", "as_json", is_flag=True, help="Print the figures as JSON.")
@click.option("--quiet", is_flag=True, help="No progress bar; print only errors (and --json).")
@click.option("--allow-outside-data", is_flag=True,
              help="Accept campaign data files outside the campaign's folder.")
@click.option("--iso9283", "iso9283_path", type=click.Path(dir_okay=False), default=None,
              help="ISO 9283 pose accuracy/repeatability AP, RP and distance accuracy/"
              "repeatability AD, RD from a repeated-pose CSV (pose, cycle, x_cmd_mm, "
              "y_cmd_mm, z_cmd_mm, x_mm, y_mm, z_mm).")
@click.option("--calibration", "calibration_dir", type=click.Path(file_okay=False),
              default=None, metavar="CAL_FOLDER",
              help="The --out folder of `dbbcal calibrate`: predict every AFTER item from "
              "its calibrated and nominal robot (its own held-out prediction for its "
              "circles) and say whether each measured figure lies within the "
              "prediction's uncertainty. A folder that wrote no model is refused.")
@click.option("--fail-if-worse", is_flag=True,
              help="Exit 1 when anything judged got worse after than before (circles' RE "
              "or G, the spread of RE, a line's range or std, a pose's AP or RP) or, with "
              "--calibration, the model did not deliver its prediction.")
@guard_paths(inputs=("after", "before", "iso9283_path", "calibration_dir"),
             outputs=("out_dir",), folders=("out_dir",))
def verify(after: tuple[str, ...], before: tuple[str, ...], length_mm: float | None,
           range_mm: float, out_dir: str | None, force: bool, as_json: bool, quiet: bool,
           fail_if_worse: bool, allow_outside_data: bool,
           iso9283_path: str | None = None, calibration_dir: str | None = None) -> None:
    """Verify a calibration from measurements taken after compensation.

    AFTER is one or more circle CSVs (DBB tests: angle_deg, deviation_mm; or positions
    x_mm, y_mm), interferometer CSVs (target_mm, measured_mm, direction, run), ISO 9283
    pose CSVs (pose, cycle, x_cmd_mm, ...) or campaign TOML files. Prints per circle the
    roundness error RE and ISO 230-4 G, their mean and std over all circles and, with
    --before, the signed change (-x %: the error fell); per interferometer axis the range
    and std of the deviations and the ISO 230-2 figures; per pose AP. Everything that got
    worse is a warning. With --calibration, each figure's prediction and its uncertainty,
    and the verdict: as predicted, did not deliver, or better than predicted.

    \b
    Examples:
      dbbcal verify after/campaign.toml --before before/campaign.toml --out verify-report
      dbbcal verify after/campaign.toml --before before/campaign.toml --calibration cal
      dbbcal verify P01_after.csv --before P01.csv --length 150
      dbbcal verify x_after.csv --before x_before.csv --json
      dbbcal verify --iso9283 tracker_poses.csv --json
    """
    plausible("--length", length_mm, 0, MAX_LENGTH_MM, "mm", why=LENGTH_WHY)
    plausible("--range", range_mm, 0, MAX_RANGE_MM, "mm", why=RANGE_WHY)
    if iso9283_path is not None and not after:
        _iso9283_alone(iso9283_path, bool(before), calibration_dir, out_dir, force, as_json,
                       quiet)
        return
    if not after:
        raise InputError("give the measurements after compensation (circle CSVs, "
                         "interferometer CSVs or campaign TOMLs) or --iso9283 FILE")

    cal = read_calibration_folder(calibration_dir) if calibration_dir is not None else None
    run = None
    if out_dir is not None:
        run = open_run_folder(out_dir, force, "verify")  # refuse before the work
    a_in = load_inputs(list(after), length_mm, range_mm, allow_outside_data)
    b_in = load_inputs(list(before), length_mm, range_mm, allow_outside_data) if before else None
    check_comparable(a_in, b_in)
    with progress_reporter(quiet or as_json) as progress:
        results = evaluate_verification(a_in, b_in, progress=progress)
        if cal is not None:
            add_predictions(results, cal, list(before), a_in, b_in, range_mm=range_mm,
                            allow_outside_data=allow_outside_data)
        if iso9283_path is not None:
            results["iso9283"] = iso9283_figures(iso9283_path)
        if out_dir is not None:
            render_report_folder(Verification(results, a_in, b_in), run.path,
                                 progress=progress)
    if run is not None:
        run.commit()
    for w in results["warnings"]:
        click.echo(f"dbbcal: warning: {w}", err=True)
    if as_json:
        click.echo(json_text(results, indent=2))
    elif not quiet:
        click.echo(_human(results, out_dir))
        if "iso9283" in results:
            click.echo(_human_iso9283(results["iso9283"]))
    if fail_if_worse:
        worse = worse_after(results)
        if results.get("verdict") == "did not deliver":
            worse.append("the model did not deliver its prediction")
        if worse:
            raise ComputationError("verification: worse after than before: " + "; ".join(worse))
    if not results["circles"] and not results["interferometer"] and not results["poses"]:
        raise InputError("nothing to verify: no circle tests, interferometer runs or pose "
                         "files in the inputs")


def _print_iso9283(path: str, as_json: bool, quiet: bool) -> dict:
    res = iso9283_figures(path)
    if as_json:
        click.echo(json_text({"iso9283": res}, indent=2))
    elif not quiet:
        click.echo(_human_iso9283(res))
    return res


def _human_iso9283(res: dict) -> str:
    lines = [f"ISO 9283 {'pose':<10}{'AP um':>10}{'RP um':>10}{'cycles':>8}"]
    lines += [f"{'':9}{p['pose']:<10}{1e3 * p['AP_mm']:10.2f}{1e3 * p['RP_mm']:10.2f}"
              f"{p['cycles']:8d}" for p in res["poses"]]
    lines.append(f"{'':9}{'distance':<14}{'AD um':>10}{'RD um':>10}")
    lines += [f"{'':9}{d['from'] + '-' + d['to']:<14}{1e3 * d['AD_mm']:10.2f}"
              f"{1e3 * d['RD_mm']:10.2f}" for d in res["distances"]]
    return "\n".join(lines)


def _human(results: dict, out_dir: str | None) -> str:
    lines = []
    circles = results["circles"]
    compared = False
    if circles:
        has_b = "re_before_mm" in circles[0]
        has_p = any(c.get("re_predicted_mm") is not None for c in circles)
        compared |= has_b
        lines.append(f"{'circle':<12}{'RE after um':>12}{'G after um':>12}"
                     + (f"{'RE before um':>14}{'change':>9}" if has_b else "")
                     + (f"{'RE predicted um':>18}  verdict" if has_p else ""))
        for c in circles:
            row = f"{c['name']:<12}{1e3 * c['re_after_mm']:12.2f}{1e3 * c['G_after_mm']:12.2f}"
            if has_b:
                row += f"{1e3 * c['re_before_mm']:14.2f}{format_change(c['change_pct']):>9}"
            if c.get("re_predicted_mm") is not None:
                row += (f"{1e3 * c['re_predicted_mm']:10.2f} +- "
                        f"{1e3 * c['re_predicted_std_mm']:<5.2f}  {c['verdict']}")
            lines.append(row)
        s = results["summary"]
        lines.append(f"mean RE after {1e3 * s['re_mean_after_mm']:.2f} um "
                     f"(std {1e3 * s['re_std_after_mm']:.2f} um)")
        if "re_mean_before_mm" in s:
            lines.append(f"mean RE before {1e3 * s['re_mean_before_mm']:.2f} um "
                         f"(std {1e3 * s['re_std_before_mm']:.2f} um): change of the mean "
                         f"{format_change(s['change_pct'])}, of the std "
                         f"{format_change(s.get('re_std_change_pct'))}")
        if s.get("re_mean_predicted_mm") is not None:
            lines.append(f"mean RE predicted {1e3 * s['re_mean_predicted_mm']:.2f} +- "
                         f"{1e3 * s['re_mean_predicted_std_mm']:.2f} um")
    for name, e in results["interferometer"].items():
        row = (f"interferometer {name}: range {1e3 * e['range_after_mm']:.2f} um, "
               f"std {1e3 * e['std_after_mm']:.2f} um after")
        if "range_before_mm" in e:
            compared = True
            row += (f"; {1e3 * e['range_before_mm']:.2f} um, {1e3 * e['std_before_mm']:.2f} um "
                    f"before ({format_change(e['range_change_pct'])}, "
                    f"{format_change(e['std_change_pct'])})")
        if e.get("range_predicted_mm") is not None:
            row += (f"; range predicted {1e3 * e['range_predicted_mm']:.2f} +- "
                    f"{1e3 * e['range_predicted_std_mm']:.2f} um: {e['verdict']}")
        iso = e.get("iso230_2_after")
        if iso:
            row += f"; ISO 230-2 A {1e3 * iso['A_mm']:.2f} um, R {1e3 * iso['R_mm']:.2f} um"
        lines.append(row)
    for name, e in results.get("poses", {}).items():
        lines.append(f"ISO 9283 {name}: {'pose':<10}{'AP after um':>12}"
                     f"{'AP before um':>14}{'change':>9}{'AP predicted um':>18}")
        for p in e["poses"]:
            row = f"{'':13}{p['pose']:<10}{1e3 * p['AP_after_mm']:12.2f}"
            if "AP_before_mm" in p:
                compared = True
                row += (f"{1e3 * p['AP_before_mm']:14.2f}"
                        f"{format_change(p['AP_change_pct']):>9}")
            if p.get("AP_predicted_mm") is not None:
                row += (f"{1e3 * p['AP_predicted_mm']:10.2f} +- "
                        f"{1e3 * p['AP_predicted_std_mm']:<5.2f}  {p['verdict']}")
            lines.append(row)
    if compared:
        lines.append(CHANGE_SIGN_NOTE)
    if results.get("verdict"):
        lines.append(f"verdict: {results['verdict_text']}")
        lines += [f"  {t}" for t in results.get("verdict_parts", [])]
    if out_dir:
        lines.append(f"report written to {out_dir}/report.html")
    return "\n".join(lines)
