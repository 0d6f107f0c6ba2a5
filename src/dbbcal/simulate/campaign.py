"""Virtual campaigns: the sub-plane grid measured on the virtual cell, written as files.

:func:`write_virtual_campaign` runs the "before" measurements of
:func:`~dbbcal.simulate.experiment.run_experiment`'s set-up on the virtual robot and
writes them with :func:`dbbcal.campaign.write_campaign`: a campaign TOML plus
one circle CSV per plane and direction (``angle_deg, deviation_mm, time_s, q1..qN`` in
degrees, as a controller logs its joints) and the interferometer lines' CSVs, so a
simulated campaign goes down the same path (``dbbcal calibrate``) as a real one. The
truth is written beside it (``true_robot.toml``, ``truth.json``) for checking, and says
so; ``truth.json`` also keeps the whole cell (effects, instrument, seed, the actual
centre balls), so ``dbbcal simulate measure --robot-from`` can measure on it again.

:func:`check_reachable` checks every circle of a grid before anything is measured and
names the circle that cannot be reached and why.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np

import dbbcal
from dbbcal.campaign import LineTest, write_campaign
from dbbcal.errors import InputError, UnreachableError
from dbbcal.fileio import atomic_write_text, json_text, prepare_output_dir
from dbbcal.metrology.ballbar import DbbInstrument
from dbbcal.metrology.timeseries_io import write_ballbar_series, write_joint_log
from dbbcal.simulate.closed_loop import cell_record
from dbbcal.simulate.effects import default_effects
from dbbcal.simulate.experiment import ExperimentConfig, build_campaign
from dbbcal.simulate.geometric import draw_geometric_errors
from dbbcal.simulate.instruments import (
    joint_commands,
    line_targets,
    measure_circle,
    measure_line,
    place_centre_ball,
)
from dbbcal.simulate.motion import CircleMotion, circle_knots_batch
from dbbcal.simulate.raw_record import measure_circle_raw
from dbbcal.simulate.robot import VirtualRobot

__all__ = ["check_reachable", "write_virtual_campaign"]


def check_reachable(model, centres_mm, names, bar_length_mm: float,
                    tool_rpy_deg=(180.0, 0.0, 0.0)) -> list:
    """Nominal joint knots of every circle; raises InputError naming the first circle
    that is out of reach or meets a joint limit (and why)."""
    try:
        return circle_knots_batch(model, np.asarray(centres_mm, float), bar_length_mm,
                                  tool_rpy_deg, names=list(names))
    except UnreachableError as exc:
        raise InputError(str(exc)) from None


def write_virtual_campaign(
    out_dir: str | os.PathLike,
    config: ExperimentConfig | None = None,
    *,
    samples: int = 360,
    force: bool = False,
    progress: Callable[[str, int, int], None] | None = None,
    raw=None,
) -> Path:
    """Measure the grid of ``config`` on the virtual cell and write a campaign folder.

    Parameters
    ----------
    out_dir:
        Output folder (refused if it exists and is not empty, unless ``force``).
    config:
        The cell and the grid (:class:`~dbbcal.simulate.experiment.ExperimentConfig`).
    samples:
        Readings per circle written to the CSVs (the 1 kHz record decimated evenly; 0
        keeps every sample).
    progress:
        ``progress(label, done, total)`` after each plane.
    raw:
        A :class:`~dbbcal.simulate.raw_record.RawClock` to also write the raw records
        of every circle (``raw/NAME.ballbar.csv``: the bar's whole 1 kHz time series;
        ``raw/NAME.joints.csv``: the controller's joint log on its own clock and rate);
        the circles are then measured with the ball-bar feed-in/feed-out moves, and the
        merged CSVs hold the same readings.

    Returns
    -------
    Path
        The campaign TOML (``out_dir/campaign.toml``).
    """
    cfg = replace(config) if config is not None else ExperimentConfig()
    out = prepare_output_dir(out_dir, force)
    nominal = dbbcal.load_robot(cfg.robot)
    centres, names = cfg.resolved_centres()
    L = float(cfg.bar_length_mm)
    knots = check_reachable(nominal, centres, names, L, cfg.tool_rpy_deg)
    rng_err = np.random.default_rng([cfg.seed, 1])
    rng_setup = np.random.default_rng([cfg.seed, 2])
    rng_noise = np.random.default_rng([cfg.seed, 3]) if cfg.reading_noise else None
    errors = dict(cfg.errors) if cfg.errors is not None else draw_geometric_errors(
        nominal, cfg.length_error_mm, np.radians(cfg.angle_error_deg), rng_err,
        distribution=cfg.distribution)
    effects = cfg.effects or default_effects()
    robot = VirtualRobot(nominal, errors, effects, seed=cfg.seed)
    inst = cfg.instrument or DbbInstrument()
    total = centres.shape[0] + (1 if cfg.interferometer else 0)
    runs, balls, records = _measure_circles(robot, nominal, cfg, centres, names, knots, inst,
                                            rng_setup, rng_noise, raw, progress, total)
    campaign = build_campaign(runs, nominal, L, cfg.robot, samples, cfg.tool_rpy_deg)
    campaign = replace(campaign, name=f"virtual cell, seed {cfg.seed}")
    lines = []
    if cfg.interferometer:
        lines = _measure_lines(robot, nominal, cfg, centres, knots)
        if progress is not None:
            progress("interferometer", total, total)
    campaign = replace(campaign, lines=lines)
    toml = write_campaign(out / "campaign.toml", campaign, force=True)
    if records:
        _write_raw_records(out / "raw", records)
    robot.true.to_toml(out / "true_robot.toml", force=True)
    truth = _truth_record(cfg, errors, effects, balls, inst, samples, raw)
    atomic_write_text(out / "truth.json", json_text(truth, indent=2) + "\n", force=True)
    return toml


def _measure_circles(robot, nominal, cfg, centres, names, knots, inst, rng_setup, rng_noise,
                     raw, progress, total):
    """Place each plane's centre ball and measure its circle CCW then CW.

    ``centres`` (N, 3) mm with their ``names`` and nominal ``knots``; the centre balls draw
    from ``rng_setup``, the readings from ``rng_noise`` (None: no reading noise), in plane
    order. Returns (``[(name, centre, {"ccw": .., "cw": ..})]``, ``{name: true ball (3,)
    mm}``, ``{"NAME-dir": raw record}`` (empty unless ``raw``)).
    """
    L = float(cfg.bar_length_mm)
    runs = []
    balls = {}
    records = {}
    for k, (c, nm) in enumerate(zip(centres, names, strict=True)):
        qt = joint_commands(nominal, c[None], cfg.tool_rpy_deg, knots[k].q[0],
                            what=f"centre of {nm}")[0]
        ball = place_centre_ball(robot, qt, cfg.setup_sigma_mm, rng_setup)
        balls[nm] = ball
        by_dir = {}
        for d in ("ccw", "cw"):
            mo = CircleMotion(tuple(c), L, d, cfg.feed_mm_s, tool_rpy_deg=tuple(cfg.tool_rpy_deg))
            if raw is None:
                by_dir[d] = measure_circle(robot, knots[k], mo, ball, inst, rng_noise,
                                           name=f"{nm}-{d}", log_joints=cfg.log_joints)
            else:
                by_dir[d], records[f"{nm}-{d}"] = measure_circle_raw(
                    robot, knots[k], mo, ball, raw, inst, rng_noise, name=f"{nm}-{d}",
                    log_joints=cfg.log_joints)
        runs.append((nm, c, by_dir))
        if progress is not None:
            progress(nm, k + 1, total)
    return runs, balls, records


def _measure_lines(robot, nominal, cfg, centres, knots) -> list:
    """The interferometer's X and Y lines (:class:`LineTest`) through the line origin
    (``cfg.line_origin_mm``, default the middle of the ``centres`` (N, 3) mm), the joints
    seeded at the nearest circle's first knot."""
    origin = np.asarray(cfg.line_origin_mm if cfg.line_origin_mm is not None else
                        [0.5 * (centres[:, 0].min() + centres[:, 0].max()),
                         0.5 * (centres[:, 1].min() + centres[:, 1].max()),
                         float(np.mean(centres[:, 2]))], dtype=float)
    seed_q = knots[int(np.argmin(np.linalg.norm(centres - origin, axis=1)))].q[0]
    offs = line_targets(cfg.line_half_range_mm, cfg.line_targets)
    lines = []
    for ax, u in (("X", [1.0, 0.0, 0.0]), ("Y", [0.0, 1.0, 0.0])):
        data = measure_line(robot, nominal, origin, ax.lower(), offs, runs=cfg.line_runs,
                            tool_rpy_deg=cfg.tool_rpy_deg, q_seed=seed_q,
                            name=f"{ax} line")
        lines.append(LineTest(name=ax, origin_mm=origin, direction=np.array(u), data=data,
                              tool_rpy_deg=np.asarray(cfg.tool_rpy_deg, float)))
    return lines


def _write_raw_records(raw_dir: Path, records: dict) -> None:
    """``NAME.ballbar.csv`` (the bar's time series) and ``NAME.joints.csv`` (the joint
    log) of every raw record, in ``raw_dir`` (created)."""
    raw_dir.mkdir(exist_ok=True)
    for nm, rec in records.items():
        write_ballbar_series(raw_dir / f"{nm}.ballbar.csv", rec.bar_time_s,
                             rec.deviation_mm, rec.meta, force=True)
        write_joint_log(raw_dir / f"{nm}.joints.csv", rec.log_time_s,
                        rec.log_joints_deg, force=True)


def _truth_record(cfg, errors, effects, balls, inst, samples, raw) -> dict:
    """The content of ``truth.json``: the geometric errors (mm, rad), the effects, the true
    centre balls (mm), the whole cell, and the raw records' clock (with ``raw``)."""
    truth = {
        "note": "The truth of this virtual campaign, for checking a calibration; a real "
                "campaign has no such file.",
        "seed": int(cfg.seed),
        "geometric_errors": {k: float(v) for k, v in errors.items()},
        "effects_on": effects.enabled_names(),
        "centre_ball_true_mm": {k: [float(x) for x in v] for k, v in balls.items()},
        "feed_mm_s": float(cfg.feed_mm_s),
        "samples_per_circle": int(samples),
        "log_joints": cfg.log_joints,
        "cell": cell_record(effects, inst, setup_sigma_mm=cfg.setup_sigma_mm,
                            feed_mm_s=cfg.feed_mm_s, log_joints=cfg.log_joints,
                            tool_rpy_deg=cfg.tool_rpy_deg, reading_noise=cfg.reading_noise),
    }
    if raw is not None:
        truth["raw_records"] = {
            "clock": "t_ballbar = offset_s + (1 + drift_ppm * 1e-6) * t_log",
            "offset_s": raw.offset_s, "drift_ppm": raw.drift_ppm,
            "log_rate_hz": raw.log_rate_hz, "ballbar_rate_hz": 1000.0,
            "feed_in_mm": raw.feed_in_mm, "dwell_s": raw.dwell_s}
    return truth
