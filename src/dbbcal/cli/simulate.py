"""``dbbcal simulate``: virtual-cell tools (``simulate campaign`` writes a campaign folder)."""

from __future__ import annotations

import click

from dbbcal.errors import InputError


def _plane_indices(text: str | None, count: int, option: str = "--planes"
                   ) -> list[int] | None:
    """Parse a plane list ("1-6,9,12": 1-based, ranges allowed) into 0-based indices."""
    if not text:
        return None
    out: list[int] = []
    for part in text.split(","):
        part = part.strip()
        try:
            if "-" in part:
                lo, hi = (int(x) for x in part.split("-", 1))
                out += list(range(lo, hi + 1))
            else:
                out.append(int(part))
        except ValueError:
            raise InputError(f"{option}: {part!r} is not a plane number or a range like 1-6; "
                             f"give numbers 1..{count} separated by commas.") from None
    bad = [i for i in out if not 1 <= i <= count]
    if bad:
        raise InputError(f"{option}: {bad} outside 1..{count} (Table 4 has {count} planes).")
    return sorted({i - 1 for i in out})


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
def simulate() -> None:
    """The virtual robot cell.

    \b
    Example:
      dbbcal simulate campaign --out virtual-campaign --seed 1
    """


@simulate.command("campaign")
@click.option("--out", "out_dir", type=click.Path(file_okay=False), required=True,
              help="Output folder for campaign.toml and its CSVs.")
@click.option("--seed", type=int, default=0, show_default=True,
              help="Seeds the robot's errors, the set-ups and the noise.")
@click.option("--planes", default=None,
              help="Table 4 planes to measure, 1-based, e.g. '1-6,9' (default all 30).")
@click.option("--samples", type=int, default=360, show_default=True,
              help="Readings per circle written (the 1 kHz record decimated; 0 keeps all).")
@click.option("--feed", "feed_mm_s", type=float, default=100.0, show_default=True,
              help="Feed rate of the circles, mm/s.")
@click.option("--no-lines", is_flag=True, help="Do not write the interferometer lines.")
@click.option("--design", "design_dir", type=click.Path(), default=None,
              help="Run a designed campaign (a `dbbcal design` folder) instead of the "
                   "Table 4 grid: its set-ups, circles and joint programs.")
@click.option("--force", is_flag=True, help="Write into an existing non-empty folder.")
@click.option("--quiet", is_flag=True, help="No progress bar.")
def campaign(out_dir: str, seed: int, planes: str | None, samples: int, feed_mm_s: float,
             no_lines: bool, design_dir: str | None, force: bool, quiet: bool) -> None:
    """Measure the Table 4 grid on the virtual cell and write a campaign folder.

    The folder holds campaign.toml, one circle CSV per plane and direction
    (angle_deg, deviation_mm, time_s, q1..q6 in degrees), the interferometer lines X.csv
    and Y.csv, and the truth for checking (true_robot.toml, truth.json). Calibrate it
    as a real campaign: dbbcal calibrate OUT/campaign.toml --out cal.

    With --design DIR the virtual cell runs that designed campaign instead: each
    set-up's centre ball is placed once, every circle follows its joint program at
    --feed, and the folder holds the plan's set-ups, planes, arcs and programs with the
    measured CSVs (--samples then counts readings per full turn).

    \b
    Examples:
      dbbcal simulate campaign --out virtual-campaign --seed 1 --planes 1-6
      dbbcal simulate campaign --design plan --out measured --seed 1
    """
    from dbbcal.calibration.paper import PAPER_CENTRES_MM
    from dbbcal.simulate.campaign import write_virtual_campaign
    from dbbcal.simulate.experiment import ExperimentConfig
    from dbbcal.simulate.progress import progress_callback

    if samples < 0 or 0 < samples < 8:
        raise InputError(f"--samples {samples}: give 0 (all) or at least 8 readings per circle.")
    if not 0 < feed_mm_s <= 2000:
        raise InputError(f"--feed {feed_mm_s:g}: give a feed rate in (0, 2000] mm/s.")
    if design_dir is not None:
        from dbbcal.simulate.designed import DesignedCellConfig, write_measured_campaign

        if planes is not None:
            raise InputError("--planes selects Table 4 planes; it does not go with --design.")
        cfg = DesignedCellConfig(seed=seed, feed_mm_s=feed_mm_s,
                                 readings_per_deg=(samples or 1000 * 360) / 360.0)
        toml = write_measured_campaign(design_dir, out_dir, cfg, force=force)
        if not quiet:
            click.echo(f"wrote {toml} (designed campaign {design_dir} on the virtual cell, "
                       f"seed {seed})")
        return
    idx = _plane_indices(planes, PAPER_CENTRES_MM.shape[0])
    names = [f"P{k + 1:02d}" for k in range(PAPER_CENTRES_MM.shape[0])]
    if idx is not None:
        cfg = ExperimentConfig(seed=seed, centres_mm=PAPER_CENTRES_MM[idx],
                               names=[names[i] for i in idx], interferometer=not no_lines,
                               feed_mm_s=feed_mm_s)
    else:
        cfg = ExperimentConfig(seed=seed, interferometer=not no_lines, feed_mm_s=feed_mm_s)
    with progress_callback("measuring", quiet) as cb:
        toml = write_virtual_campaign(out_dir, cfg, samples=samples, force=force, progress=cb)
    if not quiet:
        click.echo(f"wrote {toml} (virtual cell, seed {seed})")
