"""``dbbcal verify``: circle tests and interferometer runs after compensation, compared
with the same measurements before. Computation in :mod:`dbbcal.workflow.verification`, the report in
:mod:`dbbcal.report.verification`."""

from __future__ import annotations

import json
import sys

import click

from dbbcal.errors import InputError


def progress_wrapper(quiet: bool):
    """A callable ``(iterable, label) -> iterable`` showing a progress bar on stderr,
    or passing the iterable through when ``quiet``."""

    def wrap(items, label: str):
        items = list(items)
        if quiet or len(items) < 2:
            yield from items
            return
        with click.progressbar(items, label=label, file=sys.stderr) as bar:
            yield from bar

    return wrap


def check_out_dir(out_dir: str, force: bool) -> None:
    """The checks of :func:`dbbcal.fileio.prepare_output_dir` without creating anything:
    InputError if ``out_dir`` is a file, or a non-empty folder and not ``force``."""
    from pathlib import Path

    p = Path(out_dir)
    if p.exists() and (not p.is_dir() or (any(p.iterdir()) and not force)):
        from dbbcal.fileio import prepare_output_dir

        prepare_output_dir(p, force)  # raises the standard message


@click.command("verify")
@click.argument("after", nargs=-1, required=True, type=click.Path(dir_okay=False))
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
@click.option("--force", is_flag=True, help="Write into an existing non-empty --out folder.")
@click.option("--json", "as_json", is_flag=True, help="Print the figures as JSON.")
@click.option("--quiet", is_flag=True, help="No progress bar; print only errors (and --json).")
@click.option("--fail-if-worse", is_flag=True,
              help="Exit 1 when the mean roundness error (or an interferometer range) "
              "after is larger than before.")
def verify(after: tuple[str, ...], before: tuple[str, ...], length_mm: float | None,
           range_mm: float, out_dir: str | None, force: bool, as_json: bool, quiet: bool,
           fail_if_worse: bool) -> None:
    """Verify a calibration from measurements taken after compensation.

    AFTER is one or more circle CSVs (DBB tests: angle_deg, deviation_mm; or positions
    x_mm, y_mm), interferometer CSVs (target_mm, measured_mm, direction, run) or campaign
    TOML files. Prints per circle the roundness error RE and ISO 230-4 G, their mean and
    std over all circles and, with --before, the improvement; per interferometer axis the
    range and std of the deviations and the ISO 230-2 figures.

    \b
    Examples:
      dbbcal verify after/campaign.toml --before before/campaign.toml --out verify-report
      dbbcal verify P01_after.csv --before P01.csv --length 150
      dbbcal verify x_after.csv --before x_before.csv --json
    """
    from dbbcal.report.verification import write_verification_report
    from dbbcal.workflow.verification import evaluate_verification, finite_positive, load_inputs

    finite_positive(length_mm, "--length")
    finite_positive(range_mm, "--range")
    if out_dir is not None:
        check_out_dir(out_dir, force)  # refuse before the work, not after it
    a_in = load_inputs(list(after), length_mm, range_mm)
    b_in = load_inputs(list(before), length_mm, range_mm) if before else None
    wrap = progress_wrapper(quiet or as_json)
    results = evaluate_verification(a_in, b_in, progress=wrap)
    if out_dir is not None:
        write_verification_report(out_dir, results, a_in, b_in, force=force, progress=wrap)
    for w in results["warnings"]:
        click.echo(f"dbbcal: warning: {w}", err=True)
    if as_json:
        click.echo(json.dumps(results, indent=2))
    elif not quiet:
        click.echo(_human(results, out_dir))
    if fail_if_worse:
        worse = _worse(results)
        if worse:
            from dbbcal.errors import ComputationError

            raise ComputationError("verification: worse after than before: " + "; ".join(worse))
    if not results["circles"] and not results["interferometer"]:
        raise InputError("nothing to verify: no circle tests or interferometer runs in the inputs")


def _worse(results: dict) -> list[str]:
    out = []
    s = results["summary"]
    if "re_mean_before_mm" in s and s["re_mean_after_mm"] > s["re_mean_before_mm"]:
        out.append(f"mean RE {1e3 * s['re_mean_after_mm']:.2f} um after > "
                   f"{1e3 * s['re_mean_before_mm']:.2f} um before")
    for name, e in results["interferometer"].items():
        if "range_before_mm" in e and e["range_after_mm"] > e["range_before_mm"]:
            out.append(f"{name} range {1e3 * e['range_after_mm']:.2f} um after > "
                       f"{1e3 * e['range_before_mm']:.2f} um before")
    return out


def _human(results: dict, out_dir: str | None) -> str:
    lines = []
    circles = results["circles"]
    if circles:
        has_b = "re_before_mm" in circles[0]
        lines.append(f"{'circle':<12}{'RE after um':>12}{'G after um':>12}"
                     + (f"{'RE before um':>14}{'change':>9}" if has_b else ""))
        for c in circles:
            row = f"{c['name']:<12}{1e3 * c['re_after_mm']:12.2f}{1e3 * c['G_after_mm']:12.2f}"
            if has_b:
                ch = 100 * (c["re_after_mm"] - c["re_before_mm"]) / c["re_before_mm"]
                row += f"{1e3 * c['re_before_mm']:14.2f}{ch:+8.1f}%"
            lines.append(row)
        s = results["summary"]
        lines.append(f"mean RE after {1e3 * s['re_mean_after_mm']:.2f} um "
                     f"(std {1e3 * s['re_std_after_mm']:.2f} um)")
        if "re_mean_before_mm" in s:
            lines.append(f"mean RE before {1e3 * s['re_mean_before_mm']:.2f} um "
                         f"(std {1e3 * s['re_std_before_mm']:.2f} um): improvement "
                         f"{s['improvement_pct']:.1f} %")
    for name, e in results["interferometer"].items():
        row = (f"interferometer {name}: range {1e3 * e['range_after_mm']:.2f} um, "
               f"std {1e3 * e['std_after_mm']:.2f} um after")
        if "range_before_mm" in e:
            row += (f"; {1e3 * e['range_before_mm']:.2f} um, {1e3 * e['std_before_mm']:.2f} um "
                    "before")
        iso = e.get("iso230_2_after")
        if iso:
            row += f"; ISO 230-2 A {1e3 * iso['A_mm']:.2f} um, R {1e3 * iso['R_mm']:.2f} um"
        lines.append(row)
    if out_dir:
        lines.append(f"report written to {out_dir}/report.html")
    return "\n".join(lines)
