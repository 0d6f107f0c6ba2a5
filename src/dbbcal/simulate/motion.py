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
from scipy.interpolate import CubicSpline

from dbbcal.compensation.joint_correction import compensate_poses
from dbbcal.errors import ComputationError, InputError, UnreachableError
from dbbcal.kinematics.circle_paths import circle_points, tool_poses
from dbbcal.kinematics.ik import solve_ik_detailed
from dbbcal.kinematics.model import RobotModel

__all__ = ["CircleKnots", "CircleMotion", "circle_knots", "circle_knots_batch",
           "commanded_circle", "compensated_knots", "compensated_knots_batch", "knot_seeds",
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
    flat = np.broadcast_to(np.asarray(seed, dtype=float), (angle.size, model.n_joints))
    idx = _coarse_indices(angle.size)
    if idx is None:
        return flat
    rc = solve_ik_detailed(model, poses[idx], flat[idx])
    return _spline_seeds(flat, angle, idx, rc.q, rc.converged)


def _coarse_indices(k: int) -> np.ndarray | None:
    """The coarse knots of :func:`knot_seeds` among ``k`` (None: too few to bother)."""
    stride = k // COARSE_KNOTS
    return np.arange(0, k, stride) if stride >= 2 else None


def _spline_seeds(flat: np.ndarray, angle: np.ndarray, idx: np.ndarray, q_coarse: np.ndarray,
                  converged: np.ndarray) -> np.ndarray:
    """The seeds of :func:`knot_seeds` from its coarse solutions ``q_coarse`` (len(idx), n)."""
    closed = np.vstack([q_coarse, q_coarse[:1]])
    if not np.all(converged) or np.abs(np.diff(closed, axis=0)).max() > np.radians(20.0):
        return flat
    diff = q_coarse - flat[idx]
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
    k = round(360.0 / knot_step_deg)
    a = np.arange(k) * (2 * np.pi / k)
    poses = tool_poses(circle_points(centre_mm, radius_mm, a, plane), np.radians(tool_rpy_deg))
    seed = seed_joints(model) if q_seed is None else np.asarray(q_seed, dtype=float)
    centre_pose = tool_poses(np.asarray(centre_mm, float)[None], np.radians(tool_rpy_deg))
    rc = solve_ik_detailed(model, centre_pose, seed)
    if rc.converged[0]:
        seed = rc.q[0]
    res = solve_ik_detailed(model, poses, knot_seeds(model, poses, a, seed))
    return _checked_knots(a, res.q, res.converged, res.reasons,
                          rc.q[0] if rc.converged[0] else None, centre_mm, radius_mm, name)


def _checked_knots(a, q, converged, reasons, q_centre, centre_mm, radius_mm: float,
                   name: str) -> CircleKnots:
    """The knots ``q`` (K, n) of a solved circle, or UnreachableError naming the first
    failed bar angle (reach, joint limit, singular: ``reasons``) or a configuration flip
    between knots."""
    k = a.size
    bad = np.flatnonzero(~converged)
    if bad.size:
        raise UnreachableError(
            bad.tolist(), [reasons[i] for i in bad],
            message=(f"circle {name!r} (centre {_fmt_mm(centre_mm)} mm, radius "
                     f"{radius_mm:g} mm): {bad.size} of {k} points cannot be reached, first "
                     f"at bar angle {np.degrees(a[bad[0]]):.1f} deg: {reasons[bad[0]]}. "
                     "Move the centre or shorten the bar."))
    jump = np.abs(np.diff(np.vstack([q, q[:1]]), axis=0)).max()
    if jump > np.radians(20.0):
        raise UnreachableError(
            [int(np.argmax(np.abs(np.diff(q, axis=0)).max(axis=1)))], ["configuration flip"],
            message=(f"circle {name!r}: the inverse kinematics jumps by "
                     f"{np.degrees(jump):.1f} deg between knots (the arm changes "
                     "configuration on the circle, e.g. passes a wrist singularity). Move the "
                     "centre or change the tool orientation."))
    return CircleKnots(a, q, None if q_centre is None else q_centre.copy())


def circle_knots_batch(model: RobotModel, centres_mm, radius_mm: float,
                       tool_rpy_deg=(180.0, 0.0, 0.0), plane: str = "xy", *, q_seeds=None,
                       knot_step_deg: float = 0.5, names=None) -> list[CircleKnots]:
    """:func:`circle_knots` of several circles (centres (C, 3) mm, one radius), the same
    knots bit for bit, for about half the CPU: each stage of the inverse kinematics (the
    centres, the coarse knots, all knots) is one batch over the circles. Every row of the
    solver is independent of the others; the batches run without the solver's random
    restarts, and a circle with a point one of them leaves unsolved is solved again on
    its own by :func:`circle_knots` (restarts included), so nothing depends on which
    circles share a batch. Errors are those of :func:`circle_knots`, first circle first.

    ``q_seeds``: None, or one (n,) seed or None per circle (None: :func:`seed_joints`).
    """
    centres = np.asarray(centres_mm, dtype=float).reshape(-1, 3)
    n_c, n = centres.shape[0], model.n_joints
    names = [f"circle {i + 1}" for i in range(n_c)] if names is None else list(names)
    seeds_in = [None] * n_c if q_seeds is None else list(q_seeds)
    if len(names) != n_c or len(seeds_in) != n_c:
        raise InputError(f"circle_knots_batch: {n_c} centres, {len(names)} names and "
                         f"{len(seeds_in)} seeds; give one of each per circle.")
    if n_c == 0:
        return []
    rpy = np.radians(tool_rpy_deg)
    k = round(360.0 / knot_step_deg)
    a = np.arange(k) * (2 * np.pi / k)
    poses = [tool_poses(circle_points(c, radius_mm, a, plane), rpy) for c in centres]
    seeds = np.array([seed_joints(model) if s is None else np.asarray(s, dtype=float)
                      for s in seeds_in])
    alone = np.zeros(n_c, bool)               # circles to solve again on their own

    def batch(targets, starts):
        res = solve_ik_detailed(model, np.concatenate(targets), np.concatenate(starts),
                                restarts=0)
        return res, _split_rows([len(t) for t in targets])

    rc, _ = batch([tool_poses(c[None], rpy) for c in centres], [s[None] for s in seeds])
    alone |= ~rc.converged
    starts = np.where(rc.converged[:, None], rc.q, seeds)
    flats = [np.broadcast_to(s, (k, n)) for s in starts]
    idx = _coarse_indices(k)
    if idx is None:
        knot_starts = flats
    else:
        res, rows = batch([p[idx] for p in poses], [f[idx] for f in flats])
        alone |= np.array([not res.converged[r].all() for r in rows])
        knot_starts = [_spline_seeds(f, a, idx, res.q[r], res.converged[r])
                       for f, r in zip(flats, rows, strict=True)]
    res, rows = batch(poses, knot_starts)
    out = []
    for i in range(n_c):
        if alone[i] or not res.converged[rows[i]].all():
            out.append(circle_knots(model, centres[i], radius_mm, tool_rpy_deg, plane,
                                    q_seed=seeds_in[i], knot_step_deg=knot_step_deg,
                                    name=names[i]))
            continue
        r = rows[i]
        out.append(_checked_knots(a, res.q[r], res.converged[r], [res.reasons[j] for j in r],
                                  rc.q[i], centres[i], radius_mm, names[i]))
    return out


def compensated_knots(calibrated: RobotModel, knots: CircleKnots, centre_mm, radius_mm: float,
                      tool_rpy_deg=(180.0, 0.0, 0.0), plane: str = "xy",
                      name: str = "circle") -> CircleKnots:
    """The paper's full-pose compensation of a circle's knots: the joints with which the
    ``calibrated`` model reaches the circle about ``centre_mm`` (the centre as the
    calibrated controller believes it), from the nominal ``knots``. Its wrist corrections
    exceed the 0.5 deg safety bound of ``compensate`` (which exists for programs), so that
    bound is off. Raises ComputationError naming the circle when a point fails."""
    poses = tool_poses(circle_points(centre_mm, radius_mm, knots.angle_rad, plane),
                       np.radians(tool_rpy_deg))
    res = compensate_poses(calibrated, poses, knots.q, max_correction_deg=None,
                           names=_point_names(name, knots.angle_rad),
                           q_start=knot_seeds(calibrated, poses, knots.angle_rad, knots.q))
    if not np.all(res.ok):
        raise ComputationError(f"compensation failed on {name}: {res.summary()}")
    return CircleKnots(knots.angle_rad, res.q)


def _point_names(name: str, angle_rad: np.ndarray) -> list[str]:
    return [f"{name} @ {a:.1f} deg" for a in np.degrees(angle_rad).tolist()]


def compensated_knots_batch(calibrated: RobotModel, knots: list[CircleKnots], centres_mm,
                            radius_mm: float, tool_rpy_deg=(180.0, 0.0, 0.0),
                            plane: str = "xy", *, names=None) -> list[CircleKnots]:
    """:func:`compensated_knots` of several circles, bit for bit, with the coarse seeds
    and the compensation each one batch over the circles (as :func:`circle_knots_batch`:
    no random restarts in the batches; a circle with a point they leave unsolved or not
    ok is compensated again on its own, which also raises its error)."""
    centres = np.asarray(centres_mm, dtype=float).reshape(-1, 3)
    n_c = len(knots)
    names = [f"circle {i + 1}" for i in range(n_c)] if names is None else list(names)
    if centres.shape[0] != n_c or len(names) != n_c:
        raise InputError(f"compensated_knots_batch: {n_c} knot sets, {centres.shape[0]} "
                         f"centres and {len(names)} names; give one of each per circle.")
    if n_c == 0:
        return []
    rpy = np.radians(tool_rpy_deg)
    poses = [tool_poses(circle_points(c, radius_mm, kn.angle_rad, plane), rpy)
             for kn, c in zip(knots, centres, strict=True)]
    alone = np.zeros(n_c, bool)
    idxs = [_coarse_indices(kn.angle_rad.size) for kn in knots]
    coarse = [i for i in range(n_c) if idxs[i] is not None]
    starts = [kn.q for kn in knots]
    if coarse:
        res = solve_ik_detailed(calibrated, np.concatenate([poses[i][idxs[i]] for i in coarse]),
                                np.concatenate([knots[i].q[idxs[i]] for i in coarse]),
                                restarts=0)
        for i, rows in zip(coarse, _split_rows([idxs[i].size for i in coarse]), strict=True):
            alone[i] = not res.converged[rows].all()
            starts[i] = _spline_seeds(knots[i].q, knots[i].angle_rad, idxs[i], res.q[rows],
                                      res.converged[rows])
    big = compensate_poses(calibrated, np.concatenate(poses),
                           np.concatenate([kn.q for kn in knots]), max_correction_deg=None,
                           names=[p for kn, nm in zip(knots, names, strict=True)
                                  for p in _point_names(nm, kn.angle_rad)],
                           q_start=np.concatenate(starts), restarts=0)
    out = []
    for i, rows in enumerate(_split_rows([kn.angle_rad.size for kn in knots])):
        if alone[i] or not big.ok[rows].all():
            out.append(compensated_knots(calibrated, knots[i], centres[i], radius_mm,
                                         tool_rpy_deg, plane, names[i]))
        else:
            out.append(CircleKnots(knots[i].angle_rad, big.q[rows]))
    return out


def _split_rows(sizes: list[int]) -> list[np.ndarray]:
    """Row indices of consecutive blocks of the given sizes."""
    return np.split(np.arange(int(np.sum(sizes))), np.cumsum(sizes)[:-1])


def commanded_circle(motion: CircleMotion, knots: CircleKnots):
    """The controller's trajectory for ``motion``: (times (N,) s, bar angle (N,) rad,
    q_cmd (N, n) rad, on_arc (N,) bool)."""
    t, angle, on_arc = motion.schedule()
    return t, angle, knots.interpolate(angle), on_arc
