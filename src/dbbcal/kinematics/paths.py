"""Commanded tool paths: points on a test circle and tool poses holding an orientation."""

from __future__ import annotations

import numpy as np

from dbbcal.kinematics.transforms import xyz_rpy_to_matrix

PLANES = {"xy": (0, 1, 2), "yz": (1, 2, 0), "zx": (2, 0, 1)}


def circle_points(centre_mm, radius_mm: float, angle_rad, plane: str = "xy") -> np.ndarray:
    """Points ``centre + radius * (cos a, sin a)`` in a coordinate plane: (N, 3) mm.

    ``angle_rad`` (N,) is the bar angle in the circle plane, measured from the plane's
    first axis towards its second (for ``"xy"``: from +x towards +y; the paper's test
    starts at -y, a = -pi/2). ``plane`` is ``"xy"``, ``"yz"`` or ``"zx"``.
    """
    if plane not in PLANES:
        raise ValueError(f"plane must be one of {sorted(PLANES)}, got {plane!r}")
    c = np.asarray(centre_mm, dtype=float).reshape(3)
    a = np.asarray(angle_rad, dtype=float).reshape(-1)
    u, v, _ = PLANES[plane]
    pts = np.broadcast_to(c, (a.size, 3)).copy()
    pts[:, u] += radius_mm * np.cos(a)
    pts[:, v] += radius_mm * np.sin(a)
    return pts


def tool_poses(points_mm, tool_rpy_rad) -> np.ndarray:
    """Poses (N, 4, 4) at ``points_mm`` (N, 3) with the fixed orientation
    ``Rz(yaw) Ry(pitch) Rx(roll)``, ``tool_rpy_rad = [roll, pitch, yaw]``."""
    pts = np.asarray(points_mm, dtype=float).reshape(-1, 3)
    rot = xyz_rpy_to_matrix([0.0, 0.0, 0.0], np.asarray(tool_rpy_rad, dtype=float))
    poses = np.broadcast_to(rot, (pts.shape[0], 4, 4)).copy()
    poses[:, :3, 3] = pts
    return poses
