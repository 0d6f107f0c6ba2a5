"""Raw records of a circle test on the virtual cell: the ball bar's time series and the
controller's joint log, each with its own clock and rate, as a real cell gives them.

A ball-bar test (the convention of ball-bar software) starts and ends with a radial
move: the robot waits with the tool ball ``feed_in_mm`` (about 1.5 mm) outside the
circle at the start of the lead-in arc, feeds in radially to the circle, sweeps the
lead-in arc, the data arc and the lead-out arc, feeds out radially by the same distance
and waits again. Each feed move follows a half-cosine profile whose peak speed is the
circle's feed rate. The bar samples the whole record (its range is widened to cover the
feed move: a real bar's transducer travel covers the feed-in, which is what the
convention is for; the import uses these readings only for timing).

The two clocks: the bar's clock is the simulation's time; the controller's clock runs
as ``t_bar = offset_s + (1 + drift) * t_log`` and logs at ``log_rate_hz`` from its own
zero (the joint values between the simulation's 1 kHz steps by a cubic spline of the
logged signal; the robot is at rest at both ends). :class:`RawClock` holds that truth;
``dbbcal.metrology.ballbar_import`` has to find it again.

The same run also gives the merged circle record (the data-arc samples with the joints
logged at the same instants, exactly synchronised), so an import from the raw files can
be compared with it.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy.interpolate import CubicSpline

from dbbcal.errors import InputError, UnreachableError
from dbbcal.kinematics.circle_paths import circle_points, tool_poses
from dbbcal.kinematics.ik import solve_ik_detailed
from dbbcal.metrology.ballbar import DbbInstrument, bar_angle_deg, dbb_readings
from dbbcal.metrology.circle_io import CircleData, CircleMeta
from dbbcal.simulate.instruments import CircleRun
from dbbcal.simulate.motion import CircleKnots, CircleMotion
from dbbcal.simulate.robot import VirtualRobot

__all__ = ["RawClock", "RawRecord", "feed_commands", "measure_circle_raw"]


@dataclass(frozen=True)
class RawClock:
    """How the raw records of the virtual cell are taken (s, Hz, mm).

    Attributes
    ----------
    offset_s, drift_ppm:
        The controller clock: ``t_bar = offset_s + (1 + drift_ppm * 1e-6) * t_log``.
    log_rate_hz:
        The controller's joint-log rate (the bar samples at the cell's 1 kHz).
    feed_in_mm:
        The radial feed-in / feed-out distance (ball-bar convention: 1.5 mm).
    dwell_s:
        Rest before the feed-in and after the feed-out.
    """

    offset_s: float = -0.3127
    drift_ppm: float = 40.0
    log_rate_hz: float = 250.0
    feed_in_mm: float = 1.5
    dwell_s: float = 0.5

    def __post_init__(self) -> None:
        for name in ("offset_s", "drift_ppm"):
            if not np.isfinite(getattr(self, name)):
                raise InputError(f"raw record: {name} must be finite.")
        if not abs(self.drift_ppm) < 1e4:
            raise InputError(f"raw record: drift {self.drift_ppm:g} ppm is not a clock drift "
                             "(give |drift| < 10000 ppm).")
        for name in ("log_rate_hz", "feed_in_mm", "dwell_s"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise InputError(f"raw record: {name} must be > 0; got {v!r}.")

    def to_log_time(self, t_bar) -> np.ndarray:
        return (np.asarray(t_bar, float) - self.offset_s) / (1.0 + 1e-6 * self.drift_ppm)

    def to_bar_time(self, t_log) -> np.ndarray:
        return self.offset_s + (1.0 + 1e-6 * self.drift_ppm) * np.asarray(t_log, float)


@dataclass
class RawRecord:
    """The two raw files of one circle test: the bar's ``bar_time_s`` (M,) and
    ``deviation_mm`` (M,) with ``meta``; the controller's ``log_time_s`` (K,) (its own
    clock) and ``log_joints_deg`` (K, n). For checking only (not in the files): ``on_arc``
    (M,) the bar samples of the data arc and ``joints_at_bar_deg`` (M, n) the logged
    signal at the bar's instants (what an exact synchronisation gives)."""

    bar_time_s: np.ndarray
    deviation_mm: np.ndarray
    meta: CircleMeta
    log_time_s: np.ndarray
    log_joints_deg: np.ndarray
    on_arc: np.ndarray | None = None
    joints_at_bar_deg: np.ndarray | None = None


def _radial_joints(model, centre, radius, angle, tool_rpy_deg, plane, seed, what):
    pts = circle_points(centre, 1.0, np.full(radius.size, angle), plane)
    c = np.asarray(centre, float)
    pts = c + (pts - c) * radius[:, None]
    res = solve_ik_detailed(model, tool_poses(pts, np.radians(tool_rpy_deg)),
                            np.broadcast_to(seed, (radius.size, model.n_joints)))
    if not np.all(res.converged):
        k = int(np.flatnonzero(~res.converged)[0])
        raise UnreachableError([k], [res.reasons[k]],
                               message=f"{what}: the feed move cannot be reached "
                                       f"({res.reasons[k]}).")
    return res.q


def feed_commands(model, motion: CircleMotion, knots: CircleKnots, feed_in_mm: float,
                  dwell_s: float, what: str = "circle"):
    """The controller's commands of a circle test with feed moves and rests.

    Returns ``(t (N,) s, q_cmd (N, n) rad, on_arc (N,) bool)`` on one uniform grid at
    ``motion.sample_rate_hz``; the circle part is exactly ``motion.schedule()`` shifted
    by the rest and the feed-in.
    """
    h = 1.0 / motion.sample_rate_hz
    _t_c, angle, on_arc_c = motion.schedule()
    q_c = knots.interpolate(angle)
    L = motion.radius_mm
    t_feed = np.pi * feed_in_mm / (2.0 * motion.feed_mm_s)     # peak speed = feed rate
    n_f = int(np.ceil(t_feed / h))
    n_d = int(np.ceil(dwell_s / h))
    tau = np.arange(1, n_f + 1) * h / (n_f * h)                 # (0, 1], ends at 1
    prof = 0.5 * (1.0 + np.cos(np.pi * tau))                    # 1 -> 0
    r_in = L + feed_in_mm * np.r_[np.ones(n_d), prof[:-1]]      # rest, then feed in
    r_out = L + feed_in_mm * np.r_[prof[::-1][1:], np.ones(n_d)]
    q_in = _radial_joints(model, motion.centre_mm, r_in, angle[0], motion.tool_rpy_deg,
                          motion.plane, q_c[0], what)
    q_out = _radial_joints(model, motion.centre_mm, r_out, angle[-1], motion.tool_rpy_deg,
                           motion.plane, q_c[-1], what)
    q = np.vstack([q_in, q_c, q_out])
    on_arc = np.r_[np.zeros(q_in.shape[0], bool), on_arc_c, np.zeros(q_out.shape[0], bool)]
    t = np.arange(q.shape[0]) * h
    return t, q, on_arc


def measure_circle_raw(robot: VirtualRobot, knots: CircleKnots, motion: CircleMotion,
                       centre_true_mm, clock: RawClock, instrument: DbbInstrument | None = None,
                       rng: np.random.Generator | None = None, name: str = "circle",
                       log_joints: str = "motor") -> tuple[CircleRun, RawRecord]:
    """One circle test with feed moves: the merged run (as
    :func:`~dbbcal.simulate.instruments.measure_circle` gives it, from the same readings)
    and the raw records (bar time series, controller joint log on its own clock)."""
    if log_joints not in ("motor", "command"):
        raise ValueError(f"log_joints must be 'motor' or 'command', got {log_joints!r}")

    inst = instrument or DbbInstrument()
    inst = replace(inst, range_mm=max(inst.range_mm, clock.feed_in_mm + 0.5))
    t, q_cmd, on_arc = feed_commands(robot.nominal, motion, knots, clock.feed_in_mm,
                                     clock.dwell_s, what=name)
    resp = robot.respond(t, q_cmd)
    c = np.asarray(centre_true_mm, dtype=float)
    dev = dbb_readings(resp.positions_mm, c, motion.radius_mm, inst, rng)
    logged = resp.motor if log_joints == "motor" else q_cmd
    sel = np.flatnonzero(on_arc)
    pos = resp.positions_mm[sel]
    meta = CircleMeta(name=name, centre_mm=np.asarray(motion.centre_mm, dtype=float),
                      nominal_length_mm=motion.radius_mm, plane=motion.plane,
                      direction=motion.direction)
    ang = np.degrees(np.unwrap(np.radians(bar_angle_deg(pos, c, motion.plane))))
    data = CircleData(angle_deg=ang, deviation_mm=dev[sel], time_s=t[sel] - t[sel[0]],
                      joints_deg=np.degrees(logged[sel]), xyz_mm=pos,
                      source=f"<virtual {name}>", meta=meta)
    t_log_end = float(clock.to_log_time(t[-1]))
    t_log_start = float(clock.to_log_time(t[0]))
    k0 = int(np.ceil(t_log_start * clock.log_rate_hz - 1e-9))
    k1 = int(np.floor(t_log_end * clock.log_rate_hz + 1e-9))
    t_log = np.arange(k0, k1 + 1) / clock.log_rate_hz
    t_log = t_log[(t_log >= t_log_start) & (t_log <= t_log_end)]
    q_log = CubicSpline(t, logged, axis=0)(np.clip(clock.to_bar_time(t_log), t[0], t[-1]))
    raw = RawRecord(bar_time_s=t, deviation_mm=dev, meta=meta, log_time_s=t_log,
                    log_joints_deg=np.degrees(q_log), on_arc=on_arc,
                    joints_at_bar_deg=np.degrees(logged))
    return CircleRun(data, c, motion), raw
