"""Commanded motions of the virtual cell: a continuous circle at a feed rate.

A circle test sweeps the tool ball around the centre ball at a constant feed over the
data arc (a full turn from the start angle, the paper's -y direction, -90 deg), with a
lead-in arc before it, on which the feed ramps up at a constant angular acceleration,
and a lead-out arc after it, on which it ramps down (as ball-bar software does, so that
the data arc is at constant feed).

The controller's joint commands come from inverse kinematics of the commanded tool poses
at knots every ``knot_step_deg`` of bar angle (one period: the joint solution of a
circle is periodic in the bar angle), interpolated by a periodic cubic spline; with the
default 0.5 deg knots on a 150 mm circle the interpolated commands put the nominal tool
point on the circle to about 1e-8 mm (measured 1.0e-8 mm on P01 and at most 2.2e-8 mm over
the 30 planes of Table 4; tested to 1e-7 mm). The knots are solved to the IK tolerances
(1e-9 mm, 1e-9 rad), starting from a spline through every eighth (:func:`knot_seeds`).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from dbbcal.errors import InputError, UnreachableError
from dbbcal.kinematics.model import RobotModel
from dbbcal.kinematics.paths import circle_points, tool_poses

__all__ = ["CircleKnots", "CircleMotion", "circle_knots", "commanded_circle", "knot_seeds",
           "seed_joints"]


@dataclass(frozen=True)
class CircleMotion:
    """One continuous circle test (units mm, deg, s).

    Attributes
    ----------
    centre_mm:
        (3,) the commanded centre (where the controller believes the centre ball is).
    radius_mm:
        Circle radius = nominal bar length, mm.
    direction:
        ``"ccw"`` (bar angle increasing) or ``"cw"``.
    feed_mm_s:
        Tool-ball speed on the data arc, mm/s.
    start_deg:
        Bar angle where the data arc starts and ends, deg (paper: -90, the -y direction).
    lead_deg:
        Lead-in and lead-out arcs (feed ramps), deg.
    sample_rate_hz:
        Controller and instrument rate, Hz.
    tool_rpy_deg:
        Tool orientation held on the circle, deg (tool vertical: [180, 0, 0]).
    plane:
        ``"xy"`` (horizontal), ``"yz"`` or ``"zx"``.
    """

    centre_mm: tuple[float, float, float]
    radius_mm: float = 150.0
    direction: str = "ccw"
    feed_mm_s: float = 100.0
    start_deg: float = -90.0
    lead_deg: float = 30.0
    sample_rate_hz: float = 1000.0
    tool_rpy_deg: tuple[float, float, float] = (180.0, 0.0, 0.0)
    plane: str = "xy"

    def __post_init__(self) -> None:
        if self.direction not in ("cw", "ccw"):
            raise InputError(f"circle direction {self.direction!r}: use 'cw' or 'ccw'.")
        for name in ("radius_mm", "feed_mm_s", "sample_rate_hz"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise InputError(f"circle motion: {name} must be > 0; got {v!r}.")
        if not (np.isfinite(self.lead_deg) and self.lead_deg > 0):
            raise InputError(f"circle motion: lead_deg must be > 0; got {self.lead_deg!r}.")

    @property
    def sign(self) -> float:
        return 1.0 if self.direction == "ccw" else -1.0

    def schedule(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Sample times (N,) s, commanded bar angles (N,) rad, and a (N,) mask of the
        samples on the data arc."""
        w = self.feed_mm_s / self.radius_mm                  # rad/s on the data arc
        lead = np.radians(self.lead_deg)
        t_acc = 2.0 * lead / w
        t_const = 2.0 * np.pi / w
        total = 2.0 * t_acc + t_const
        h = 1.0 / self.sample_rate_hz
        t = np.arange(int(np.floor(total / h + 1e-9)) + 1) * h
        acc = w / t_acc
        s = np.where(
            t < t_acc, 0.5 * acc * t**2,
            np.where(t < t_acc + t_const, lead + w * (t - t_acc),
                     lead + 2 * np.pi + w * (t - t_acc - t_const)
                     - 0.5 * acc * (t - t_acc - t_const) ** 2))
        s = np.minimum(s, 2 * lead + 2 * np.pi)
        angle = np.radians(self.start_deg) + self.sign * (s - lead)
        on_arc = (t >= t_acc - 1e-12) & (t <= t_acc + t_const + 1e-12)
        return t, angle, on_arc


@dataclass(frozen=True)
class CircleKnots:
    """Joint commands at knots of one period of the bar angle: ``angle_rad`` (K,) from
    0 to 2 pi (exclusive) and ``q`` (K, n) rad; ``q_centre`` (n,), when known, the
    solution at the circle's centre (same tool orientation) the knots were seeded from."""

    angle_rad: np.ndarray
    q: np.ndarray
    q_centre: np.ndarray | None = None

    @cached_property
    def _spline(self):
        from scipy.interpolate import CubicSpline

        a = np.r_[self.angle_rad, 2 * np.pi]
        q = np.vstack([self.q, self.q[:1]])
        return CubicSpline(a, q, axis=0, bc_type="periodic")

    def interpolate(self, angle_rad) -> np.ndarray:
        """Joint commands (N, n) at bar angles (N,) rad, by a periodic cubic spline (built
        once per knots: the CCW and CW runs of a circle share it)."""
        return self._spline(np.mod(np.asarray(angle_rad, dtype=float), 2 * np.pi))


def _fmt_mm(v) -> str:
    """A point as ``[x, y, z]`` with 3 decimals (plain numbers, for messages)."""
    return "[" + ", ".join(f"{float(x):.3f}" for x in np.asarray(v, dtype=float).reshape(-1)) + "]"


def seed_joints(model: RobotModel) -> np.ndarray:
    """A joint seed for the tool-vertical configuration in front of the robot.

    For the EPSON preset the elbow-up, wrist-flipped solution near
    q = (0, -45, 12, 0, 33, 90) deg; for other robots the zero configuration.
    """
    if model.n_joints == 6 and model.name.upper().startswith("EPSON"):
        return np.radians([0.0, -44.7, 12.0, 0.0, 33.3, 90.0])
    return np.zeros(model.n_joints)


COARSE_KNOTS = 90
"""Knots solved first from the centre's solution (every 4 deg on the default 720); their
periodic cubic spline seeds all knots (about 1e-7 rad from the solution, so one Newton
step finishes them instead of four or five from the centre)."""


def knot_seeds(model: RobotModel, poses: np.ndarray, angle: np.ndarray,
               seed: np.ndarray) -> np.ndarray:
    """IK starting points (K, n) for the knot poses (K, 4, 4) of one period at bar angles
    ``angle`` (K,), from ``seed`` ((n,) or (K, n)): every ``K // COARSE_KNOTS``-th knot is
    solved from its seed, and the periodic cubic spline of those solutions' differences
    from their seeds is added to ``seed``. Returns ``seed`` itself when a coarse knot
    fails or the coarse solutions jump (the full solve then reports why)."""
    from scipy.interpolate import CubicSpline

    from dbbcal.kinematics.ik import solve_ik_detailed

    k = angle.size
    flat = np.broadcast_to(np.asarray(seed, dtype=float), (k, model.n_joints))
    stride = k // COARSE_KNOTS
    if stride < 2:
        return flat
    idx = np.arange(0, k, stride)
    rc = solve_ik_detailed(model, poses[idx], flat[idx])
    closed = np.vstack([rc.q, rc.q[:1]])
    if not np.all(rc.converged) or np.abs(np.diff(closed, axis=0)).max() > np.radians(20.0):
        return flat
    diff = rc.q - flat[idx]
    spline = CubicSpline(np.r_[angle[idx], 2 * np.pi], np.vstack([diff, diff[:1]]), axis=0,
                         bc_type="periodic")
    return flat + spline(angle)


def circle_knots(
    model: RobotModel,
    centre_mm,
    radius_mm: float,
    tool_rpy_deg=(180.0, 0.0, 0.0),
    plane: str = "xy",
    *,
    q_seed=None,
    knot_step_deg: float = 0.5,
    name: str = "circle",
) -> CircleKnots:
    """Nominal inverse kinematics of a circle at knots every ``knot_step_deg``.

    Raises
    ------
    UnreachableError
        Naming the circle, the first failed bar angle and the reason (reach, joint
        limit, singular).
    """
    from dbbcal.kinematics.ik import solve_ik_detailed

    k = round(360.0 / knot_step_deg)
    a = np.arange(k) * (2 * np.pi / k)
    poses = tool_poses(circle_points(centre_mm, radius_mm, a, plane), np.radians(tool_rpy_deg))
    seed = seed_joints(model) if q_seed is None else np.asarray(q_seed, dtype=float)
    centre_pose = tool_poses(np.asarray(centre_mm, float)[None], np.radians(tool_rpy_deg))
    rc = solve_ik_detailed(model, centre_pose, seed)
    if rc.converged[0]:
        seed = rc.q[0]
    res = solve_ik_detailed(model, poses, knot_seeds(model, poses, a, seed))
    bad = np.flatnonzero(~res.converged)
    if bad.size:
        raise UnreachableError(
            bad.tolist(), [res.reasons[i] for i in bad],
            message=(f"circle {name!r} (centre {_fmt_mm(centre_mm)} mm, radius "
                     f"{radius_mm:g} mm): {bad.size} of {k} points cannot be reached, first "
                     f"at bar angle {np.degrees(a[bad[0]]):.1f} deg: {res.reasons[bad[0]]}. "
                     "Move the centre or shorten the bar."))
    jump = np.abs(np.diff(np.vstack([res.q, res.q[:1]]), axis=0)).max()
    if jump > np.radians(20.0):
        raise UnreachableError(
            [int(np.argmax(np.abs(np.diff(res.q, axis=0)).max(axis=1)))], ["configuration flip"],
            message=(f"circle {name!r}: the inverse kinematics jumps by "
                     f"{np.degrees(jump):.1f} deg between knots (the arm changes "
                     "configuration on the circle, e.g. passes a wrist singularity). Move the "
                     "centre or change the tool orientation."))
    return CircleKnots(a, res.q, rc.q[0].copy() if rc.converged[0] else None)


def commanded_circle(motion: CircleMotion, knots: CircleKnots):
    """The controller's trajectory for ``motion``: (times (N,) s, bar angle (N,) rad,
    q_cmd (N, n) rad, on_arc (N,) bool)."""
    t, angle, on_arc = motion.schedule()
    return t, angle, knots.interpolate(angle), on_arc
