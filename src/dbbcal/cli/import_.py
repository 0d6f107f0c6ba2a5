"""``dbbcal import ballbar``: a ball-bar time series and a controller joint log -> a circle
CSV of the campaign. Only wiring: :func:`dbbcal.workflow.ballbar_files.import_ballbar_files`
reads, synchronises and cuts; this writes the circle CSV and the record."""

from __future__ import annotations

from pathlib import Path

import click

from dbbcal.cli.common import MAX_SAMPLES, check_paths, plausible
from dbbcal.errors import InputError
from dbbcal.fileio import atomic_write_text, check_writable, json_text
from dbbcal.metrology.circle_io import write_circle_csv
from dbbcal.workflow.ballbar_files import import_ballbar_files


@click.group("import", context_settings={"help_option_names": ["-h", "--help"]})
def import_group() -> None:
    """Import measurements recorded by other software.

    \b
    Example:
      dbbcal import ballbar P01.bar.csv --joints P01.log.csv --robot epson-c4-a901 \\
          --out campaign/P01.csv
    """


@import_group.command("ballbar")
@click.argument("ballbar_path", metavar="BALLBAR.csv", type=click.Path(dir_okay=False))
@click.option("--joints", "log_path", type=click.Path(dir_okay=False), required=True,
              help="The controller's joint log: time_s,q1..qN (s on its own clock, deg).")
@click.option("--robot", "robot_name", required=True,
              help="The nominal robot: a preset name or a robot TOML file (its tool point "
              "is the tool ball).")
@click.option("--out", "out_path", type=click.Path(dir_okay=False), required=True,
              help="The circle CSV to write (time_s, angle_deg, deviation_mm, q1..qN).")
@click.option("--record", "record_path", type=click.Path(dir_okay=False), default=None,
              help="Where to write the record of what was done (default: OUT with the "
              "suffix .import.json).")
@click.option("--samples", type=int, default=0, show_default=True,
              help="Readings written, evenly decimated (0 keeps every ball-bar sample).")
@click.option("--arc", "arc_deg", type=float, default=360.0, show_default=True,
              help="Bar angle kept, deg: the centre of the sweep between the feed moves.")
@click.option("--force", is_flag=True, help="Replace existing output files.")
@click.option("--json", "as_json", is_flag=True, help="Print the record as JSON.")
@click.option("--quiet", is_flag=True, help="Print only errors (and --json).")
def ballbar(ballbar_path: str, log_path: str, robot_name: str, out_path: str,
            record_path: str | None, samples: int, arc_deg: float, force: bool, as_json: bool,
            quiet: bool) -> None:
    """Synchronise a ball-bar time series with a joint log and write a circle CSV.

    BALLBAR.csv: '# centre_mm: x, y, z' and '# nominal_length_mm: L' lines (optional
    name, plane, direction), then time_s,deviation_mm over the whole test: rest, radial
    feed-in (~1.5 mm), arcs, feed-out, rest. The clock offset and drift between the two
    recorders are found from the feed moves (coarse crossing times, then a least-squares
    fit of each move's shape), the joints are resampled at the bar's samples, and the
    feed moves and overshoot arcs are cut.

    \b
    Example:
      dbbcal import ballbar raw/P01-ccw.ballbar.csv --joints raw/P01-ccw.joints.csv \\
          --robot epson-c4-a901 --out P01-ccw.csv
    """
    if samples < 0 or 0 < samples < 8 or samples > MAX_SAMPLES:
        raise InputError(f"--samples {samples}: give 0 (all) or 8 to {MAX_SAMPLES:,}.")
    plausible("--arc", arc_deg, 0, 360, "deg")
    out = Path(out_path)
    rec_path = Path(record_path) if record_path else out.with_suffix(".import.json")
    check_paths({"ballbar_path": ballbar_path, "log_path": log_path, "robot_name": robot_name},
                {"out_path": out, "record_path": rec_path})
    check_writable(out, force)
    check_writable(rec_path, force)
    data, record = import_ballbar_files(ballbar_path, log_path, robot_name, out,
                                        arc_deg=arc_deg, samples=samples)
    warnings = record["warnings"]
    write_circle_csv(out, data, force=force)
    atomic_write_text(rec_path, json_text(record, indent=2) + "\n", force=force)
    for w in warnings:
        click.echo(f"dbbcal: warning: {w}", err=True)
    if as_json:
        click.echo(json_text(record, indent=2))
    elif not quiet:
        ck = record["clock"]
        click.echo(f"wrote {out} ({data.n_samples} samples, {record['cut']['direction']}) and "
                   f"{rec_path}: clock offset {ck['offset_s']:+.6f} s, drift "
                   f"{ck['drift_ppm']:+.2f} ppm (log {record['joint_log']['rate_hz']:.4g} Hz, "
                   f"ball bar {record['ballbar']['rate_hz']:.4g} Hz)")
