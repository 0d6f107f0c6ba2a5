"""``dbbcal simulate``: virtual-cell tools (``simulate campaign`` writes a campaign folder)."""

from __future__ import annotations

import json

import click

from dbbcal.campaign.paper_campaign import PAPER_CENTRES_MM
from dbbcal.cli.common import (
    FEED_WHY,
    MAX_FEED_MM_S,
    MAX_SAMPLES,
    check_paths,
    guard_paths,
    plane_indices,
    plausible,
    progress_reporter,
)
from dbbcal.compensation.calibrated_robot import read_calibrated
from dbbcal.compensation.joint_correction import read_program_csv
from dbbcal.errors import InputError
from dbbcal.fileio import check_writable
from dbbcal.metrology.iso9283 import write_iso9283_csv
from dbbcal.run_folder import open_run_folder
from dbbcal.simulate.campaign import write_virtual_campaign
from dbbcal.simulate.closed_loop import load_virtual_cell, measure_circles_after, measure_program
from dbbcal.simulate.designed import DesignedCellConfig, write_measured_campaign
from dbbcal.simulate.experiment import ExperimentConfig
from dbbcal.simulate.poses import PoseCellConfig, add_virtual_pose_set, write_virtual_pose_campaign
from dbbcal.simulate.raw_record import RawClock


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
def simulate() -> None:
    """The virtual robot cell.

    \b
    Example:
      dbbcal simulate campaign --out virtual-campaign --seed 1
    """


def _check_campaign_numbers(samples, feed_mm_s: float, clock_offset_s: float,
                            clock_drift_ppm: float, log_rate_hz: float) -> None:
    """Bad input (exit 2) for implausible --samples, --feed and raw-record clock options."""
    _check_samples(samples)
    plausible("--feed", feed_mm_s, 0, MAX_FEED_MM_S, "mm/s", why=FEED_WHY)
    plausible("--clock-offset", clock_offset_s, -3600, 3600, "s", lo_open=False,
              why="the two recorders are started by hand, within an hour")
    plausible("--clock-drift-ppm", clock_drift_ppm, -1e4, 1e4, "ppm", lo_open=False,
              why="quartz clocks drift by tens of ppm")
    plausible("--log-rate", log_rate_hz, 0, 1000, "Hz",
              why="the joint log samples the 1 kHz motion")


def _designed_campaign(design_dir: str, planes: str | None, out_dir: str, seed: int,
                       feed_mm_s: float, samples, force: bool, quiet: bool) -> None:
    """``dbbcal simulate campaign --design DIR``: the designed campaign measured on the
    virtual cell."""

    if planes is not None:
        raise InputError("--planes selects Table 4 planes; it does not go with --design.")
    cfg = DesignedCellConfig(seed=seed, feed_mm_s=feed_mm_s,
                             readings_per_deg=(samples or 1000 * 360) / 360.0)
    run = open_run_folder(out_dir, force, "simulate campaign")
    toml = run.final(write_measured_campaign(design_dir, run.path, cfg, force=True))
    run.commit()
    if not quiet:
        click.echo(f"wrote {toml} (designed campaign {design_dir} on the virtual cell, "
                   f"seed {seed})")


def _paper_cell_config(idx, names: list[str], seed: int, interferometer: bool,
                       feed_mm_s: float, log_joints: str):
    """The virtual cell's config of the Table 4 grid (the planes ``idx``; all: None)."""

    if idx is not None:
        return ExperimentConfig(seed=seed, centres_mm=PAPER_CENTRES_MM[idx],
                                names=[names[i] for i in idx], interferometer=interferometer,
                                feed_mm_s=feed_mm_s, log_joints=log_joints)
    return ExperimentConfig(seed=seed, interferometer=interferometer, feed_mm_s=feed_mm_s,
                            log_joints=log_joints)


@simulate.command("campaign")
@click.option("--out", "out_dir", type=click.Path(file_okay=False), required=True,
              help="Output folder for campaign.toml and its CSVs.")
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True,
              help="Seeds the robot's errors, the set-ups and the noise.")
@click.option("--planes", default=None,
              help="Table 4 planes to measure, 1-based, e.g. '1-6,9' (default all 30).")
@click.option("--samples", type=int, default=360, show_default=True,
              help="Readings per circle written (the 1 kHz record decimated; 0 keeps all).")
@click.option("--feed", "feed_mm_s", type=float, default=100.0, show_default=True,
              help="Feed rate of the circles, mm/s.")
@click.option("--no-lines", is_flag=True, help="Do not write the interferometer lines.")
@click.option("--log-joints", type=click.Choice(["command", "motor"]), default="command",
              show_default=True, help="Joint angles the controller logs: the commands, or "
              "the motor (encoder) positions after the servo lag.")
@click.option("--raw", is_flag=True, help="Also write each circle's raw records (raw/NAME."
              "ballbar.csv: the bar's 1 kHz time series; raw/NAME.joints.csv: the joint log "
              "on the controller's clock), measured with the ball-bar feed-in/feed-out moves.")
@click.option("--clock-offset", "clock_offset_s", type=float, default=-0.3127,
              show_default=True, help="With --raw: t_ballbar = offset + (1 + drift) t_log, s.")
@click.option("--clock-drift-ppm", type=float, default=40.0, show_default=True,
              help="With --raw: the controller clock's drift, ppm.")
@click.option("--log-rate", "log_rate_hz", type=float, default=250.0, show_default=True,
              help="With --raw: the joint log's rate, Hz.")
@click.option("--design", "design_dir", type=click.Path(), default=None,
              help="Run a designed campaign (a `dbbcal design` folder) instead of the "
                   "Table 4 grid: its set-ups, circles and joint programs.")
@click.option("--kind", type=click.Choice(["circles", "poses"]), default="circles",
              show_default=True, help="circles: the ball-bar grid (and interferometer lines); "
              "poses: a laser tracker (or --instrument) measuring tool points at random "
              "static poses.")
@click.option("--poses", "n_poses", type=click.IntRange(1, 100_000), default=40,
              show_default=True,
              help="With --kind poses: poses measured (three reflectors each).")
@click.option("--frame", type=click.Choice(["instrument", "base"]), default="instrument",
              show_default=True, help="With --kind poses: positions in the instrument's "
              "frame (its placement is fitted) or in the robot base frame.")
@click.option("--instrument", type=click.Choice(["laser-tracker", "cmm", "optical"]),
              default="laser-tracker", show_default=True,
              help="With --kind poses: the instrument kind (its default noise).")
@click.option("--stations", type=click.IntRange(1, 100), default=1, show_default=True,
              help="With --kind poses and --frame instrument: instrument placements.")
@click.option("--with-poses", "with_poses", type=click.IntRange(1, 100_000), default=None,
              help="Circle campaigns: also measure this many poses of the same robot with a "
              "laser tracker (--frame, --instrument, --stations): a mixed campaign.")
@click.option("--force", is_flag=True,
              help="Replace an earlier run of this verb in --out (only the files its "
              "manifest lists).")
@click.option("--json", "as_json", is_flag=True, help="Print what was written as JSON.")
@click.option("--quiet", is_flag=True, help="No progress bar.")
@guard_paths(inputs=("design_dir",), outputs=("out_dir",), folders=("out_dir",))
def campaign(out_dir: str, seed: int, planes: str | None, samples: int, feed_mm_s: float,
             no_lines: bool, log_joints: str, raw: bool, clock_offset_s: float,
             clock_drift_ppm: float, log_rate_hz: float, design_dir: str | None, kind: str,
             n_poses: int, frame: str, instrument: str, stations: int,
             with_poses: int | None, force: bool, quiet: bool,
             as_json: bool = False) -> None:
    """Measure the Table 4 grid on the virtual cell and write a campaign folder.

    The folder holds campaign.toml, one circle CSV per plane and direction
    (angle_deg, deviation_mm, time_s, q1..q6 in degrees), the interferometer lines X.csv
    and Y.csv, and the truth for checking (true_robot.toml, truth.json). Calibrate it
    as a real campaign: dbbcal calibrate OUT/campaign.toml --out cal.

    With --kind poses the folder holds a pose campaign instead: campaign.toml with a
    [[poses]] table and [tool_points] (three reflectors on a nest), tracker.csv
    (q1..q6 deg, x_mm, y_mm, z_mm, point, pose, station, time_s) and the truth
    (true_robot.toml; truth.json with the true points and station placements).

    With --design DIR the virtual cell runs that designed campaign instead: each
    set-up's centre ball is placed once, every circle follows its joint program at
    --feed, and the folder holds the plan's set-ups, planes, arcs and programs with the
    measured CSVs (--samples then counts readings per full turn).

    \b
    Examples:
      dbbcal simulate campaign --out virtual-campaign --seed 1 --planes 1-6
      dbbcal simulate campaign --design plan --out measured --seed 1
      dbbcal simulate campaign --kind poses --out tracker-campaign --seed 1
    """
    _check_campaign_numbers(samples, feed_mm_s, clock_offset_s, clock_drift_ppm, log_rate_hz)
    if kind == "poses":
        _pose_campaign(out_dir, seed, n_poses, frame, instrument, stations, force, quiet,
                       as_json, {"--planes": planes, "--design": design_dir,
                                 "--raw": raw or None, "--with-poses": with_poses})
        return
    if with_poses is not None and design_dir is not None:
        raise InputError("--with-poses goes with the Table 4 grid, not with --design.")
    if stations > 1 and frame != "instrument":
        raise InputError("--stations needs --frame instrument (a station is an instrument "
                         "placement).")
    if design_dir is not None:
        _designed_campaign(design_dir, planes, out_dir, seed, feed_mm_s, samples, force, quiet)
        return
    clock = None
    if raw:
        clock = RawClock(offset_s=clock_offset_s, drift_ppm=clock_drift_ppm,
                         log_rate_hz=log_rate_hz)
    idx = plane_indices(planes, PAPER_CENTRES_MM.shape[0])
    run = open_run_folder(out_dir, force, "simulate campaign")
    names = [f"P{k + 1:02d}" for k in range(PAPER_CENTRES_MM.shape[0])]
    cfg = _paper_cell_config(idx, names, seed, not no_lines, feed_mm_s, log_joints)
    with progress_reporter(quiet or as_json, "measuring") as cb:
        toml = write_virtual_campaign(run.path, cfg, samples=samples, force=True, progress=cb,
                                      raw=clock)
    if with_poses is not None:
        add_virtual_pose_set(run.path, PoseCellConfig(
            seed=seed, n_poses=with_poses, frame=frame, instrument=instrument,
            stations=stations))
    toml = run.final(toml)
    run.commit()
    if as_json:
        n = 2 * (len(idx) if idx is not None else PAPER_CENTRES_MM.shape[0])
        click.echo(json.dumps({"campaign": str(toml), "circles": n, "lines": not no_lines,
                               "raw_records": raw, "seed": seed, "simulated": True,
                               "poses": with_poses or 0}, indent=2))
    elif not quiet:
        click.echo(f"wrote {toml} (virtual cell, seed {seed}; the robot is simulated, "
                   f"its truth is in {toml.parent / 'truth.json'})")


def _pose_campaign(out_dir: str, seed: int, n_poses: int, frame: str, instrument: str,
                   stations: int, force: bool, quiet: bool, as_json: bool,
                   circle_only: dict) -> None:
    """``simulate campaign --kind poses``: a virtual pose campaign folder."""
    given = [k for k, v in circle_only.items() if v is not None]
    if given:
        raise InputError(f"{', '.join(given)} belong to the circle campaigns; they do not go "
                         "with --kind poses.")
    if stations > 1 and frame != "instrument":
        raise InputError("--stations needs --frame instrument (a station is an instrument "
                         "placement).")
    cfg = PoseCellConfig(seed=seed, n_poses=n_poses, frame=frame, instrument=instrument,
                         stations=stations)
    run = open_run_folder(out_dir, force, "simulate campaign")
    toml = run.final(write_virtual_pose_campaign(run.path, cfg, force=True))
    run.commit()
    if as_json:
        click.echo(json.dumps({"campaign": str(toml), "kind": "poses", "poses": n_poses,
                               "frame": frame, "instrument": instrument,
                               "stations": stations, "seed": seed, "simulated": True},
                              indent=2))
    elif not quiet:
        click.echo(f"wrote {toml} (virtual cell, {n_poses} poses by a {instrument}, seed "
                   f"{seed}; its truth is in {toml.parent / 'truth.json'})")


def _check_samples(samples: int) -> None:
    if samples < 0 or 0 < samples < 8 or samples > MAX_SAMPLES:
        raise InputError(f"--samples {samples}: give 0 (all) or 8 to {MAX_SAMPLES:,} readings "
                         "per circle.")


@simulate.command("measure")
@click.option("--robot-from", "folder", type=click.Path(file_okay=False, exists=True),
              required=True, help="A campaign folder written by `dbbcal simulate campaign`: "
              "the virtual robot, its effects and its centre balls.")
@click.option("--out", "out_path", type=click.Path(), required=True,
              help="Without --program: the 'after' campaign folder; with --program: the "
              "ISO 9283 pose CSV to write.")
@click.option("--model", "model_path", default=None,
              help="Circles: compensate the joint commands with this calibrated robot (e.g. "
              "cal/calibrated_robot.toml); without it the nominal commands are run again.")
@click.option("--program", "program_path", type=click.Path(dir_okay=False), default=None,
              help="Measure this joint program (q1..qN deg, optional name) point to point "
              "instead of the circles, e.g. a program from `dbbcal compensate`.")
@click.option("--commanded-by", "commanded_by", default=None,
              help="With --program: the robot whose forward kinematics of the program is the "
              "commanded position (default the campaign's nominal robot; for a compensated "
              "program its calibrated robot).")
@click.option("--cycles", type=int, default=5, show_default=True,
              help="With --program: how many times the program is run.")
@click.option("--samples", type=int, default=360, show_default=True,
              help="Circles: readings per circle written (0 keeps the 1 kHz record).")
@click.option("--seed", type=int, default=None,
              help="Seeds the reading noise and repeatability draws (default the campaign's).")
@click.option("--force", is_flag=True, help="Replace an existing output.")
@click.option("--json", "as_json", is_flag=True, help="Print what was written as JSON.")
@click.option("--quiet", is_flag=True, help="No progress bar.")
def measure(folder: str, out_path: str, model_path: str | None, program_path: str | None,
            commanded_by: str | None, cycles: int, samples: int, seed: int | None,
            force: bool, as_json: bool, quiet: bool) -> None:
    """Measure again on the virtual robot that wrote a campaign (the closed loop).

    Without --program every circle (and interferometer line) of the campaign is measured
    again, with joint commands compensated by --model, into an 'after' campaign folder
    for `dbbcal verify OUT/campaign.toml --before FOLDER/campaign.toml`. With --program a
    joint program is run point to point --cycles times and every point measured by a
    tracker in the base frame: an ISO 9283 pose CSV for `dbbcal verify --iso9283`.

    \b
    Examples:
      dbbcal simulate measure --robot-from cell --model cal/calibrated_robot.toml --out after
      dbbcal simulate measure --robot-from cell --program weld_corrected.csv \\
          --commanded-by cal/calibrated_robot.toml --out weld_poses.csv
    """
    _check_samples(samples)
    plausible("--cycles", cycles, 1, 10_000, lo_open=False)
    inputs = {"folder": folder, "model_path": model_path, "program_path": program_path,
              "commanded_by": commanded_by}
    check_paths(inputs, {"out_path": out_path}, folders=() if program_path else ("out_path",))
    if program_path is not None:
        if model_path is not None:
            raise InputError("--model goes with the circles; a program is measured as it is "
                             "(compensate it first with `dbbcal compensate`)")

        check_writable(out_path, force)
        cell = load_virtual_cell(folder)
        prog = read_program_csv(program_path, n_joints=cell.campaign.robot.n_joints)
        ref = read_calibrated(commanded_by) if commanded_by else None
        data = measure_program(cell, prog, ref, cycles=cycles, seed=seed)

        write_iso9283_csv(out_path, data, force=force)
        info = {"out": str(out_path), "points": len(set(data.pose)), "cycles": cycles,
                "simulated": True}
    else:
        if commanded_by is not None:
            raise InputError("--commanded-by goes with --program")
        run = open_run_folder(out_path, force, "simulate measure")  # before the work
        cell = load_virtual_cell(folder)
        if not cell.campaign.circles and not cell.campaign.lines:
            raise InputError(f"{folder}: the campaign has no circles or lines to measure "
                             "again (a pose campaign); give --program FILE.csv to measure a "
                             "program on its virtual robot.")
        model = read_calibrated(model_path) if model_path else None
        if model is not None and not model.families:
            model = model.robot
        with progress_reporter(quiet or as_json, "measuring") as cb:
            toml = run.final(measure_circles_after(cell, run.path, model, samples=samples,
                                                   seed=seed, force=True, progress=cb))
        run.commit()
        info = {"out": str(toml), "circles": len(cell.campaign.circles),
                "lines": len(cell.campaign.lines), "compensated": model is not None,
                "simulated": True}
    if as_json:
        click.echo(json.dumps(info, indent=2))
    elif not quiet:
        click.echo(f"wrote {info['out']} (measured on the virtual robot of {folder})")
