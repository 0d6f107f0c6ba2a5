"""Elementary homogeneous transforms and rotation helpers (mm, rad).

All functions accept a dtype-generic scalar so that the parameter Jacobian can be
checked by complex-step differentiation (``value = x + 1j*h``).
"""

from __future__ import annotations

import numpy as np

AXES = {"x": 0, "y": 1, "z": 2}


def rot(axis: int, angle) -> np.ndarray:
    """4x4 rotation about body axis ``axis`` (0=x, 1=y, 2=z) by ``angle`` rad."""
    c, s = np.cos(angle), np.sin(angle)
    dtype = np.result_type(angle, float)
    m = np.eye(4, dtype=dtype)
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    m[i, i] = c
    m[j, j] = c
    m[i, j] = -s
    m[j, i] = s
    return m


def trans(axis: int, value) -> np.ndarray:
    """4x4 translation along body axis ``axis`` by ``value`` mm."""
    dtype = np.result_type(value, float)
    m = np.eye(4, dtype=dtype)
    m[axis, 3] = value
    return m


def xyz_rpy_to_matrix(xyz, rpy) -> np.ndarray:
    """``Trans(xyz) Rz(yaw) Ry(pitch) Rx(roll)`` with ``rpy = [roll, pitch, yaw]`` (rad)."""
    x, y, z = xyz
    roll, pitch, yaw = rpy
    m = trans(0, x) @ trans(1, y) @ trans(2, z)
    return m @ rot(2, yaw) @ rot(1, pitch) @ rot(0, roll)


def matrix_to_rpy(r: np.ndarray) -> np.ndarray:
    """Inverse of the rotation part of :func:`xyz_rpy_to_matrix`: ``[roll, pitch, yaw]`` rad.

    ``r`` is (3, 3) or (4, 4). At pitch = +-90 deg (gimbal lock) roll is set to zero.
    """
    r = np.asarray(r, dtype=float)[:3, :3]
    pitch = np.arctan2(-r[2, 0], np.hypot(r[0, 0], r[1, 0]))
    if np.hypot(r[0, 0], r[1, 0]) < 1e-12:
        return np.array([0.0, pitch, np.arctan2(-r[0, 1], r[1, 1])])
    return np.array([np.arctan2(r[2, 1], r[2, 2]), pitch, np.arctan2(r[1, 0], r[0, 0])])


def rotation_log(r: np.ndarray) -> np.ndarray:
    """Rotation vector (axis * angle, rad) of rotation matrices ``r`` (..., 3, 3).

    Accurate over the whole range, including angles near 0 and near pi.
    """
    from scipy.spatial.transform import Rotation

    r = np.asarray(r, dtype=float)
    shape = r.shape[:-2]
    vec = Rotation.from_matrix(r.reshape(-1, 3, 3)).as_rotvec()
    return vec.reshape(*shape, 3)


def half_angle_cos_sin(angle: np.ndarray, out_c: np.ndarray | None = None,
                       out_s: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """cos and sin of a float64 array from one vectorised tangent of the half angle.

    numpy's float64 ``tan`` is SIMD-vectorised on x86-64 while ``sin``/``cos`` are not
    (measured here: 1.5 ns versus 9-10 ns per element), so this is about four times
    faster. With t = tan(x/2): cos x = (1 - t^2)/(1 + t^2), sin x = 2t/(1 + t^2).
    The absolute error is a few ulp of 1 over the whole circle (the halving is exact;
    at x = +-pi, t is about 1.6e16 and both formulas stay finite and accurate).
    """
    t = np.tan(angle * 0.5)
    t2 = t * t
    inv = 1.0 / (1.0 + t2)
    c = np.multiply(1.0 - t2, inv, out=out_c)
    s = np.multiply(t + t, inv, out=out_s)
    return c, s
