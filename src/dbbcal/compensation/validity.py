"""The validity domain of a calibration: what its campaign covered, and programs outside it.

A model identified from ball-bar circles is checked only where the circles ran: in their
planes, at their heights, over the area their tool-ball points swept, with the tool
orientations and joint configurations used. Elsewhere the identified combinations may
extrapolate badly (a horizontal-plane campaign says little about vertical motion).
:func:`validity_domain` summarises a campaign; :func:`check_program` names each row outside.

What a domain holds (all from the *commanded* tool-ball points and joints of the circles;
interferometer lines are not included)
------------------------------------------------------------------------------------------
* per circle-plane kind (``xy``, ``yz``, ``zx``): the range of the plane-normal coordinate
  (z for ``xy``, x for ``yz``, y for ``zx``) and the 2-D convex hull of the in-plane
  coordinates (``xy``: (x, y); ``yz``: (y, z); ``zx``: (z, x)), mm, with vertices
  dropped while the polygon moves inwards by at most 0.5 mm (1/20 of the default margin);
* the distinct tool orientations ``[roll, pitch, yaw]`` deg;
* the distinct bar lengths, mm (circle radii; recorded, not checked);
* per joint the range of the joint commands, deg (mm for a prismatic joint).

A program point is inside when, for at least one plane kind, its normal coordinate lies
within the height range widened by ``height_margin_mm`` and its in-plane coordinates lie
within ``extent_margin_mm`` of the hull; its tool orientation is within
``tool_tolerance_deg`` (rotation angle) of a campaign orientation; and every joint lies
within its campaign range widened by ``joint_margin_deg``. A program whose points span a
plane (spread along its least principal direction at most ``height_margin_mm`` rms and
along the second more than ``extent_margin_mm`` rms) is also checked as a whole: its plane
normal must lie within ``plane_tolerance_deg`` of a campaign plane normal.

Default margins (10 mm in height and extent, 5 deg in tool and plane orientation, 10 deg in
joints) are judgments, not derived bounds; docs/method.md section 5 says why. Inside means
"where the campaign tested the model", not a guarantee.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from dbbcal.campaign.validity_domain import (  # the type and its form: re-exported
    PLANE_AXES,
    PlaneCoverage,
    ValidityDomain,
    plane_hull,
)
from dbbcal.compensation.observed_kinds import observation_kinds  # re-exported
from dbbcal.kinematics.transforms import xyz_rpy_to_matrix

__all__ = [
    "PlaneCoverage",
    "ProgramCheck",
    "ValidityDomain",
    "check_program",
    "check_rows",
    "observation_kinds",
    "validity_domain",
]

_AXIS = "xyz"

# ---------------------------------------------------------------------------- building
def _distinct_orientations(rpys: list[np.ndarray]) -> tuple[tuple[float, float, float], ...]:
    """Distinct tool orientations (rotation angle between them above 1e-6 deg)."""
    kept: list[np.ndarray] = []
    mats: list[np.ndarray] = []
    for r in rpys:
        m = _rpy_matrix(r)
        if all(_angle_between(m, k) > math.radians(1e-6) for k in mats):
            kept.append(r)
            mats.append(m)
    return tuple(tuple(float(v) for v in r) for r in kept)


def _rpy_matrix(rpy_deg) -> np.ndarray:
    """Rotation ``Rz(yaw) Ry(pitch) Rx(roll)`` of ``[roll, pitch, yaw]`` deg (as campaigns)."""
    return xyz_rpy_to_matrix((0.0, 0.0, 0.0), np.radians(np.asarray(rpy_deg, float)))[:3, :3]


def _angle_between(a: np.ndarray, b: np.ndarray) -> float:
    """Rotation angle (rad) of ``a^T b`` for rotation matrices (..., 3, 3)."""
    c = (np.trace(np.swapaxes(a, -1, -2) @ b, axis1=-2, axis2=-1) - 1.0) / 2.0
    return np.arccos(np.clip(c, -1.0, 1.0))


def _circle_bar_length(campaign, circle) -> float:
    own = getattr(circle, "bar_length_mm", None)  # campaigns with a bar length per circle
    return float(own) if own else float(campaign.bar_length_mm)


def validity_domain(campaign, *, height_margin_mm: float = 10.0,
                    extent_margin_mm: float = 10.0, tool_tolerance_deg: float = 5.0,
                    plane_tolerance_deg: float = 5.0,
                    joint_margin_deg: float = 10.0) -> ValidityDomain:
    """The :class:`ValidityDomain` of ``campaign``'s circles (joints resolved by the
    nominal inverse kinematics where the data have none). Margins as in the module
    docstring."""
    if not campaign.circles:
        raise ValueError(f"{campaign.source}: no circles; a validity domain needs circles")
    if any(c.joints_rad is None for c in campaign.circles):
        campaign = campaign.resolved()
    per_plane: dict[str, list[np.ndarray]] = {}
    counts: dict[str, int] = {}
    rpys, bars, joints = [], [], []
    for c in campaign.circles:
        L = _circle_bar_length(campaign, c)
        per_plane.setdefault(c.plane, []).append(c.commanded_points(L))
        counts[c.plane] = counts.get(c.plane, 0) + 1
        rpys.append(np.asarray(c.tool_rpy_deg, float))
        bars.append(L)
        joints.append(c.joints_rad)
    planes = []
    for plane in sorted(per_plane):
        u, v, n = PLANE_AXES[plane]
        pts = np.vstack(per_plane[plane])
        planes.append(PlaneCoverage(plane, (float(pts[:, n].min()), float(pts[:, n].max())),
                                    plane_hull(pts[:, [u, v]]), counts[plane]))
    q = np.vstack(joints)
    prismatic = tuple(bool(b) for b in campaign.robot.prismatic)
    shown = np.where(np.array(prismatic), q, np.degrees(q))
    return ValidityDomain(
        planes=tuple(planes), tool_rpy_deg=_distinct_orientations(rpys),
        bar_lengths_mm=tuple(sorted(set(bars))),
        joint_range=tuple((float(lo), float(hi))
                          for lo, hi in zip(shown.min(axis=0), shown.max(axis=0), strict=True)),
        height_margin_mm=height_margin_mm, extent_margin_mm=extent_margin_mm,
        tool_tolerance_deg=tool_tolerance_deg, plane_tolerance_deg=plane_tolerance_deg,
        joint_margin_deg=joint_margin_deg, prismatic=prismatic)


# ---------------------------------------------------------------------------- checking
def _outside_hull(uv: np.ndarray, hull: np.ndarray) -> np.ndarray:
    """(N,) distance of (N, 2) points outside a convex polygon (0 inside), mm."""
    if len(hull) == 1:
        return np.linalg.norm(uv - hull[0], axis=1)
    segs = [(hull[0], hull[1])] if len(hull) == 2 else [
        (hull[i], hull[(i + 1) % len(hull)]) for i in range(len(hull))]
    dist = np.full(len(uv), np.inf)
    inside = np.ones(len(uv), bool) if len(hull) >= 3 else np.zeros(len(uv), bool)
    for a, b in segs:
        ab = b - a
        t = np.clip(((uv - a) @ ab) / (ab @ ab), 0.0, 1.0)
        dist = np.minimum(dist, np.linalg.norm(uv - (a + t[:, None] * ab), axis=1))
        cross = ab[0] * (uv[:, 1] - a[1]) - ab[1] * (uv[:, 0] - a[0])
        inside &= cross >= 0.0          # counter-clockwise: interior on the left
    return np.where(inside, 0.0, dist)


def _f1(v: float) -> str:
    """One decimal, without a negative zero."""
    s = f"{v:.1f}"
    return "0.0" if s == "-0.0" else s


def _fmt_rpy(t) -> str:
    return "[" + ", ".join(f"{v:g}" for v in t) + "]"


@dataclass(frozen=True)
class ProgramCheck:
    """Outcome of :func:`check_rows`.

    ``plane`` the program-level reason ("" if none); ``outside`` the indices of every row
    outside; ``rows`` (row index, reasons) for the first ``limit`` of them (all without a
    limit), in order.
    """

    plane: str
    outside: tuple[int, ...]
    rows: tuple[tuple[int, str], ...]

    @property
    def inside(self) -> bool:
        return not self.plane and not self.outside

    def messages(self, labels: Sequence[str]) -> list[str]:
        """The program-level reason (if any), then ``"<label>: <reasons>"`` per row."""
        return ([self.plane] if self.plane else []) + [f"{labels[i]}: {r}" for i, r in self.rows]


def check_program(domain: ValidityDomain, model, q, names: Sequence[str] | None = None,
                  ) -> list[str]:
    """Every row of the joint program ``q`` (N, n) rad outside ``domain``, with why.

    ``model`` gives the tool-ball point and tool orientation of each row (its forward
    kinematics; pass the nominal robot the program was written for). Returns one string
    per row outside (``"<name>: height ...; tool tilt ..."``, reasons ``height``,
    ``extent``, ``tool tilt``, ``joint range``) and, first, one for the program as a whole
    if it moves in a plane of another orientation (``plane orientation``); empty when
    every row is inside. Rows are named by ``names`` (default ``row 1``, ``row 2``, ...).
    """
    q = np.atleast_2d(np.asarray(q, dtype=float))
    labels = list(names) if names is not None else [f"row {i + 1}" for i in range(len(q))]
    if len(labels) != len(q):
        raise ValueError(f"{len(labels)} names for {len(q)} rows")
    return check_rows(domain, model, q).messages(labels)


def check_rows(domain: ValidityDomain, model, q, limit: int | None = None) -> ProgramCheck:
    """As :func:`check_program`, structured (a :class:`ProgramCheck`); the reasons are
    formatted for the first ``limit`` rows outside only (all are counted)."""
    q = np.atleast_2d(np.asarray(q, dtype=float))
    n_pts = q.shape[0]
    T = model.fk(q)
    p, R = T[:, :3, 3], T[:, :3, :3]
    cols = np.arange(n_pts)

    # position: inside if some plane kind holds it in height and extent; the reason names
    # the plane kind that comes nearest
    covs = domain.planes
    dh = np.empty((len(covs), n_pts))
    de = np.empty((len(covs), n_pts))
    for k, cov in enumerate(covs):
        u, v, n = PLANE_AXES[cov.plane]
        lo, hi = cov.height_mm
        dh[k] = np.maximum(lo - p[:, n], 0.0) + np.maximum(p[:, n] - hi, 0.0)
        de[k] = _outside_hull(p[:, [u, v]], np.array(cov.hull_mm))
    bh = np.maximum(dh - domain.height_margin_mm, 0.0)
    be = np.maximum(de - domain.extent_margin_mm, 0.0)
    near = np.argmin(bh + be, axis=0)
    h_out, e_out, e_mm = bh[near, cols] > 0, be[near, cols] > 0, de[near, cols]

    # tool orientation: rotation angle to the nearest campaign orientation
    mats = np.array([_rpy_matrix(t) for t in domain.tool_rpy_deg])
    ang = np.degrees(_angle_between(mats[None], R[:, None]))          # (N, K)
    k_near = np.argmin(ang, axis=1)
    a_near = ang[cols, k_near]
    t_out = a_near > domain.tool_tolerance_deg
    tilt = np.degrees(np.arccos(np.clip(
        np.einsum("ni,ni->n", R[:, :, 2], mats[k_near][:, :, 2]), -1.0, 1.0)))

    # joint ranges
    j_out = np.zeros((n_pts, q.shape[1]), bool)
    prism = list(domain.prismatic or [False] * q.shape[1])
    shown = q
    if domain.joint_range and len(domain.joint_range) == q.shape[1]:
        shown = np.where(np.array(prism, bool), q, np.degrees(q))
        rng = np.array(domain.joint_range)
        m = domain.joint_margin_deg
        j_out = (shown < rng[:, 0] - m) | (shown > rng[:, 1] + m)

    outside = np.flatnonzero(h_out | e_out | t_out | j_out.any(axis=1))
    rows = []
    rpys = [_fmt_rpy(t) for t in domain.tool_rpy_deg]
    for i in (outside if limit is None else outside[:limit]).tolist():
        parts = []
        cov = covs[int(near[i])]
        u, v, n = PLANE_AXES[cov.plane]
        lo, hi = cov.height_mm
        if h_out[i]:
            at = f"{lo:.1f} mm" if lo == hi else f"{lo:.1f}..{hi:.1f} mm"
            parts.append(f"height: {_AXIS[n]} = {_f1(p[i, n])} mm, the {cov.plane} circles "
                         f"ran at {_AXIS[n]} = {at} (+-{domain.height_margin_mm:g} mm)")
        if e_out[i]:
            parts.append(f"extent: ({_AXIS[u]}, {_AXIS[v]}) = ({_f1(p[i, u])}, "
                         f"{_f1(p[i, v])}) mm is {e_mm[i]:.1f} mm outside the area the "
                         f"{cov.plane} circles swept (margin {domain.extent_margin_mm:g} mm)")
        if t_out[i]:
            parts.append(f"tool tilt: orientation {a_near[i]:.1f} deg (tool axis "
                         f"{tilt[i]:.1f} deg) from the nearest campaign orientation rpy "
                         f"{rpys[int(k_near[i])]} deg (tolerance "
                         f"{domain.tool_tolerance_deg:g} deg)")
        if j_out[i].any():
            js = ", ".join(
                f"q{j + 1} = {_f1(shown[i, j])} {'mm' if prism[j] else 'deg'}, the campaign "
                f"used {domain.joint_range[j][0]:.1f}..{domain.joint_range[j][1]:.1f}"
                for j in np.flatnonzero(j_out[i]).tolist())
            parts.append(f"joint range: {js} (+-{domain.joint_margin_deg:g})")
        rows.append((i, "; ".join(parts)))
    return ProgramCheck(_plane_orientation(domain, p), tuple(outside.tolist()), tuple(rows))


def _plane_orientation(domain: ValidityDomain, p: np.ndarray) -> str:
    """The program-level reason if its points span a plane not parallel to a campaign's."""
    if len(p) < 3:
        return ""
    centred = p - p.mean(axis=0)
    _, s, vt = np.linalg.svd(centred, full_matrices=False)
    rms = s / math.sqrt(len(p))
    if not (rms[2] <= domain.height_margin_mm and rms[1] > domain.extent_margin_mm):
        return ""
    normal = vt[2]
    angles = {cov.plane: math.degrees(math.acos(min(1.0, abs(float(normal[PLANE_AXES[
        cov.plane][2]]))))) for cov in domain.planes}
    near = min(angles, key=angles.get)
    if angles[near] <= domain.plane_tolerance_deg:
        return ""
    nrm = ", ".join(f"{v:.3f}" for v in normal)
    return (f"program: plane orientation: it moves in a plane with normal ({nrm}), "
            f"{angles[near]:.1f} deg from the campaign's {near} planes (tolerance "
            f"{domain.plane_tolerance_deg:g} deg)")
