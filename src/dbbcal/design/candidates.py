"""Candidate circles for campaign design, each checked to be runnable on the robot.

A candidate is one circle about one pivot (centre-ball placement): plane, tool
orientation, bar length and the arc it can run (:func:`~.design_geometry.planned_arc`).
Its poses, one every ``step_deg`` of bar angle, come from the nominal inverse kinematics
(solved to 1e-9 mm, seeded by the solution at the pivot, so one circle stays on one
branch), and it is kept only if every pose passes every check of :class:`DesignOptions`:

* **reach and joint limits**: the IK converged inside the limits, with ``joint_margin_deg``
  to spare, and no joint moves more than 20 deg between neighbouring poses (no branch
  change on the circle);
* **singularity margin**: the inverse condition number of the joint Jacobian (angular rows
  times the reach ``R``, so that they weigh like millimetres) is at least
  ``singularity_margin``;
* **floor**: the pivot at least ``pivot_min_height_mm`` above the floor, the tool ball at
  least ``ball_floor_clearance_mm``, joint origins 2..n at least ``link_radius_mm``;
* **bar clearance**: the bar, from the pivot to ``ball_clear_mm`` before the tool ball,
  and the pivot's stand (vertical, floor to pivot) keep ``link_radius_mm + bar_radius_mm``
  from the arm's links (capsules between joint-frame origins) and
  ``tool_radius_mm + bar_radius_mm`` from the tool (wrist to ball);
* **bar stroke**: the readings stay within ``stroke_mm`` of the nominal length: four
  standard deviations of the predicted reading change round the circle under the prior
  geometric errors (``prior_length_mm``, ``prior_angle_deg`` per parameter, first order,
  relative to the reading at the teach pose: the pivot is taught with the tool vertical,
  ``TEACH_RPY_DEG``, or with the circle's own orientation where vertical is out of
  reach) plus three set-up errors (``setup_sigma_mm``) must be below it. Four rather than
  three: a campaign of 16 circles has 16 chances to reach the tail.

Every candidate also carries its observation rows: per pose ``e^T dp/dparam`` (the bar
direction ``e`` times the position Jacobian, the DBB reading's gradient), with angle
columns divided by ``R`` (column scaling as in the identifiability analysis), weighted by
``sqrt(readings per pose) / noise_mm``; and the centre-ball columns ``-e^T``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from dbbcal.campaign.joints import default_seeds as _default_seeds
from dbbcal.design.setup_geometry import (
    Volume,
    arc_angles_deg,
    link_segments,
    planned_arc,
    segment_distances,
)
from dbbcal.kinematics.circle_paths import circle_points, plane_frame, tool_poses
from dbbcal.kinematics.fk import fk_frames
from dbbcal.kinematics.ik import solve_ik_detailed
from dbbcal.kinematics.jacobian import joint_jacobian_from_frames, position_jacobian

__all__ = ["DEFAULT_TOOLS_DEG", "Candidate", "DesignOptions", "design_seeds", "generate_candidates",
           "reading_gradients"]

DEFAULT_TOOLS_DEG = ((180.0, 0.0, 0.0), (180.0, 0.0, 90.0), (180.0, 0.0, -90.0),
                     (180.0, 0.0, 180.0), (150.0, 0.0, 0.0), (-150.0, 0.0, 0.0),
                     (180.0, 30.0, 0.0), (180.0, -30.0, 0.0))
"""Tool orientations tried at each pivot (roll, pitch, yaw, deg): vertical with four yaws,
and tilted 30 deg about x and about y."""
TEACH_RPY_DEG = (180.0, 0.0, 0.0)
"""Tool orientation the pivot is taught with (the centre ball placed): vertical."""


@dataclass
class DesignOptions:
    """Everything the design needs (mm, deg). See the module docstring for the checks."""

    bar_lengths_mm: tuple[float, ...] = (150.0,)
    max_setups: int = 4
    min_setups: int = 3
    """Fewest pivot placements (more pivots make the set-ups' centres and the planes
    differ more; ``dbbcal calibrate`` cross-validates with folds blocked within set-ups
    below 8 set-ups, so any number can be validated)."""
    max_circles: int = 16
    pivot_cost: float = 5.0
    circle_cost: float = 1.0
    volume: Volume | None = None
    pivot_grid: tuple[int, int, int] = (3, 3, 3)
    planes: tuple[str, ...] = ("xy", "yz", "zx")
    tools_deg: tuple[tuple[float, float, float], ...] = DEFAULT_TOOLS_DEG
    vertical_span_deg: float = 220.0
    step_deg: float = 5.0
    readings_per_deg: float = 1.0
    floor_z_mm: float = 0.0
    pivot_min_height_mm: float = 50.0
    ball_floor_clearance_mm: float = 30.0
    link_radius_mm: float = 50.0
    tool_radius_mm: float = 20.0
    bar_radius_mm: float = 10.0
    ball_clear_mm: float = 40.0
    singularity_margin: float = 0.01
    joint_margin_deg: float = 1.0
    stroke_mm: float = 1.0
    prior_length_mm: float = 0.2
    prior_angle_deg: float = 0.03
    setup_sigma_mm: float = 0.005
    noise_mm: float = 0.35e-3
    max_std_mm: float = 0.01
    consider: str = "joint"
    validation_points: int = 200
    validation_tilt_deg: float = 30.0
    both_directions: bool = True
    """Run every chosen circle both ways (:mod:`dbbcal.design.validation`)."""
    correlation_deg: float = 45.0
    """Correlation of the non-geometric misfit along a circle assumed by the fold check,
    deg of bar angle (measured campaigns of the virtual cell show 25-50 deg,
    docs/method.md; the longer keeps fewer, longer held-out arcs)."""
    max_validation_circles: int = 8
    """Most circles the fold check may add to make every fold determine the plan."""
    seed: int = 0
    rejected: dict = field(default_factory=dict)


@dataclass
class Candidate:
    """One runnable candidate circle (mm, deg; ``q`` rad) and its observation rows."""

    pivot: int
    centre_mm: np.ndarray
    plane: str
    frame: np.ndarray
    tool_rpy_deg: np.ndarray
    bar_length_mm: float
    start_deg: float
    span_deg: float
    direction: str
    angles_deg: np.ndarray
    q: np.ndarray
    rows: np.ndarray          # (K, P) weighted, scaled reading gradients
    centre_rows: np.ndarray   # (K, 3) weighted centre-ball gradients
    n_readings: int
    min_clearance_mm: float = 0.0
    stroke_used_mm: float = 0.0

    @cached_property
    def info(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(A, B, C) = (R^T R, R^T N, N^T N) for rows R and centre rows N (computed on
        first use; the rows are not changed after the candidate is made)."""
        r, n = self.rows, self.centre_rows
        return r.T @ r, r.T @ n, n.T @ n


def design_seeds(model) -> list[np.ndarray]:
    """Deterministic IK seeds: first the tool-vertical, wrist-flipped configuration in
    front of a 6R arm (q = 0, -44.7, 12, 0, 33.3, 90 deg: the paper's branch on the EPSON
    preset, q4 = 0), then the campaign reader's seeds."""
    first = np.zeros(model.n_joints)
    pat = np.radians([0.0, -44.7, 12.0, 0.0, 33.3, 90.0])
    k = min(model.n_joints, pat.size)
    first[:k] = pat[:k]
    return [first, *_default_seeds(model)]


def _reject(opts: DesignOptions, why: str, n: int = 1) -> None:
    opts.rejected[why] = opts.rejected.get(why, 0) + int(n)


def generate_candidates(model, opts: DesignOptions, columns: np.ndarray, reach_mm: float
                        ) -> tuple[np.ndarray, list[Candidate]]:
    """Pivots (K, 3) mm and the candidate circles that pass every check.

    ``columns`` are the considered parameter indices, ``reach_mm`` the length ``R``
    scaling angle columns and the Jacobian's angular rows. The counts of rejected
    candidates by reason are added to ``opts.rejected``.
    """
    pivots = opts.volume.grid(opts.pivot_grid)
    low = opts.floor_z_mm + opts.pivot_min_height_mm
    if np.any(pivots[:, 2] < low):
        _reject(opts, "pivot below the floor + stand height", int(np.sum(pivots[:, 2] < low)))
        pivots = pivots[pivots[:, 2] >= low]
    lim = np.asarray(model.limits, float)
    margin = np.radians(opts.joint_margin_deg)
    scale = np.where(model.is_length[columns], 1.0, 1.0 / reach_mm)
    prior = np.where(model.is_length[columns], opts.prior_length_mm,
                     np.radians(opts.prior_angle_deg))
    w = np.sqrt(opts.readings_per_deg * opts.step_deg) / opts.noise_mm
    seeds = design_seeds(model)
    out: list[Candidate] = []
    for k, c in enumerate(pivots):
        solved: dict[bytes, np.ndarray | None] = {}    # the teach pose is a tool pose too
        q_teach = _solve_one(model, tool_poses(c[None], np.radians(TEACH_RPY_DEG)), seeds,
                             solved)
        for rpy in opts.tools_deg:
            rpy = np.asarray(rpy, float)
            centre_pose = tool_poses(c[None], np.radians(rpy))
            q_c = _solve_one(model, centre_pose, seeds, solved)
            if q_c is None:
                _reject(opts, "pivot pose out of reach", len(opts.planes) * len(
                    opts.bar_lengths_mm))
                continue
            specs, poses = [], []
            for plane in opts.planes:
                frame = plane_frame(plane)
                start, span = planned_arc(frame, opts.vertical_span_deg, "ccw")
                ang = arc_angles_deg(start, span, "ccw", opts.step_deg)
                for L in opts.bar_lengths_mm:
                    pts = circle_points(c, L, np.radians(ang), frame)
                    specs.append((plane, frame, float(L), start, span, ang, pts))
                    poses.append(tool_poses(pts, np.radians(rpy)))
            allp = np.concatenate(poses)
            res = solve_ik_detailed(model, allp, q_c[None], restarts=0, diagnose=False)
            frames, tool = fk_frames(model, res.q)
            jj = joint_jacobian_from_frames(model, frames, tool)            # (N, 6, n)
            jj[:, 3:] *= reach_mm
            sv = np.linalg.svd(jj, compute_uv=False)
            inv_cond = sv[:, -1] / sv[:, 0]
            starts, ends = link_segments(frames, tool)
            i0 = 0
            for (plane, frame, L, start, span, ang, pts), ps in zip(specs, poses, strict=True):
                sl = slice(i0, i0 + len(ps))
                i0 += len(ps)
                cand = _check(model, opts, k, c, rpy, plane, frame, L, start, span, ang, pts,
                              res.q[sl], res.converged[sl], inv_cond[sl], starts[sl],
                              ends[sl], lim, margin, columns, scale, prior, w,
                              q_c if q_teach is None else q_teach)
                if cand is not None:
                    out.append(cand)
    return pivots, out


def _solve_one(model, pose, seeds, solved: dict | None = None):
    """Nominal IK of one pose (1, 4, 4) from the first seed that converges, or None.

    ``solved`` optionally keeps the answers by the pose's bytes (for the same ``seeds``):
    a pose met again is not solved again (the same solve would give the same bits)."""
    key = pose.tobytes()
    if solved is not None and key in solved:
        return solved[key]
    q = None
    for s in seeds:
        r = solve_ik_detailed(model, pose, s[None], restarts=0, diagnose=False)
        if r.converged[0]:
            q = r.q[0]
            break
    if solved is not None:
        solved[key] = q
    return q


def reading_gradients(model, q, q_teach, e, columns) -> tuple[np.ndarray, np.ndarray]:
    """DBB reading gradients ``e_i^T dp/dparam`` (K, P) at poses ``q`` (K, n) with unit bar
    directions ``e`` (K, 3), and the same directions times the position Jacobian at the
    teach pose ``q_teach`` (n,) (K, P); columns ``columns``, mm per mm or per rad."""
    _, jac = position_jacobian(model, np.vstack([q_teach[None], q]), columns=columns)
    jac_c, jac = jac[:, :, 0], jac[:, :, 1:]                          # (3, P), (3, P, K)
    return np.einsum("ik,ipk->kp", e.T, jac), e @ jac_c


def _check(model, opts, k, c, rpy, plane, frame, L, start, span, ang, pts, q, ok, inv_cond,
           starts, ends, lim, margin, columns, scale, prior, w, q_c):
    if not ok.all():
        return _reject(opts, "out of reach or joint limit")
    if np.abs(np.diff(q, axis=0)).max() > np.radians(20.0):
        return _reject(opts, "branch change on the circle")
    if np.any(q < lim[:, 0] + margin) or np.any(q > lim[:, 1] - margin):
        return _reject(opts, "within the joint-limit margin")
    if inv_cond.min() < opts.singularity_margin:
        return _reject(opts, "near a singularity")
    fz = opts.floor_z_mm
    if pts[:, 2].min() < fz + opts.ball_floor_clearance_mm:
        return _reject(opts, "tool ball too near the floor")
    if starts[:, 1:, 2].min() < fz + opts.link_radius_mm:
        return _reject(opts, "arm too near the floor")
    # bar: pivot to ball_clear before the ball; stand: floor to pivot
    e = (pts - c) / L
    bar_end = pts - opts.ball_clear_mm * e
    bar0 = np.broadcast_to(c, pts.shape)
    stand0 = np.broadcast_to([c[0], c[1], fz], pts.shape)
    need = np.full(starts.shape[1], opts.link_radius_mm + opts.bar_radius_mm)
    need[-1] = opts.tool_radius_mm + opts.bar_radius_mm
    d_bar = segment_distances(bar0[:, None], bar_end[:, None], starts, ends)
    d_stand = segment_distances(stand0[:, None], bar0[:, None], starts, ends)
    gap = np.minimum(d_bar, d_stand) - need
    if gap.min() < 0:
        return _reject(opts, "bar or stand meets the arm")
    # observation rows and the stroke check
    g, g_teach = reading_gradients(model, q, q_c, e, columns)
    sd = np.sqrt(((g - g_teach) * prior) ** 2 @ np.ones(len(columns)))
    used = 4.0 * float(sd.max()) + 3.0 * opts.setup_sigma_mm
    if used > opts.stroke_mm:
        return _reject(opts, "bar stroke exceeded")
    n_read = max(1, round(opts.readings_per_deg * span))
    return Candidate(pivot=k, centre_mm=c.copy(), plane=plane, frame=frame,
                     tool_rpy_deg=rpy.copy(), bar_length_mm=L, start_deg=start,
                     span_deg=span, direction="ccw", angles_deg=ang, q=q.copy(),
                     rows=g * scale * w, centre_rows=-e * w, n_readings=n_read,
                     min_clearance_mm=float(gap.min()), stroke_used_mm=used)
