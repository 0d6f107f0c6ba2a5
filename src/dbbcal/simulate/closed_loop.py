"""The closed loop on the virtual cell: measure again on the robot that wrote a campaign.

A virtual campaign folder (``dbbcal simulate campaign``) keeps in ``truth.json`` what a
new measurement on the same cell needs: the seed, the geometric errors, the
non-geometric effects (``cell.effects``, every parameter), the instrument, the feed,
what the controller logs, and the actual centre-ball position of every circle.
:func:`load_virtual_cell` rebuilds that cell; then

* :func:`measure_circles_after` runs every circle of the campaign again, with joint
  commands compensated by a calibrated model (the paper's Newton-Raphson step, about the
  centre re-taught with that model, as ``dbbcal demo`` does) or, without a model, the
  nominal commands again; and the interferometer lines if the campaign has them. It
  writes an "after" campaign folder with the same circle names, for ``dbbcal verify
  after/campaign.toml --before campaign.toml``.
* :func:`measure_program` moves the robot point to point through a joint program (as a
  controller runs it: the drives settle at every point) for a number of cycles and
  measures the tool ball as a laser tracker registered to the base frame would, giving
  the ISO 9283 pose CSV (``dbbcal verify --iso9283``).

The random parts of a re-measurement (reading noise, repeatability draws) come from
``seed`` (default: the campaign's seed), in streams of their own.
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from dbbcal.arguments import path_argument
from dbbcal.campaign import (
    Campaign,
    CircleTest,
    LineTest,
    read_campaign,
    write_campaign,
)
from dbbcal.compensation.family_correction import compensate_poses_with_families
from dbbcal.compensation.joint_correction import compensate_poses
from dbbcal.errors import ComputationError, InputError
from dbbcal.fileio import prepare_output_dir, read_json
from dbbcal.kinematics.circle_paths import circle_points, tool_poses
from dbbcal.metrology.ballbar import DbbInstrument
from dbbcal.metrology.iso9283 import Iso9283Data
from dbbcal.simulate import effects as E
from dbbcal.simulate.experiment import _decimate
from dbbcal.simulate.instruments import joint_commands, measure_circle, measure_line
from dbbcal.simulate.motion import CircleKnots, CircleMotion, circle_knots
from dbbcal.simulate.robot import VirtualRobot

__all__ = ["VirtualCell", "cell_record", "load_virtual_cell", "measure_circles_after",
           "measure_program"]


def cell_record(effects, instrument, *, setup_sigma_mm: float, feed_mm_s: float,
                log_joints: str, tool_rpy_deg, reading_noise: bool) -> dict:
    """The ``cell`` entry of truth.json (JSON-able): every parameter of the effects and the
    instrument, and how the circles were run."""
    return {"effects": dataclasses.asdict(effects),
            "instrument": dataclasses.asdict(instrument),
            "setup_sigma_mm": float(setup_sigma_mm), "feed_mm_s": float(feed_mm_s),
            "log_joints": log_joints, "tool_rpy_deg": [float(v) for v in tool_rpy_deg],
            "reading_noise": bool(reading_noise)}


def _tuples(v):
    return tuple(_tuples(x) for x in v) if isinstance(v, list) else v


def _effects_from(doc: dict | None, effects_on: list[str] | None):
    if doc is None:                 # folders written before the cell record: the defaults
        eff = E.default_effects()
        return eff.only(*effects_on) if effects_on is not None else eff
    kinds = {f.name: f.type for f in dataclasses.fields(E.NonGeometric)}
    parts = {}
    for name, values in _table(doc, "cell.effects").items():
        if name not in kinds:
            raise InputError(f"cell.effects: unknown effect {name!r} (known: "
                             f"{', '.join(kinds)})")
        cls = getattr(E, kinds[name]) if isinstance(kinds[name], str) else kinds[name]
        parts[name] = cls(**{k: _tuples(v) for k, v in
                             _table(values, f"cell.effects.{name}").items()})
    return E.NonGeometric(**parts)


def _table(v, where: str) -> dict:
    if not isinstance(v, dict):
        raise InputError(f"{where}: must be an object; got {type(v).__name__}")
    return v


def _finite(v, where: str) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not np.isfinite(v):
        raise InputError(f"{where}: must be a finite number; got {v!r:.40}")
    return float(v)


@dataclass
class VirtualCell:
    """A virtual cell rebuilt from a campaign folder (see the module docstring)."""

    folder: Path
    campaign: Campaign
    robot: VirtualRobot
    balls: dict[str, np.ndarray]
    instrument: DbbInstrument
    feed_mm_s: float
    log_joints: str
    seed: int
    reading_noise: bool = True


def load_virtual_cell(folder: str | os.PathLike) -> VirtualCell:
    """Rebuild the virtual cell of a campaign folder written by ``dbbcal simulate
    campaign`` (InputError naming what is missing for a folder of a real cell)."""
    f = path_argument(folder, "--robot-from")
    toml, truth_p = f / "campaign.toml", f / "truth.json"
    if not truth_p.exists():
        raise InputError(f"{f}: no truth.json; --robot-from needs a folder written by "
                         "`dbbcal simulate campaign` (a real cell's campaign has no virtual "
                         "robot to measure again).")
    truth = read_json(truth_p, "truth.json of a virtual campaign")
    camp = read_campaign(toml)
    try:
        return _cell(f, truth, camp)
    except InputError as exc:
        raise InputError(f"{truth_p}: {exc}; it is not the truth.json `dbbcal simulate "
                         "campaign` wrote: write the folder again.") from None
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        what = f"missing key {exc}" if isinstance(exc, KeyError) else str(exc)
        raise InputError(f"{truth_p}: not the truth.json of a virtual campaign ({what}); "
                         "write the folder again with `dbbcal simulate campaign`.") from None


def _cell(f: Path, truth, camp) -> VirtualCell:
    """The cell of a parsed truth.json (InputError, KeyError, TypeError, ValueError for a
    document of another structure)."""
    truth = _table(truth, "the document")
    errors = {str(k): _finite(v, f"geometric_errors.{k}")
              for k, v in _table(truth["geometric_errors"], "geometric_errors").items()}
    seed = truth["seed"]
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise InputError(f"seed: must be a whole number >= 0; got {seed!r:.40}")
    balls_doc = _table(truth["centre_ball_true_mm"], "centre_ball_true_mm")
    cell = _table(truth.get("cell") or {}, "cell")
    effects_on = truth.get("effects_on")
    if effects_on is not None and not (isinstance(effects_on, list)
                                       and all(isinstance(e, str) for e in effects_on)):
        raise InputError("effects_on: must be a list of effect names")
    effects = _effects_from(cell.get("effects"), effects_on)
    inst = DbbInstrument()
    if "instrument" in cell:
        doc = _table(cell["instrument"], "cell.instrument")
        inst = DbbInstrument(**{k: v if k == "on_out_of_range" else
                                _finite(v, f"cell.instrument.{k}") for k, v in doc.items()})
    robot = VirtualRobot(camp.robot, errors, effects, seed=seed)
    balls = {}
    for c in camp.circles:
        key = c.name if c.name in balls_doc else c.name.rsplit("-", 1)[0]
        if key not in balls_doc:
            raise InputError(f"no centre-ball position for circle {c.name!r}")
        ball = balls_doc[key]
        if not (isinstance(ball, list) and len(ball) == 3):
            raise InputError(f"centre_ball_true_mm.{key}: must be [x, y, z] in mm")
        balls[c.name] = np.array([_finite(v, f"centre_ball_true_mm.{key}") for v in ball])
    feed = _finite(cell.get("feed_mm_s", truth.get("feed_mm_s", 100.0)), "feed_mm_s")
    if not 0 < feed <= 2000:
        raise InputError(f"feed_mm_s: {feed:g} is not in (0, 2000] mm/s")
    log_joints = cell.get("log_joints", truth.get("log_joints", "command"))
    if log_joints not in ("command", "motor"):
        raise InputError(f"log_joints: {log_joints!r:.40} is not 'command' or 'motor'")
    noise = cell.get("reading_noise", True)
    if not isinstance(noise, bool):
        raise InputError(f"cell.reading_noise: must be true or false; got {noise!r:.40}")
    return VirtualCell(f, camp, robot, balls, inst, feed, log_joints, seed, noise)


def measure_circles_after(cell: VirtualCell, out_dir: str | os.PathLike, model=None, *,
                          samples: int = 360, seed: int | None = None, force: bool = False,
                          progress=None) -> Path:
    """Measure every circle (and line) of the cell's campaign again and write an "after"
    campaign folder; joint commands compensated by ``model`` (a calibrated RobotModel, or
    a :class:`~dbbcal.compensation.calibrated_robot.CalibratedRobot` with its families,
    each circle's knots in their order of motion) or, if None, the nominal ones. Returns
    the campaign TOML."""
    camp = cell.campaign
    nominal = camp.robot
    fams = getattr(model, "families", ())
    geometry = getattr(model, "robot", model)
    if model is not None and geometry.param_names != nominal.param_names:
        raise InputError("--model: the calibrated robot does not have the parameters of the "
                         "campaign's robot; give the calibrated model of this robot.")
    s = cell.seed if seed is None else int(seed)
    rng = np.random.default_rng([s, 4]) if cell.reading_noise else None
    L = camp.bar_length_mm
    circles, total = [], len(camp.circles) + len(camp.lines)
    first_knots = []
    for k, c in enumerate(camp.circles):
        kn = circle_knots(nominal, c.centre_mm, L, c.tool_rpy_deg, c.plane, name=c.name)
        first_knots.append((c.centre_mm, kn.q[0]))
        centre = c.centre_mm
        if model is not None:
            qt = joint_commands(nominal, c.centre_mm[None], c.tool_rpy_deg, kn.q[0],
                                what=f"centre of {c.name}")[0]
            centre = model.fk_positions(qt[None])[0]        # re-taught with the model
            poses = tool_poses(circle_points(centre, L, kn.angle_rad, c.plane),
                               np.radians(c.tool_rpy_deg))
            # the families' lost motion follows each joint's approach, which is the order
            # the robot runs the knots: reversed on a CW circle (the knots are in CCW order)
            visit = slice(None) if c.direction == "ccw" else slice(None, None, -1)
            res = (compensate_poses_with_families(model, poses[visit], kn.q[visit]) if fams
                   else compensate_poses(model, poses, kn.q))
            if not np.all(res.ok):
                raise ComputationError(f"circle {c.name!r}: compensation failed: "
                                       f"{res.summary()}")
            kn = CircleKnots(kn.angle_rad, res.q[visit] if fams else res.q)
        mo = CircleMotion(tuple(float(v) for v in centre), L, c.direction, cell.feed_mm_s,
                          tool_rpy_deg=tuple(float(v) for v in c.tool_rpy_deg), plane=c.plane)
        run = measure_circle(cell.robot, kn, mo, cell.balls[c.name], cell.instrument, rng,
                             name=c.name, log_joints=cell.log_joints)
        data = _decimate(run.data, samples)
        data = replace(data, meta=replace(data.meta, centre_mm=c.centre_mm), xyz_mm=None)
        circles.append(CircleTest(name=c.name, centre_mm=c.centre_mm, data=data,
                                  direction=c.direction, tool_rpy_deg=c.tool_rpy_deg,
                                  plane=c.plane))
        if progress is not None:
            progress(c.name, k + 1, total)
    lines = []
    for j, ln in enumerate(camp.lines):
        offs = np.unique(ln.data.target_mm)
        runs = int(np.max(ln.data.run))
        near = min(first_knots, key=lambda ck: float(np.linalg.norm(ck[0] - ln.origin_mm)))
        data = measure_line(cell.robot, model if model is not None else nominal, ln.origin_mm,
                            ln.direction, offs, runs=runs, tool_rpy_deg=ln.tool_rpy_deg,
                            q_seed=near[1], nominal=nominal, name=f"{ln.name} line")
        lines.append(LineTest(name=ln.name, origin_mm=ln.origin_mm, direction=ln.direction,
                              data=data, tool_rpy_deg=ln.tool_rpy_deg))
        if progress is not None:
            progress(ln.name, len(camp.circles) + j + 1, total)
    out = prepare_output_dir(out_dir, force)
    after = Campaign(robot=nominal, bar_length_mm=L, circles=circles, lines=lines,
                     robot_ref=camp.robot_ref, name=f"{camp.name}: measured again "
                     + ("with compensated joint commands" if model is not None
                        else "with the nominal joint commands"))
    return write_campaign(out / "campaign.toml", after, force=force)


def measure_program(cell: VirtualCell, program, commanded_by=None, *, cycles: int = 5,
                    seed: int | None = None):
    """Run a joint program point to point ``cycles`` times on the cell's robot and measure
    every point (a tracker registered to the base frame, exact).

    ``commanded_by`` (default the campaign's nominal robot) is the model whose forward
    kinematics of the program's joints is the commanded position (for a program
    compensated with a calibrated model: that model). Returns an
    :class:`~dbbcal.metrology.iso9283.Iso9283Data`.
    """
    if cycles < 1:
        raise InputError(f"--cycles {cycles}: give at least 1 (ISO 9283 asks for 30).")
    nominal = cell.campaign.robot
    model = nominal if commanded_by is None else commanded_by
    q = np.asarray(program.q_rad, dtype=float)
    if q.shape[1] != nominal.n_joints:
        raise InputError(f"{program.source}: {q.shape[1]} joints; the robot has "
                         f"{nominal.n_joints}.")
    q = np.where(nominal.prismatic, np.degrees(q), q)      # mm stays mm
    names = list(program.names) if program.names else [f"point {i + 1}"
                                                        for i in range(q.shape[0])]
    if len(set(names)) != len(names):
        names = [f"{nm} #{i + 1}" for i, nm in enumerate(names)]
    s = cell.seed if seed is None else int(seed)
    cell.robot.reseed_repeatability([s, 5])
    path = np.vstack([q] * cycles)
    resp = cell.robot.static_response(path, np.arange(path.shape[0]))
    fams = getattr(model, "families", ())
    # the commanded point of a compensated program: what its model predicts at its joints
    # (a model with families: visited in the program's order, point to point)
    cmd = np.vstack([model.fk_positions(q, model.context(q)) if fams
                     else model.fk_positions(q)] * cycles)
    return Iso9283Data(pose=names * cycles, cycle=np.repeat(np.arange(1, cycles + 1), q.shape[0]),
                       commanded=cmd, attained=resp.positions_mm, source=str(program.source),
                       joints_deg=np.vstack([np.degrees(np.asarray(program.q_rad, float))]
                                            * cycles))
