"""Instruments on the virtual robot: the ball bar and the laser interferometer.

**Ball bar.** The set-up follows practice: the operator puts the tool cup on the centre
ball at the commanded centre, so the ball sits where the *true* robot's tool ball is at
the taught joint angles, plus a set-up error (seeded, ``setup_sigma_mm`` per axis: the
seating and the bar's pivot). The controller believes the ball is at the commanded
centre, sweeps the circle about it, and the DBB (:mod:`dbbcal.metrology.ballbar`)
samples the distance at 1 kHz. The controller logs joint angles with the readings: the
commanded angles, or the motor angles on the output side (encoder feedback, after the
servo lag), as ``log_joints`` says.

**Interferometer.** Along a line through the centre (X or Y), ``targets`` points are
approached bidirectionally (ISO 230-2 pattern: up through all targets after an
overshoot below the first, then down after an overshoot above the last), ``runs``
times. The reflector is on the tool ball; the laser is zeroed with the robot at the line
origin (approached upwards), so a reading is the displacement along the line from there.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dbbcal.compensation.family_correction import compensate_poses_with_families
from dbbcal.errors import ComputationError, InputError, UnreachableError
from dbbcal.kinematics.circle_paths import tool_poses
from dbbcal.kinematics.ik import solve_ik_detailed
from dbbcal.kinematics.model import RobotModel
from dbbcal.metrology.ballbar import DbbInstrument, bar_angle_deg, dbb_readings
from dbbcal.metrology.circle_io import CircleData, CircleMeta
from dbbcal.metrology.interferometer import PositioningData
from dbbcal.simulate.motion import (
    CircleKnots,
    CircleMotion,
    _fmt_mm,
    commanded_circle,
    seed_joints,
)
from dbbcal.simulate.robot import VirtualRobot

__all__ = [
    "CircleRun",
    "joint_commands",
    "line_targets",
    "measure_circle",
    "measure_line",
    "place_centre_ball",
]


def joint_commands(model: RobotModel, points_mm, tool_rpy_deg=(180.0, 0.0, 0.0), q_seed=None,
                   what: str = "points") -> np.ndarray:
    """Joint angles (K, n) that put ``model``'s tool point on ``points_mm`` (K, 3) with the
    tool orientation ``tool_rpy_deg``, nearest ``q_seed`` ((n,) or (K, n)).

    With the nominal model this is what the controller commands; with a calibrated
    model and the nominal solution as the seed it is the Newton-Raphson compensation of
    the paper (the joints that make the calibrated robot reach the nominal target).

    Raises
    ------
    UnreachableError
        Naming ``what`` and the first failed point.
    """
    pts = np.asarray(points_mm, dtype=float).reshape(-1, 3)
    seed = seed_joints(model) if q_seed is None else np.asarray(q_seed, dtype=float)
    seed = np.broadcast_to(seed, (pts.shape[0], model.n_joints))
    res = solve_ik_detailed(model, tool_poses(pts, np.radians(tool_rpy_deg)), seed)
    bad = np.flatnonzero(~res.converged)
    if bad.size:
        raise UnreachableError(
            bad.tolist(), [res.reasons[i] for i in bad],
            message=(f"{what}: {bad.size} of {pts.shape[0]} point(s) cannot be reached, "
                     f"first {_fmt_mm(pts[bad[0]])} mm: {res.reasons[bad[0]]}."))
    return res.q


def place_centre_ball(robot: VirtualRobot, q_teach, setup_sigma_mm: float,
                      rng: np.random.Generator | None) -> np.ndarray:
    """True centre-ball position (3,), mm: where the true robot's tool ball is at the
    taught joints ``q_teach`` (n,), plus a set-up error N(0, setup_sigma_mm^2) per axis."""
    c = robot.static_position(np.asarray(q_teach, dtype=float)[None])[0]
    if setup_sigma_mm > 0:
        if rng is None:
            raise ValueError("place_centre_ball: a set-up error needs a seeded rng")
        c = c + rng.normal(0.0, setup_sigma_mm, size=3)
    return c


@dataclass
class CircleRun:
    """One simulated circle test.

    ``data``: what the DBB and the controller logged on the data arc (a
    :class:`~dbbcal.metrology.circle_io.CircleData` with ``time_s``, ``angle_deg``,
    ``deviation_mm``, ``joints_deg`` and, for reference, the true ``xyz_mm``);
    ``centre_true_mm`` the true centre-ball position; ``motion`` the commanded motion.
    """

    data: CircleData
    centre_true_mm: np.ndarray
    motion: CircleMotion

    @property
    def re_mm(self) -> float:
        """The paper's roundness error: max - min of the readings (the band width)."""
        d = self.data.deviation_mm
        return float(np.nanmax(d) - np.nanmin(d))


def measure_circle(
    robot: VirtualRobot,
    knots: CircleKnots,
    motion: CircleMotion,
    centre_true_mm,
    instrument: DbbInstrument | None = None,
    rng: np.random.Generator | None = None,
    name: str = "circle",
    decimate: int = 1,
    log_joints: str = "motor",
    bar_length_error_mm: float = 0.0,
) -> CircleRun:
    """Run one circle on the virtual robot and read it with the DBB.

    ``knots`` are the controller's joint commands around the circle (nominal, or
    compensated); ``decimate`` keeps every k-th sample of the 1 kHz record (1 keeps all);
    ``log_joints`` says which joint angles the controller logs: ``"motor"`` (the encoder
    feedback, after the servo lag) or ``"command"`` (the commanded angles);
    ``bar_length_error_mm`` is the bar's true length minus ``motion.radius_mm`` (the
    length it is believed to have), mm.
    """
    if log_joints not in ("motor", "command"):
        raise ValueError(f"log_joints must be 'motor' or 'command', got {log_joints!r}")
    t, _, q_cmd, on_arc = commanded_circle(motion, knots)
    sel = np.flatnonzero(on_arc)[:: max(1, int(decimate))]
    resp = robot.respond(t, q_cmd, rows=sel)
    pos = resp.positions_mm
    c = np.asarray(centre_true_mm, dtype=float)
    dev = dbb_readings(pos, c, motion.radius_mm + bar_length_error_mm, instrument, rng)
    ang = np.degrees(np.unwrap(np.radians(bar_angle_deg(pos, c, motion.plane))))
    meta = CircleMeta(name=name, centre_mm=np.asarray(motion.centre_mm, dtype=float),
                      nominal_length_mm=motion.radius_mm, plane=motion.plane,
                      direction=motion.direction)
    data = CircleData(angle_deg=ang, deviation_mm=dev, time_s=t[sel] - t[sel[0]],
                      joints_deg=np.degrees(resp.motor if log_joints == "motor"
                                            else q_cmd[sel]), xyz_mm=pos,
                      source=f"<virtual {name}>", meta=meta)
    return CircleRun(data, c, motion)


def line_targets(half_range_mm: float = 150.0, count: int = 12) -> np.ndarray:
    """``count`` equally spaced target offsets (mm) from -half_range to +half_range."""
    return np.linspace(-half_range_mm, half_range_mm, int(count))


def _family_commands(model, pts, tool_rpy_deg, q_nom, name: str) -> np.ndarray:
    """Commands with which a calibrated model with parameter families
    (:class:`~dbbcal.compensation.calibrated_robot.CalibratedRobot`) reaches the waypoints
    ``pts`` in their order (the lost motion's flank from that motion)."""
    res = compensate_poses_with_families(model, tool_poses(pts, np.radians(tool_rpy_deg)),
                                         q_nom, max_correction_deg=None)
    if not np.all(res.ok):
        raise ComputationError(f"{name}: compensation failed: {res.summary()}")
    return res.q


def _line_direction(axis: str | np.ndarray, name: str) -> np.ndarray:
    """(3,) unit direction of a line's ``axis`` (``"x"``, ``"y"``, ``"z"`` or a vector)."""
    axes = {"x": [1.0, 0.0, 0.0], "y": [0.0, 1.0, 0.0], "z": [0.0, 0.0, 1.0]}
    if isinstance(axis, str):
        if axis.lower() not in axes:
            raise InputError(f"{name}: axis {axis!r} must be 'x', 'y', 'z' or a 3-vector.")
        return np.array(axes[axis.lower()])
    u = np.asarray(axis, dtype=float).reshape(3)
    if not np.linalg.norm(u) > 0:
        raise InputError(f"{name}: the axis direction must be a non-zero vector.")
    return u / np.linalg.norm(u)


def measure_line(
    robot: VirtualRobot,
    model: RobotModel,
    origin_mm,
    axis: str | np.ndarray,
    offsets_mm,
    *,
    runs: int = 5,
    overshoot_mm: float = 5.0,
    tool_rpy_deg=(180.0, 0.0, 0.0),
    q_seed=None,
    nominal: RobotModel | None = None,
    name: str = "line",
) -> PositioningData:
    """Bidirectional interferometer runs along a line through ``origin_mm``.

    Parameters
    ----------
    robot:
        The virtual robot.
    model:
        The model the joint commands come from: the nominal model (before), or a
        calibrated model (after: compensated commands, seeded by the nominal solution of
        ``nominal``).
    origin_mm, axis:
        Line origin (3,) mm and direction (``"x"``, ``"y"``, ``"z"`` or a vector).
    offsets_mm:
        (m,) target positions along the line, mm from the origin, increasing.
    runs:
        Number of bidirectional runs (ISO 230-2 asks for 5).

    Returns
    -------
    PositioningData
        ``target_mm`` (offsets), ``measured_mm`` (laser readings), directions, runs.
    """
    u = _line_direction(axis, name)
    o = np.asarray(origin_mm, dtype=float)
    off = np.sort(np.asarray(offsets_mm, dtype=float))
    # waypoints of one run: zero (origin, approached upwards), below-first overshoot,
    # up through targets, above-last overshoot, down through targets
    lo, hi = off[0] - overshoot_mm, off[-1] + overshoot_mm
    seq = np.r_[lo - overshoot_mm, 0.0, lo, off, hi, off[::-1]]
    pts = o[None, :] + seq[:, None] * u[None, :]
    seed_model = nominal if nominal is not None else model
    q_nom = joint_commands(seed_model, pts, tool_rpy_deg, q_seed, what=f"{name} targets")
    if model is seed_model:
        q = q_nom
    elif getattr(model, "families", ()):
        q = _family_commands(model, pts, tool_rpy_deg, q_nom, name)
    else:
        q = joint_commands(model, pts, tool_rpy_deg, q_nom, what=f"{name} compensated targets")
    m = off.size
    i_zero = 1
    i_up = np.arange(3, 3 + m)
    i_down = np.arange(4 + m, 4 + 2 * m)
    target, measured, direction, run_no = [], [], [], []
    zero = None
    for r in range(int(runs)):
        resp = robot.static_response(q, np.r_[i_zero, i_up, i_down])
        p = resp.positions_mm
        if zero is None:          # the laser is zeroed once, at the origin of the first run
            zero = p[0]
        read = (p - zero) @ u
        target += [*off, *off[::-1]]
        measured += list(read[1:1 + m]) + list(read[1 + m:])
        direction += [1] * m + [-1] * m
        run_no += [r + 1] * (2 * m)
    if not np.all(np.isfinite(measured)):
        raise UnreachableError([0], ["non-finite"], message=f"{name}: non-finite readings")
    return PositioningData(np.array(target), np.array(measured), np.array(direction),
                           np.array(run_no), source=f"<virtual {name}>")
