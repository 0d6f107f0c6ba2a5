"""``dbbcal circle``: circular-test metrology verbs (``evaluate``).

Only wiring: the figures are :mod:`dbbcal.workflow.circle_figures`', the plot
:func:`dbbcal.metrology.polar_plot.plot_polar_deviation`'s.
"""

from __future__ import annotations

import click

from dbbcal.cli.common import LENGTH_WHY, MAX_RANGE_MM, RANGE_WHY, guard_paths, plausible, warn
from dbbcal.errors import InputError
from dbbcal.fileio import MAX_LENGTH_MM, check_writable, json_text
from dbbcal.kinematics import load_robot
from dbbcal.metrology.polar_plot import PolarTrace, plot_polar_deviation
from dbbcal.workflow.circle_figures import (
    circle_figures,
    direction,
    file_bar_length,
    read_circle_pair,
)


@click.group()
def circle() -> None:
    """Circular (ballbar) test figures."""


def _parse_centre(text: str | None):
    if text is None:
        return None
    try:
        vals = [float(v) for v in text.split(",")]
    except ValueError:
        vals = []
    if len(vals) not in (2, 3) or not all(abs(v) <= MAX_LENGTH_MM for v in vals):
        raise InputError(
            f"--centre {text!r}: give 2 or 3 comma-separated numbers in mm, each within "
            f"+-{MAX_LENGTH_MM:g} mm, e.g. --centre 35,571,120."
        )
    return vals + [0.0] * (3 - len(vals))


@circle.command("evaluate")
@click.argument("file", type=click.Path(dir_okay=False))
@click.option(
    "--length",
    "length_mm",
    type=float,
    default=None,
    help="Nominal (calibrated) bar length in mm; radius = length + deviation. Default: "
    "the file's '# nominal_length_mm' line.",
)
@click.option("--json", "as_json", is_flag=True,
              help="Print the figures as JSON (keys: docs/formats.md).")
@click.option("--quiet", is_flag=True, help="Print nothing but errors (and --json).")
@click.option(
    "--plot",
    "plot_path",
    type=click.Path(dir_okay=False),
    default=None,
    help="Also write the polar deviation plot (.png or .svg).",
)
@click.option("--force", is_flag=True, help="Replace an existing --plot file.")
@click.option(
    "--range",
    "range_mm",
    type=float,
    default=1.0,
    show_default=True,
    help="Instrument measuring range, +-mm; readings beyond it are rejected.",
)
@click.option(
    "--centre",
    "centre",
    default=None,
    help="Nominal centre X,Y[,Z] in mm, for position (x_mm, y_mm) data; "
    "default the file's '# centre_mm' line, else the origin.",
)
@click.option(
    "--reverse",
    "reverse_path",
    type=click.Path(dir_okay=False),
    default=None,
    help="CSV of the same circle run in the opposite direction: adds the ISO 230-4 "
    "hysteresis H and bidirectional G(b), the set-up's diagnostics from both runs (servo "
    "mismatch needs them), and overlays both runs on the plot.",
)
@click.option(
    "--robot",
    "robot_ref",
    default=None,
    help="Robot (preset name or robot TOML) whose joint Jacobian maps the joint angles of "
    "the samples (q1..qN columns) to the bar: lost motion, reversal spikes and cyclic "
    "error per joint, servo mismatch with --reverse.",
)
@click.option(
    "--harmonics",
    "harmonics",
    type=click.IntRange(0, 10),
    default=None,
    help="Highest harmonic order fitted (0-10). Default: the highest the arc and the sample "
    "count determine (condition number <= 30); a higher one is refused.",
)
@guard_paths(inputs=("file", "reverse_path"), outputs=("plot_path",))
def evaluate(
    file: str,
    length_mm: float | None,
    as_json: bool,
    quiet: bool,
    plot_path: str | None,
    force: bool,
    range_mm: float,
    centre: str | None,
    reverse_path: str | None,
    robot_ref: str | None,
    harmonics: int | None,
) -> None:
    """Roundness and ISO 230-4 figures of one circle-test CSV.

    FILE is a circle CSV (columns angle_deg, deviation_mm[, time_s, q1..qN], or
    x_mm, y_mm[, z_mm] instead of deviation_mm). Prints the paper's RE, the LSC, MZC,
    MCC and MIC circles (centres relative to the nominal centre, in the circle plane)
    and the ISO 230-4 circular deviation G (LSC centre) and radial deviations F.

    Then the diagnostics: what each error source contributes, ranked by the RMS of the
    radial deviation it explains, in um (radius, scale mismatch, squareness, static
    shape; with q1..qN columns lost motion and reversal spikes per joint; with --robot
    also cyclic error per joint, and servo mismatch with --reverse).

    With --reverse, the second file is the opposite-direction run of the same circle
    and the hysteresis H and bidirectional G(b) are added.

    \b
    Examples:
      dbbcal circle evaluate P01.csv --length 150 --json --plot P01.png
      dbbcal circle evaluate P01.csv          # bar length from '# nominal_length_mm'
      dbbcal circle evaluate P01_ccw.csv --length 150 --reverse P01_cw.csv --plot P01.svg
      dbbcal circle evaluate P01-ccw.csv --reverse P01-cw.csv --robot epson-c4-a901
    """
    plausible("--length", length_mm, 0, MAX_LENGTH_MM, "mm", why=LENGTH_WHY)
    plausible("--range", range_mm, 0, MAX_RANGE_MM, "mm", why=RANGE_WHY)
    if length_mm is None:
        length_mm = file_bar_length(file)
    if plot_path is not None:
        if not plot_path.lower().endswith((".png", ".svg")):
            raise InputError(f"--plot {plot_path}: use a .png or .svg file name.")
        check_writable(plot_path, force)
    centre_mm = _parse_centre(centre)
    robot = None
    if robot_ref is not None:
        robot = load_robot(robot_ref)
    data, other, notes = read_circle_pair(file, reverse_path, length_mm, range_mm, centre_mm)
    for note in notes:
        warn(note)
    fig = circle_figures(data, other, length_mm, centre_mm, robot=robot, harmonics=harmonics)
    if plot_path is not None:
        plot_polar_deviation(plot_path, [PolarTrace(*tr) for tr in fig.traces], length_mm,
                             force=force)
    if as_json:
        click.echo(json_text(fig.to_json_dict(notes), indent=2))
        return
    if quiet:
        return
    diag, bidir = fig.diagnostics, fig.bidirectional
    click.echo(_human(fig.evaluation, data.source, data.coverage_deg(), plot_path))
    h = ", ".join(f"{x.order}: {x.amplitude_mm * 1e3:.2f} um @ {x.phase_deg:.0f} deg"
                  for x in diag.harmonics[:4] if x.amplitude_mm is not None) or "none"
    click.echo(f"  harmonics (order: amplitude @ phase) {h}; {diag.order.reason}; "
               f"{len(diag.reversals)} joint reversal(s)")
    click.echo(_ranked_text(fig.ranking, f"diagnostics of {data.source}"))
    if bidir is not None:
        click.echo(
            f"  with reverse run {bidir['reverse_source']} ({direction(other)}):\n"
            f"  ISO 230-4 hysteresis H        {bidir['H_mm'] * 1e3:10.2f} um\n"
            f"  ISO 230-4 G(b) (LSC centre)   {bidir['G_b_mm'] * 1e3:10.2f} um\n"
            f"  ISO 230-4 G(b) (MZC centre)   {bidir['G_b_mzc_mm'] * 1e3:10.2f} um\n"
            f"  reverse run G (LSC centre)    {bidir['reverse'].G_lsc_mm * 1e3:10.2f} um"
        )
        click.echo(_ranked_text(bidir["reverse_ranking"], f"diagnostics of {other.source}"))
        click.echo(_ranked_text(fig.setup_ranking, "diagnostics of the set-up (both runs)"))


def _ranked_text(ranking, title: str) -> str:
    """The ranked list as lines of text (um)."""
    lines = [f"  {title}: RMS of the radial deviation each explains (centre offset removed: "
             f"{ranking.deviation_rms_um:.2f} um; left unexplained {ranking.residual_rms_um:.2f}"
             " um)"]
    for k, it in enumerate(ranking.found, 1):
        lines.append(f"  {k:2d}. {it.label:34s} {it.rms_um:8.2f} um  (alone "
                     f"{it.unique_rms_um:.2f})  {it.summary}")
    rest = [it.label for it in ranking.items if it.status != "found"]
    if rest:
        lines.append("      looked for, not found: " + "; ".join(rest))
    for effect, why in ranking.not_determined:
        lines.append(f"      {effect}: {why}")
    return "\n".join(lines)


def _human(result, source: str, coverage: float, plot_path: str | None) -> str:
    um = 1e3
    lines = [
        f"{source}: {result.samples} samples, nominal radius {result.nominal_radius_mm:g} mm, "
        f"coverage {coverage:.1f} deg",
        f"  paper RE (nominal centre)     {result.re_mm * um:10.2f} um",
        f"  ISO 230-4 G (LSC centre)      {result.G_lsc_mm * um:10.2f} um",
    ]
    if result.G_mzc_mm is not None:
        lines.append(f"  ISO 230-4 G (MZC centre)      {result.G_mzc_mm * um:10.2f} um")
    lines.append(
        f"  ISO 230-4 F_max / F_min       {result.F_max_mm * um:+10.2f} / "
        f"{result.F_min_mm * um:+.2f} um"
    )
    lines.append("  circle   centre u, v (mm)            radius (mm)      roundness (um)")
    names = {"lsc": "LSC", "mzc": "MZC", "mcc": "MCC", "mic": "MIC"}
    for key, name in names.items():
        f = result.fits.get(key)
        if f is None:
            why = result.omitted.get(key, "not computed")
            lines.append(f"  {name}      not computed: {why}")
            continue
        lines.append(
            f"  {name}   {f.centre_mm[0]:+12.6f} {f.centre_mm[1]:+12.6f}   "
            f"{f.radius_mm:14.6f}   {f.roundness_mm * um:12.2f}"
        )
    if plot_path:
        lines.append(f"  polar plot written to {plot_path}")
    return "\n".join(lines)
