"""Commanded tool paths: points on a test circle and tool poses holding an orientation.

A circle plane is a coordinate plane (``"xy"``, ``"yz"``, ``"zx"``) or any plane given by
its unit normal ``n`` and the direction ``u`` of bar angle zero (in the plane); the bar
angle then turns from ``u`` towards ``v = n x u`` (right-handed about ``n``), which for the
coordinate planes gives their usual axes (``xy``: u = x, v = y, n = z).
"""

from __future__ import annotations

import numpy as np

from dbbcal.kinematics.transforms import xyz_rpy_to_matrix

PLANES = {"xy": (0, 1, 2), "yz": (1, 2, 0), "zx": (2, 0, 1)}


def plane_frame(plane="xy", normal=None, zero_direction=None) -> np.ndarray:
    """Axes of a circle plane: (3, 3) rows ``u`` (bar angle 0), ``v`` (90 deg), ``n``.

    Either a coordinate plane name (``normal`` None), or ``normal`` (3,) with an optional
    ``zero_direction`` (3,): its component in the plane, normalised, is ``u`` (default:
    the base x axis projected on the plane, or y when x is within 1e-6 of the normal).
    Raises ValueError for a zero normal or a zero direction parallel to the normal.
    """
    if normal is None:
        if isinstance(plane, np.ndarray):
            return _checked_frame(plane)
        if plane not in PLANES:
            raise ValueError(f"plane must be one of {sorted(PLANES)}, got {plane!r}")
        iu, iv, i_n = PLANES[plane]
        return np.eye(3)[[iu, iv, i_n]]
    n = np.asarray(normal, dtype=float).reshape(3)
    nn = float(np.linalg.norm(n))
    if not nn > 0:
        raise ValueError("the plane normal must be a non-zero vector")
    n = n / nn
    if zero_direction is None:
        zero_direction = [1.0, 0.0, 0.0] if abs(n[0]) < 1.0 - 1e-6 else [0.0, 1.0, 0.0]
    z = np.asarray(zero_direction, dtype=float).reshape(3)
    u = z - (z @ n) * n
    nu = float(np.linalg.norm(u))
    if not nu > 1e-9 * max(1.0, float(np.linalg.norm(z))):
        raise ValueError("the zero-angle direction must not be parallel to the plane normal")
    u = u / nu
    return np.array([u, np.cross(n, u), n])


def _checked_frame(frame: np.ndarray) -> np.ndarray:
    f = np.asarray(frame, dtype=float)
    if f.shape != (3, 3) or np.abs(f @ f.T - np.eye(3)).max() > 1e-9:
        raise ValueError("a plane frame must be a (3, 3) orthonormal array (rows u, v, n)")
    return f


def plane_name(frame: np.ndarray, tol: float = 1e-12) -> str | None:
    """The coordinate-plane name of a frame (rows u, v, n), or None if it is not one."""
    for name in PLANES:
        if np.abs(plane_frame(name) - frame).max() <= tol:
            return name
    return None


def nearest_plane(frame: np.ndarray) -> str:
    """The coordinate plane whose normal is closest to the frame's normal."""
    n = np.abs(np.asarray(frame, dtype=float)[2])
    return {0: "yz", 1: "zx", 2: "xy"}[int(np.argmax(n))]


def circle_points(centre_mm, radius_mm: float, angle_rad, plane="xy") -> np.ndarray:
    """Points ``centre + radius * (cos a u + sin a v)`` on a circle: (N, 3) mm.

    ``angle_rad`` (N,) is the bar angle in the circle plane, measured from the plane's
    first axis ``u`` towards its second ``v`` (for ``"xy"``: from +x towards +y; the
    paper's test starts at -y, a = -pi/2). ``plane`` is ``"xy"``, ``"yz"``, ``"zx"`` or a
    (3, 3) frame from :func:`plane_frame`.
    """
    c = np.asarray(centre_mm, dtype=float).reshape(3)
    a = np.asarray(angle_rad, dtype=float).reshape(-1)
    if isinstance(plane, str):
        if plane not in PLANES:
            raise ValueError(f"plane must be one of {sorted(PLANES)}, got {plane!r}")
        u, v, _ = PLANES[plane]
        pts = np.broadcast_to(c, (a.size, 3)).copy()
        pts[:, u] += radius_mm * np.cos(a)
        pts[:, v] += radius_mm * np.sin(a)
        return pts
    f = _checked_frame(plane)
    return c + radius_mm * (np.cos(a)[:, None] * f[0] + np.sin(a)[:, None] * f[1])


def bar_angle_rad(points_mm, centre_mm, frame) -> np.ndarray:
    """Bar angle (N,) rad in (-pi, pi] of points (N, 3) about a centre in a plane frame."""
    d = np.asarray(points_mm, dtype=float).reshape(-1, 3) - np.asarray(centre_mm, float)
    f = _checked_frame(frame)
    return np.arctan2(d @ f[1], d @ f[0])


def tool_poses(points_mm, tool_rpy_rad) -> np.ndarray:
    """Poses (N, 4, 4) at ``points_mm`` (N, 3) with the fixed orientation
    ``Rz(yaw) Ry(pitch) Rx(roll)``, ``tool_rpy_rad = [roll, pitch, yaw]``."""
    pts = np.asarray(points_mm, dtype=float).reshape(-1, 3)
    rot = xyz_rpy_to_matrix([0.0, 0.0, 0.0], np.asarray(tool_rpy_rad, dtype=float))
    poses = np.broadcast_to(rot, (pts.shape[0], 4, 4)).copy()
    poses[:, :3, 3] = pts
    return poses
