"""The predicted change over the workspace: how far the calibrated model moves the tool
from where the nominal model puts it, on a grid over the campaign's circles.

For each grid point p (in the plane of the circles, at their mean height, tool
orientation of the first circle) the nominal inverse kinematics gives the joints q with
``FK_nominal(q) = p``; the change is ``FK_calibrated(q) - p`` (mm): the correction that
compensation applies there, and the error the calibrated model attributes to the robot
at that pose. Grid points the nominal IK cannot reach (or that leave the joint limits)
are NaN.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dbbcal.kinematics.circle_paths import tool_poses
from dbbcal.kinematics.fk import fk_positions
from dbbcal.kinematics.ik import solve_ik_detailed
from dbbcal.metrology.circle_io import plane_axes
from dbbcal.reprs import compact_repr

__all__ = ["WorkspaceChange", "workspace_change"]


@dataclass(frozen=True)
class WorkspaceChange:
    """``u_mm`` (nu,), ``v_mm`` (nv,) grid coordinates along the plane axes ``axes``
    (e.g. ``("x", "y")``) at ``height_mm`` on the normal axis; ``change_mm`` (nv, nu, 3)
    the change of the tool position (base frame), NaN where unreachable; ``centres_mm``
    (k, 2) the circle centres in the same coordinates."""

    __repr__ = compact_repr

    u_mm: np.ndarray
    v_mm: np.ndarray
    axes: tuple[str, str]
    height_mm: float
    change_mm: np.ndarray
    centres_mm: np.ndarray

    @property
    def magnitude_mm(self) -> np.ndarray:
        """(nv, nu) length of the change, mm."""
        return np.linalg.norm(self.change_mm, axis=-1)


def workspace_change(campaign, calibrated_model, n: int = 15) -> WorkspaceChange | None:
    """The predicted change on an ``n`` x ``n`` grid spanning the circles of ``campaign``
    (their centres' bounding box grown by the bar length) in their common plane; None when
    the circles do not share one plane (no single map shows them)."""
    camp = campaign.resolved()
    circles = list(camp.circles)
    planes = {c.plane for c in circles}
    if not circles or len(planes) != 1:
        return None
    iu, iv, iw = plane_axes(planes.pop())
    names = "xyz"
    C = np.array([c.centre_mm for c in circles], float)
    L = float(camp.bar_length_mm)
    u = np.linspace(C[:, iu].min() - L, C[:, iu].max() + L, n)
    v = np.linspace(C[:, iv].min() - L, C[:, iv].max() + L, n)
    w = float(C[:, iw].mean())
    U, V = np.meshgrid(u, v)
    pts = np.zeros((U.size, 3))
    pts[:, iu], pts[:, iv], pts[:, iw] = U.ravel(), V.ravel(), w
    nominal = camp.robot
    rpy = np.radians(circles[0].tool_rpy_deg)
    # seed every grid point with the joints of the nearest logged/IK circle sample
    allq = np.vstack([c.joints_rad for c in circles])
    allp = fk_positions(nominal, allq)[::7]
    near = np.concatenate([np.argmin(((pts[a:a + 8, None, :] - allp[None]) ** 2).sum(-1),
                                     axis=1)                 # 8 grid points at a time:
                           for a in range(0, pts.shape[0], 8)]) * 7   # (8, M, 3) at most
    # one restart, not eight: the grid's corners beyond reach fail on every restart and
    # cost 80 % of the time (EPSON example: the same 221 of 225 points with 8, 1 or 0)
    res = solve_ik_detailed(nominal, tool_poses(pts, rpy), allq[near], restarts=1)
    change = np.full((U.size, 3), np.nan)
    ok = np.asarray(res.converged, bool)
    if ok.any():
        change[ok] = fk_positions(calibrated_model, res.q[ok]) - pts[ok]
    return WorkspaceChange(u, v, (names[iu], names[iv]), w, change.reshape(n, n, 3),
                           C[:, [iu, iv]])
