"""``dbbcal demo``: the paper's 30-plane experiment plus the interferometer on a virtual cell."""

from __future__ import annotations

import time

import click

from dbbcal.cli.common import (
    FEED_WHY,
    MAX_FEED_MM_S,
    force_option,
    json_option,
    out_option,
    plane_indices,
    plausible,
    progress_reporter,
    quiet_option,
    seed_option,
    timestamped,
)
from dbbcal.report.experiment_report import write_experiment_report
from dbbcal.run_folder import open_run_folder
from dbbcal.simulate.draws import seed_among_draws
from dbbcal.simulate.experiment import DEMO_OFFPLANE, ExperimentConfig, run_experiment
from dbbcal.simulate.outputs import write_experiment_data
from dbbcal.workflow.verdict import CHANGE_SIGN_NOTE, change_pct, format_change


def default_out() -> str:
    """A new folder name ``dbbcal-demo-YYYYmmdd-HHMMSS`` (local time)."""
    return timestamped("dbbcal-demo")


@click.command(context_settings={"help_option_names": ["-h", "--help"]})
@out_option("Output folder (default: a new dbbcal-demo-YYYYmmdd-HHMMSS).")
@seed_option("Seeds the virtual robot's errors, the set-ups and the noise.", non_negative=True)
@click.option("--feed", "feed_mm_s", type=float, default=100.0, show_default=True,
              help="Feed rate of the circles, mm/s (servo lag grows with it).")
@click.option("--fit-planes", default=None,
              help="Calibrate on these Table 4 planes only (1-based, e.g. '1-15'); the others "
                   "are reported as held out. Default: all 30, as the paper.")
@force_option()
@quiet_option("No progress bar and no summary.")
@json_option("Print results.json to stdout.")
def demo(out_dir: str | None, seed: int, feed_mm_s: float, fit_planes: str | None, force: bool,
         quiet: bool, as_json: bool) -> None:
    """Run the paper's experiment end to end on the virtual cell.

    Measures the 30 sub-planes of Table 4 (150 mm bar, CCW and CW, 1 kHz), identifies
    the kinematic errors, compensates the joint commands, measures again, and verifies
    with a laser interferometer along X and Y and with circles 50 mm above and below the
    calibration plane (a held-out check). Writes results.json, the figures, the
    interferometer CSVs and report.html to --out.

    \b
    Examples:
      dbbcal demo --out demo-run --seed 0
      dbbcal demo --out holdout --fit-planes 1-15    # planes 16-30 held out
    """
    fit = plane_indices(fit_planes, 30, "--fit-planes")
    plausible("--feed", feed_mm_s, 0, MAX_FEED_MM_S, "mm/s", why=FEED_WHY)
    run = open_run_folder(out_dir or default_out(), force, "demo")
    out = run.target
    t0 = time.perf_counter()
    cfg = ExperimentConfig(seed=seed, calibrate_on=fit, feed_mm_s=feed_mm_s, **DEMO_OFFPLANE)
    with progress_reporter(quiet, "virtual experiment") as cb:
        result = run_experiment(cfg, progress=cb)
    paths, payload = write_experiment_data(result, run.path)
    paths.update(write_experiment_report(result, run.path,
                                         seed_among_draws=payload["seed_among_draws"],
                                         warnings=payload["warnings"]))
    run.commit()
    paths = {k: run.final(v) for k, v in paths.items()}
    elapsed = time.perf_counter() - t0
    if as_json:
        click.echo(paths["results"].read_text(encoding="utf-8"), nl=False)
    if not quiet:
        lines = _summary_lines(result, seed)
        lines.append(CHANGE_SIGN_NOTE)
        lines += [f"warning: {w}" for w in payload["warnings"]]
        n_png = sum(1 for p in paths.values() if p.suffix == ".png")
        lines.append(f"wrote {out}/results.json, report.html, {n_png} figures and the "
                     f"interferometer CSVs in {elapsed:.1f} s")
        lines.append(f"open {out}/report.html; the robot is simulated (the virtual cell, "
                     f"seed {seed})")
        click.echo("\n".join(lines), err=as_json)


def _summary_lines(result, seed: int) -> list[str]:
    """The figures ``dbbcal demo`` prints: roundness before/after against the paper's, the
    seed among the draws, the interferometer axes and the held-out circles."""
    s = result.summary
    isum = result.interferometer_summary()

    def std_part(d: dict) -> str:
        return (f"std {d['re_std_before_mm']:.4f} -> {d['re_std_after_mm']:.4f} mm "
                f"({format_change(d['re_std_change_pct'])})")

    lines = [
        f"roundness error over {s['planes']} planes: mean {s['re_mean_before_mm']:.4f} -> "
        f"{s['re_mean_after_mm']:.4f} mm ({format_change(s['change_pct'])}), "
        f"{std_part(s)} (paper: mean 0.4637 -> 0.3644 mm, -21.4 %; std 0.0720 -> "
        "0.0656 mm, -8.9 %)",
        seed_among_draws(seed, s["improvement_pct"])["text"],
    ]
    for ax in ("x", "y"):
        if ax in isum:
            d = isum[ax]
            lines.append(
                f"interferometer {ax.upper()}: range {d['range_before_mm']:.4f} -> "
                f"{d['range_after_mm']:.4f} mm "
                f"({format_change(change_pct(d['range_before_mm'], d['range_after_mm']))})"
                f", std {d['std_before_mm']:.4f} -> {d['std_after_mm']:.4f} mm "
                f"({format_change(change_pct(d['std_before_mm'], d['std_after_mm']))})")
    held = result.held_out_summary()
    if held:
        lines.append(f"held out: {held['planes']} planes not used for the fit: mean "
                     f"{held['re_mean_before_mm']:.4f} -> {held['re_mean_after_mm']:.4f} mm "
                     f"({format_change(held['change_pct'])})")
    off = result.offplane_summary()
    if off:
        lines.append(f"held out: {off['planes']} circles 50 mm off the plane: mean "
                     f"{off['re_mean_before_mm']:.4f} -> {off['re_mean_after_mm']:.4f} mm "
                     f"({format_change(off['change_pct'])})")
    return lines
