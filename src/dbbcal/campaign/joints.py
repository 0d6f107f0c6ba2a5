"""Nominal joint commands of a campaign's tests: inverse kinematics along a path.

A circle's commanded points are ``centre + L (cos a u + sin a v)`` in its plane (bar
angle ``a``, plane axes ``u, v``), a line's ``origin + target * direction``; both are
solved with the nominal model's inverse kinematics, continuously along the path.
"""

from __future__ import annotations

import numpy as np

from dbbcal.errors import InputError, UnreachableError
from dbbcal.kinematics.circle_paths import circle_points, tool_poses
from dbbcal.kinematics.ik import solve_ik_detailed

__all__ = ["circle_joints", "circle_points", "default_seeds", "line_joints"]


def default_seeds(model) -> list[np.ndarray]:
    """Deterministic IK seeds: zeros, then elbow-up/down wrist-bent patterns."""
    n = model.n_joints
    seeds = [np.zeros(n)]
    for pat in ([0, -30, 60, 0, 60, 0], [0, 30, -60, 0, -60, 0], [0, -45, 90, 0, 45, 0],
                [0, -90, 90, 0, -90, 0], [0, 45, 45, 0, 90, 0]):
        s = np.zeros(n)
        k = min(n, len(pat))
        s[:k] = np.radians(pat[:k])
        seeds.append(s)
    return seeds


def _ik_points(model, poses: np.ndarray, seed_rad, what: str, source: str) -> np.ndarray:
    """Nominal IK of (N, 4, 4) poses along a continuous path: (N, n) rad.

    The first pose is solved from the seed (or a list of deterministic seeds), the rest
    in one batch seeded by that solution; if the batch jumps between branches (a joint
    step above 30 deg between neighbours) the path is re-solved point by point.
    """
    seeds = [np.asarray(seed_rad, float)] if seed_rad is not None else default_seeds(model)
    first = None
    for s in seeds:
        r = solve_ik_detailed(model, poses[:1], s[None, :])
        if r.converged[0]:
            first = r.q[0]
            break
    if first is None:
        raise InputError(
            f"{source}: {what}: the first commanded point {np.round(poses[0, :3, 3], 3).tolist()} "
            f"mm cannot be reached with the tool orientation given ({r.reasons[0]}); move the "
            "centre into the robot's reach, change tool_rpy or give ik_seed_deg.")
    r = solve_ik_detailed(model, poses, np.broadcast_to(first, (len(poses), model.n_joints)))
    q = r.q
    jump = np.abs(np.diff(q, axis=0)).max() if len(q) > 1 else 0.0
    if not r.converged.all() or jump > np.radians(30.0):
        try:
            q = model.ik(poses, first, path=True)
        except UnreachableError as exc:
            shown = ", ".join(
                f"sample {i} at {np.round(poses[i, :3, 3], 3).tolist()} mm ({why})"
                for i, why in zip(exc.indices[:5], exc.reasons[:5], strict=False))
            raise InputError(
                f"{source}: {what}: {len(exc.indices)} commanded point(s) out of reach: "
                f"{shown}. Move the centre into the robot's reach or shorten the bar.") from None
    return q


def circle_joints(model, centre_mm, bar_length_mm: float, angle_rad, tool_rpy_rad,
                  plane="xy", seed_rad=None, name: str = "circle",
                  source: str = "<memory>") -> np.ndarray:
    """Nominal joint commands (N, n) rad for the commanded points of a circle.

    Points ``centre + L (cos a u + sin a v)`` in ``plane`` (a name or a (3, 3) frame) at
    bar angles ``angle_rad`` (N,), tool orientation ``tool_rpy_rad`` (3,). Raises
    InputError naming the circle if a point is out of reach.
    """
    pts = circle_points(centre_mm, bar_length_mm, np.asarray(angle_rad, float), plane)
    poses = tool_poses(pts, np.asarray(tool_rpy_rad, float))
    return _ik_points(model, poses, seed_rad, f"circle {name!r}", source)


def line_joints(model, line, seed_rad=None, source: str = "<memory>") -> np.ndarray:
    """Nominal joint commands (M, n) rad for the commanded points of an interferometer line
    (a :class:`~dbbcal.campaign.campaign.LineTest`)."""
    poses = tool_poses(line.commanded_points(), np.radians(line.tool_rpy_deg))
    return _ik_points(model, poses, seed_rad, f"line {line.name!r}", source)
