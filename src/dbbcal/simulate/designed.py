"""A designed campaign on the virtual cell: run each circle's joint program, read the bar.

:func:`measure_plan` runs a plan (:func:`dbbcal.design.plan_folder.read_plan`) on a
:class:`~dbbcal.simulate.robot.VirtualRobot`:

1. **Set-up.** Per set-up the operator seats the tool cup on the centre ball with the
   robot at the pivot (nominal IK of the centre with the tool vertical, as the design
   assumes, or with the set-up's first tool orientation where vertical is out of reach;
   seeded by its program), so the ball sits where the *true* robot puts the
   tool ball there, plus a set-up error (:func:`~dbbcal.simulate.instruments.
   place_centre_ball`). Every circle of the set-up then runs about that one ball.
2. **Motion.** The controller follows the circle's joint program, interpolated in bar
   angle by a cubic spline (periodic for a full turn), at a constant feed on the data
   arc: for a full turn a ``lead_deg`` ramp before and after (wrapping round the
   circle), for a partial arc the first and last ``lead_deg`` of the programmed arc
   are the ramps and only the constant-feed part between them is recorded.
3. **Reading.** The DBB samples the distance at its rate; the controller logs the
   commanded joints (or the motor angles, ``log_joints``). The record is decimated to
   ``readings_per_deg`` readings per degree of arc.

:func:`write_measured_campaign` writes the result as a campaign folder (campaign TOML with
set-ups, planes, arcs and programs; circle CSVs; the programs; the truth files), which
``dbbcal calibrate`` reads like a real one.
"""

from __future__ import annotations

import json
import os
import shutil
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from scipy.interpolate import CubicSpline

from dbbcal.campaign import Campaign, CircleTest, write_campaign
from dbbcal.design.candidates import TEACH_RPY_DEG
from dbbcal.design.plan_folder import read_plan
from dbbcal.errors import InputError
from dbbcal.fileio import atomic_write_text, prepare_output_dir
from dbbcal.kinematics.circle_paths import bar_angle_rad, plane_frame, tool_poses
from dbbcal.kinematics.ik import solve_ik_detailed
from dbbcal.metrology.ballbar import DbbInstrument, dbb_readings
from dbbcal.metrology.circle_io import CircleData
from dbbcal.simulate.effects import default_effects
from dbbcal.simulate.experiment import DEFAULT_ANGLE_ERROR_DEG, DEFAULT_LENGTH_ERROR_MM
from dbbcal.simulate.geometric import draw_geometric_errors
from dbbcal.simulate.instruments import place_centre_ball
from dbbcal.simulate.robot import VirtualRobot

if TYPE_CHECKING:
    from dbbcal.simulate.robot import DriveChain

__all__ = ["DesignedCellConfig", "measure_plan", "virtual_robot_for", "write_measured_campaign"]


@dataclass
class DesignedCellConfig:
    """The virtual cell for a designed campaign (mm, deg, s); defaults as
    :class:`~dbbcal.simulate.experiment.ExperimentConfig`. ``effects`` may be any
    :class:`~dbbcal.simulate.robot.DriveChain`; ``bar_length_error_mm`` is the bar's
    true length minus its believed one (0: an exact bar; the independent-effects
    variant's :func:`~dbbcal.simulate.variant_cell.variant_cell_config` sets it)."""

    seed: int = 0
    feed_mm_s: float = 100.0
    lead_deg: float = 10.0
    readings_per_deg: float = 1.0
    setup_sigma_mm: float = 0.005
    log_joints: str = "command"
    errors: dict | None = None
    effects: DriveChain | None = None
    instrument: DbbInstrument | None = None
    reading_noise: bool = True
    bar_length_error_mm: float = 0.0


def _schedule(span_deg: float, full: bool, radius_mm: float, feed_mm_s: float,
              lead_deg: float, rate_hz: float):
    """Times (N,), progress along the program (deg, from the program's first angle) and
    the data-arc mask: constant feed on the data arc, constant-acceleration ramps."""
    w = np.degrees(feed_mm_s / radius_mm)                   # deg/s on the data arc
    data = span_deg if full else span_deg - 2.0 * lead_deg
    if data <= 0:
        raise InputError(f"an arc of {span_deg:g} deg is too short for two {lead_deg:g} deg "
                         "feed ramps.")
    t_acc = 2.0 * lead_deg / w
    t_const = data / w
    t = np.arange(int(np.floor((2 * t_acc + t_const) * rate_hz + 1e-9)) + 1) / rate_hz
    acc = w / t_acc
    s = np.where(t < t_acc, 0.5 * acc * t**2,
                 np.where(t < t_acc + t_const, lead_deg + w * (t - t_acc),
                          lead_deg + data + w * (t - t_acc - t_const)
                          - 0.5 * acc * (t - t_acc - t_const) ** 2))
    s = np.minimum(s, 2 * lead_deg + data)
    on = (t >= t_acc - 1e-12) & (t <= t_acc + t_const + 1e-12)
    return t, (s - lead_deg if full else s), on


def _joint_spline(pc):
    a = np.asarray(pc.angles_deg, float)
    sign = 1.0 if pc.geometry["direction"] == "ccw" else -1.0
    prog = sign * (a - a[0])                                   # progress, deg, increasing
    full = pc.geometry["span_deg"] is None or pc.geometry["span_deg"] >= 360.0 - 1e-9
    if full:
        step = prog[1] - prog[0]
        x = np.r_[prog, prog[-1] + step]
        q = np.vstack([pc.q, pc.q[:1]])
        sp = CubicSpline(x, q, axis=0, bc_type="periodic")
        return (lambda s: sp(np.mod(s, x[-1]))), full, float(x[-1])
    sp = CubicSpline(prog, pc.q, axis=0)
    return sp, full, float(prog[-1])


def measure_plan(robot, plan, cfg: DesignedCellConfig, rng_setup, rng_noise,
                 motor_joints: dict | None = None):
    """Run the planned circles on ``robot``: ``(circles [CircleTest], true balls {setup:
    (3,)})``. ``plan`` is the list of :class:`~dbbcal.design.plan_folder.PlannedCircle`
    (the geometry carries bar length, plane, arc, set-up); each circle's data are on its
    data arc, decimated to ``cfg.readings_per_deg``; ``data.xyz_mm`` holds the true tool-ball
    positions of the samples (for reference, and for other instruments: a campaign file
    keeps only the bar's readings). A ``motor_joints`` dict receives ``{circle name: (K, n)
    motor angles, rad}`` of the same samples (the encoder feedback, after the servo lag)."""
    inst = cfg.instrument or DbbInstrument()
    nominal = robot.nominal
    balls: dict[str, np.ndarray] = {}
    circles = []
    for pc in plan:
        g = pc.geometry
        setup = g["setup"] or g["name"]
        centre = np.asarray(g["centre_mm"], float)
        if setup not in balls:
            robot.start_setup()
            r = solve_ik_detailed(nominal, tool_poses(centre[None], np.radians(
                TEACH_RPY_DEG)), pc.q[:1], restarts=0)
            if not r.converged[0]:
                r = solve_ik_detailed(nominal, tool_poses(centre[None], np.radians(
                    g["tool_rpy_deg"])), pc.q[:1], restarts=0)
            if not r.converged[0]:
                raise InputError(f"circle {pc.name!r}: the pivot {centre.tolist()} cannot be "
                                 f"taught with its tool orientation ({r.reasons[0]}).")
            balls[setup] = place_centre_ball(robot, r.q[0], cfg.setup_sigma_mm, rng_setup)
        frame = g["frame"] if g["frame"] is not None else plane_frame(g["plane"])
        L = float(g["bar_length_mm"])
        spline, full, span = _joint_spline(pc)
        t, s, on = _schedule(span, full, L, cfg.feed_mm_s, cfg.lead_deg,
                             inst.sample_rate_hz)
        q_cmd = spline(s)
        resp = robot.respond(t, q_cmd)
        sel = np.flatnonzero(on)
        want = max(8, round(cfg.readings_per_deg * (span if full else span
                                                    - 2 * cfg.lead_deg)))
        if sel.size > want:
            sel = sel[np.unique(np.round(np.linspace(0, sel.size - 1, want,
                                                     endpoint=not full)).astype(int))]
        pos = resp.positions_mm[sel]
        ball = balls[setup]
        dev = dbb_readings(pos, ball, L + cfg.bar_length_error_mm, inst, rng_noise)
        ang = np.degrees(np.unwrap(bar_angle_rad(pos, ball, frame)))
        joints = resp.motor[sel] if cfg.log_joints == "motor" else q_cmd[sel]
        if motor_joints is not None:
            motor_joints[g["name"]] = resp.motor[sel]
        data = CircleData(angle_deg=ang, deviation_mm=dev, time_s=t[sel] - t[sel[0]],
                          joints_deg=np.degrees(joints), xyz_mm=pos,
                          source=f"<virtual {pc.name}>")
        circles.append(CircleTest(
            name=g["name"], centre_mm=centre, data=data, direction=g["direction"],
            tool_rpy_deg=g["tool_rpy_deg"], plane=g["plane"], frame=g["frame"], setup=setup,
            bar_length_mm=L, start_deg=g["start_deg"], span_deg=g["span_deg"],
            program_file=g["program_file"], data_file=f"{g['name']}.csv"))
    return circles, balls


def virtual_robot_for(nominal, cfg: DesignedCellConfig):
    """The virtual robot of ``cfg`` (errors drawn from its seed as the experiment does)
    and the seeded generators ``(robot, errors, rng_setup, rng_noise)``."""
    rng_err = np.random.default_rng([cfg.seed, 1])
    errors = dict(cfg.errors) if cfg.errors is not None else draw_geometric_errors(
        nominal, DEFAULT_LENGTH_ERROR_MM, np.radians(DEFAULT_ANGLE_ERROR_DEG), rng_err)
    effects = cfg.effects if cfg.effects is not None else default_effects()
    robot = VirtualRobot(nominal, errors, effects, seed=cfg.seed)
    rng_setup = np.random.default_rng([cfg.seed, 2])
    rng_noise = np.random.default_rng([cfg.seed, 3]) if cfg.reading_noise else None
    return robot, errors, rng_setup, rng_noise


def write_measured_campaign(design_dir: str | os.PathLike, out_dir: str | os.PathLike,
                            cfg: DesignedCellConfig | None = None, force: bool = False
                            ) -> Path:
    """Measure the plan of ``design_dir`` on the virtual cell and write a campaign folder:
    ``campaign.toml`` (the plan's set-ups and geometry with ``data``), the circle CSVs
    (``time_s, angle_deg, deviation_mm, q1..qN``), ``programs/`` (copied), and the truth
    (``true_robot.toml``, ``truth.json``). Returns the campaign TOML path."""
    cfg = cfg or DesignedCellConfig()
    nominal, ref, length, plan = read_plan(design_dir)
    out = prepare_output_dir(out_dir, force)
    robot, errors, rng_setup, rng_noise = virtual_robot_for(nominal, cfg)
    circles, balls = measure_plan(robot, plan, cfg, rng_setup, rng_noise)
    src_dir = Path(design_dir) if Path(design_dir).is_dir() else Path(design_dir).parent
    ref_out = ref
    if (src_dir / ref).is_file():
        shutil.copyfile(src_dir / ref, out / Path(ref).name)
        ref_out = Path(ref).name
    for pc in plan:
        dest = out / pc.geometry["program_file"]
        dest.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(src_dir / pc.geometry["program_file"], dest)
    # the files hold what a real cell gives: the bar's readings and the logged joints
    circles = [replace(c, data=replace(c.data, xyz_mm=None)) for c in circles]
    camp = Campaign(robot=nominal, bar_length_mm=length, circles=circles, robot_ref=ref_out,
                    name=f"designed campaign on the virtual cell, seed {cfg.seed}")
    toml = write_campaign(out / "campaign.toml", camp, force=True)
    robot.true.to_toml(out / "true_robot.toml", force=True)
    truth = {
        "note": "The truth of this virtual campaign, for checking a calibration; a real "
                "campaign has no such file.",
        "seed": int(cfg.seed),
        "design": str(design_dir),
        "geometric_errors": {k: float(v) for k, v in errors.items()},
        "effects_on": robot.effects.enabled_names(),
        "centre_ball_true_mm": {k: [float(x) for x in v] for k, v in balls.items()},
        "feed_mm_s": float(cfg.feed_mm_s),
        "readings_per_deg": float(cfg.readings_per_deg),
    }
    atomic_write_text(out / "truth.json", json.dumps(truth, indent=2) + "\n", force=True)
    return toml
