"""A stated sampling of a calibration's validity domain (issue 20 item 4).

The validity domain of the fit's readings
(:func:`dbbcal.identification.default_fit.validity_domain_of_readings`, a
:class:`~dbbcal.campaign.validity_domain.ValidityDomain`) records the box of the campaign's
tool positions and its tool orientations (roll, pitch, yaw to 1 deg).
:func:`domain_sampling` turns it into poses: a grid of :data:`GRID` points per
axis over the box (one, the middle, along an axis the box is flat in: extent below
:data:`FLAT_MM`), each with every recorded tool orientation, joints by the nominal
inverse kinematics started from the campaign's sample of that orientation nearest the
point; poses the arm cannot reach (within its joint limits) are dropped and counted.

The gauge (:func:`dbbcal.identification.gauge.fix_gauge`) fixes the rigid placement the
data do not determine over these poses, and the benchmarks score absolute error over
them.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from dbbcal.campaign.validity_domain import ValidityDomain
from dbbcal.kinematics.circle_paths import tool_poses
from dbbcal.kinematics.ik import solve_ik_detailed
from dbbcal.kinematics.transforms import matrix_to_rpy

__all__ = ["FLAT_MM", "GRID", "DomainSampling", "domain_sampling"]

GRID = 3
"""Grid points per axis of the domain's box (bounds and middle)."""

FLAT_MM = 1.0
"""An axis along which the box is thinner than this is sampled at its middle only (a
campaign at one height, for instance)."""


@dataclass
class DomainSampling:
    """Poses of the validity domain: ``q`` (M, n) rad, ``points_mm`` (M, 3) and
    ``rpy_deg`` (M, 3) their nominal tool positions and orientations, ``requested`` how
    many (point, orientation) pairs were tried."""

    q: np.ndarray = field(repr=False)
    points_mm: np.ndarray = field(repr=False)
    rpy_deg: np.ndarray = field(repr=False)
    requested: int
    counts: tuple[int, int, int]

    def to_json_dict(self) -> dict:
        return {"rule": f"a grid of {GRID} points per axis over the box of the campaign's "
                        f"tool positions (one point along an axis thinner than {FLAT_MM:g} "
                        "mm) times every recorded tool orientation, nominal inverse "
                        "kinematics from the campaign's nearest sample of that orientation; "
                        "unreachable poses dropped",
                "grid_counts": list(self.counts), "poses": int(self.q.shape[0]),
                "requested": int(self.requested),
                "tool_orientations": int(np.unique(self.rpy_deg, axis=0).shape[0])
                if self.q.size else 0}


def _grid(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, tuple[int, int, int]]:
    counts = tuple(1 if hi[k] - lo[k] < FLAT_MM else GRID for k in range(3))
    axes = [np.linspace(lo[k], hi[k], c) if c > 1 else np.array([0.5 * (lo[k] + hi[k])])
            for k, c in enumerate(counts)]
    g = np.meshgrid(*axes, indexing="ij")
    return np.stack([x.reshape(-1) for x in g], axis=1), counts


def domain_sampling(robot, q_samples: np.ndarray, domain: ValidityDomain,
                    max_orientations: int | None = None) -> DomainSampling:
    """The sampling of the module docstring for the nominal ``robot``, the campaign's
    sample joints ``q_samples`` (N, n) rad (the IK seeds) and its ``domain`` (with its
    ``positions_mm`` box), over the first ``max_orientations`` of its tool orientations
    (all: None)."""
    lo, hi = domain.positions_mm
    pts, counts = _grid(np.asarray(lo, float), np.asarray(hi, float))
    orients = np.asarray(domain.tool_rpy_deg[:max_orientations], float).reshape(-1, 3)
    frames = robot.fk(q_samples)
    step = max(1, len(frames) // 2000)
    sub_q, sub_f = q_samples[::step], frames[::step]
    rpy = np.round(np.degrees(np.array([matrix_to_rpy(f) for f in sub_f])))
    rpy[rpy <= -180.0] += 360.0
    targets, seeds, want_rpy = [], [], []
    for o in orients:
        mine = np.flatnonzero(np.all(rpy == o, axis=1))
        if not mine.size:
            continue
        pos = sub_f[mine, :3, 3]
        near = np.argmin(np.linalg.norm(pos[None] - pts[:, None], axis=2), axis=1)
        targets.append(tool_poses(pts, np.radians(o)))
        seeds.append(sub_q[mine[near]])
        want_rpy.append(np.broadcast_to(o, pts.shape))
    if not targets:
        n = robot.n_joints
        return DomainSampling(np.zeros((0, n)), np.zeros((0, 3)), np.zeros((0, 3)), 0, counts)
    tgt, seed = np.concatenate(targets), np.concatenate(seeds)
    r = solve_ik_detailed(robot, tgt, seed, restarts=0, diagnose=False)
    ok = r.converged
    return DomainSampling(r.q[ok], tgt[ok, :3, 3], np.concatenate(want_rpy)[ok],
                          int(tgt.shape[0]), counts)

