"""Elementary homogeneous transforms and rotation helpers (mm, rad).

All functions accept a dtype-generic scalar so that the parameter Jacobian can be
checked by complex-step differentiation (``value = x + 1j*h``).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial.transform import Rotation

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


_ORTHONORMAL_TOL = 1e-13
"""Largest |R R^T - I| entry of a matrix :func:`rotation_log` converts itself; scipy takes
a matrix as orthonormal to 1e-12 (``isclose(R R^T, I, atol=1e-12)``), so every matrix
converted here is one scipy would convert without orthogonalising it."""

_SMALL_BATCH = 16
"""Batches up to this size are converted matrix by matrix in Python floats, larger ones with
whole-array operations, whose fixed cost dominates below it."""


_EYE3 = np.eye(3)
_DIAG3 = np.arange(3)


def _rotvec_from_quat(x: float, y: float, z: float, w: float) -> list[float]:
    """scipy's ``as_rotvec`` of one quaternion (normalised here), in Python floats."""
    norm = math.sqrt(x * x + y * y + z * z + w * w)
    x, y, z, w = x / norm, y / norm, z / norm, w / norm
    if w < 0:                               # canonical: w >= 0
        x, y, z, w = -x, -y, -z, -w
    angle = 2 * math.atan2(math.sqrt(x * x + y * y + z * z), w)
    if angle <= 1e-3:
        angle2 = angle * angle
        scale = 2 + angle2 / 12 + 7 * (angle2 * angle2) / 2880
    else:
        scale = angle / math.sin(angle / 2.0)
    return [scale * x, scale * y, scale * z]


def _markley(m00, m01, m02, m10, m11, m12, m20, m21, m22) -> tuple:
    """The (unnormalised) quaternion (x, y, z, w) of a rotation matrix from the largest
    of its diagonal and its trace (Markley 2008), as scipy's ``from_matrix``."""
    trace = m00 + m11 + m22
    best = max(range(4), key=(m00, m11, m22, trace).__getitem__)   # first maximum
    if best == 0:
        return 1 - trace + 2 * m00, m10 + m01, m20 + m02, m21 - m12
    if best == 1:
        return m10 + m01, 1 - trace + 2 * m11, m21 + m12, m02 - m20
    if best == 2:
        return m20 + m02, m21 + m12, 1 - trace + 2 * m22, m10 - m01
    return m21 - m12, m02 - m20, m10 - m01, 1 + trace


def _rotation_log_batch(m: np.ndarray) -> np.ndarray:
    """:func:`rotation_log` of (N, 3, 3) orthonormal right-handed matrices, vectorised."""
    n = m.shape[0]
    diag = _DIAG3
    trace = m[:, 0, 0] + m[:, 1, 1] + m[:, 2, 2]
    decision = np.empty((n, 4))
    decision[:, :3] = m[:, diag, diag]
    decision[:, 3] = trace
    best = np.argmax(decision, axis=1)      # the first maximum, as in _markley
    # the candidates of _markley for all four choices: for a diagonal entry i the vector
    # part is row i of M + M^T with 1 - trace + 2 m_ii on its diagonal and w an entry of
    # the axial vector of M - M^T; for the trace (axial vector, 1 + trace)
    mt = m.transpose(0, 2, 1)
    cand = np.empty((n, 4, 4))
    cand[:, :3, :3] = m + mt
    cand[:, diag, diag] += (1 - trace)[:, None]
    axial = (m - mt)[:, (2, 0, 1), (1, 2, 0)]   # (m21 - m12, m02 - m20, m10 - m01)
    cand[:, :3, 3] = axial
    cand[:, 3, :3] = axial
    cand[:, 3, 3] = 1 + trace
    q = cand[np.arange(n), best].T          # (4, N): x, y, z, w
    sq = q * q
    q = q / np.sqrt(sq[0] + sq[1] + sq[2] + sq[3])
    q *= np.where(q[3] < 0, -1.0, 1.0)
    sq = q[:3] * q[:3]
    angle = 2 * np.arctan2(np.sqrt(sq[0] + sq[1] + sq[2]), q[3])
    small = angle <= 1e-3
    angle2 = angle * angle
    scale = np.where(small, 2 + angle2 / 12 + 7 * (angle2 * angle2) / 2880,
                     angle / np.where(small, 1.0, np.sin(angle / 2.0)))
    return (scale * q[:3]).T


def _is_rotation(m00, m01, m02, m10, m11, m12, m20, m21, m22) -> bool:
    """Orthonormal to :data:`_ORTHONORMAL_TOL` and right-handed (Python floats)."""
    t = _ORTHONORMAL_TOL
    rows = ((m00, m01, m02), (m10, m11, m12), (m20, m21, m22))
    for i in range(3):
        for j in range(i, 3):
            dot = rows[i][0] * rows[j][0] + rows[i][1] * rows[j][1] + rows[i][2] * rows[j][2]
            if abs(dot - (1.0 if i == j else 0.0)) > t:
                return False
    return (m00 * (m11 * m22 - m12 * m21) - m01 * (m10 * m22 - m12 * m20)
            + m02 * (m10 * m21 - m11 * m20)) > 0


def rotation_log(r: np.ndarray) -> np.ndarray:
    """Rotation vector (axis * angle, rad) of rotation matrices ``r`` (..., 3, 3).

    Accurate over the whole range, including angles near 0 and near pi. The arithmetic
    is that of scipy's ``Rotation.from_matrix(r).as_rotvec()``: Markley's quaternion from
    the largest of the diagonal and the trace, normalised and made canonical (w >= 0),
    then ``2 atan2(|v|, w)`` scaled, with its Taylor series below 1e-3 rad. It is done
    here without scipy's per-call overhead (which the inverse kinematics would pay on
    every iteration, mostly on batches of 1 to 90 poses); the two agree bit for
    bit (``tests/kinematics/test_transforms.py``). Matrices that are not orthonormal to
    :data:`_ORTHONORMAL_TOL` or not right-handed go to scipy itself, which orthogonalises
    them or raises ValueError.
    """
    r = np.asarray(r, dtype=float)
    shape = r.shape[:-2]
    m = r.reshape(-1, 3, 3)
    n = m.shape[0]
    if n == 0:
        return np.zeros((*shape, 3))
    if n <= _SMALL_BATCH:
        rows = m.reshape(-1, 9).tolist()
        if all(_is_rotation(*row) for row in rows):
            return np.array([_rotvec_from_quat(*_markley(*row)) for row in rows]
                            ).reshape(*shape, 3)
    else:
        e = m.reshape(-1, 9).T                 # (9, N): m00, m01, ..., m22
        det = (e[0] * (e[4] * e[8] - e[5] * e[7]) - e[1] * (e[3] * e[8] - e[5] * e[6])
               + e[2] * (e[3] * e[7] - e[4] * e[6]))
        gram = m @ m.transpose(0, 2, 1)
        if np.abs(gram - _EYE3).max() <= _ORTHONORMAL_TOL and (det > 0).all():
            return _rotation_log_batch(m).reshape(*shape, 3)

    return Rotation.from_matrix(m).as_rotvec().reshape(*shape, 3)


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
