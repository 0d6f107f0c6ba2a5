"""Batched forward kinematics on the segment form ``C_0 V_1(q_1) C_1 ... V_n(q_n) C_n``.

Two kernels:

* :func:`fk_transforms` builds the full (N, 4, 4) tool transforms. A block of poses is held
  column-major, (4 columns, 3 rows, poses), so the product with a constant segment is one
  BLAS matrix product ``C^T @ X`` of shape (4, 4) @ (4, 3 m) per joint, and the joint
  rotation touches two contiguous column blocks.
* :func:`fk_positions` is the fast path for the tool point only: it carries one point
  from the tool back to the base (a 3-vector per pose instead of a 3x4 matrix).

Both work in blocks of :data:`CHUNK` poses that stay in the CPU cache. The transforms
kernel takes the cos and sin of every joint of a block at once, from the half-angle
tangent where numpy's ``tan`` is SIMD (AVX-512) and otherwise from :func:`cos_sin_into`
(a table of 256 angles plus short polynomials, about 16 ns an element for both where
``tan`` is scalar libm at 24 ns; see :data:`TAN_IS_SIMD`); both agree with
``np.cos``/``np.sin`` to a few ulp, checked in ``tests/kinematics/test_fk.py``.
The positions kernel and :func:`fk_frames_t` (the Jacobians, the inverse kinematics and
so the identification) keep the half-angle tangent (``transforms.half_angle_cos_sin``):
switching them too moves results by rounding only,
but that was enough to flip which of two exactly related parameters the identifiability
analysis names (a tie its column pivoting breaks by rounding), so it waits for a
tie-break that does not depend on rounding.
"""

from __future__ import annotations

import math
from decimal import Decimal

import numpy as np

from dbbcal.errors import InputError, InputTypeError
from dbbcal.kinematics import fk_compiled
from dbbcal.kinematics.chain import chain_form, workspace
from dbbcal.kinematics.transforms import half_angle_cos_sin

CHUNK = 8192  # poses per block: 64 KB per float64 array, the working set stays in L2

_TABLE_SIZE = 256
_STEP = 2.0 * math.pi / _TABLE_SIZE
# Cody-Waite split of the table step: _STEP_HI has 32 significant bits, so k * _STEP_HI
# is exact for |k| < 2**21 (|q| < 5e4 rad); _STEP_LO is the rest of 2 pi / 256 to double
# precision (from the 60-digit value of pi).
_STEP_HI = math.ldexp(round(math.ldexp(_STEP, 32)), -32)
_PI = Decimal("3.14159265358979323846264338327950288419716939937510582097494")
_STEP_LO = float(2 * _PI / _TABLE_SIZE - Decimal(_STEP_HI))
_COS_TABLE = np.cos(np.arange(_TABLE_SIZE) * _STEP)
_SIMD = set(np.__config__.CONFIG.get("SIMD Extensions", {}).get("found", []))
TAN_IS_SIMD = bool(_SIMD & {"AVX512_SKX", "X86_V4"})
"""numpy's float64 ``tan`` is SIMD-vectorised (SVML) on AVX-512 machines and scalar libm
without it (``sin``/``cos`` are scalar on both). The transforms kernel takes the half-angle
tangent where it is SIMD and the table of :func:`cos_sin_into` elsewhere: a choice fixed by
the machine's instruction set, never by a timing (benchmarks/fk.py measures both)."""
_SIN_TABLE = np.sin(np.arange(_TABLE_SIZE) * _STEP)


def as_joint_array(model, q, name: str = "q") -> tuple[np.ndarray, bool]:
    """Validate joint values: returns a (N, n) float array and whether input was 1-D.

    Raises :class:`~dbbcal.errors.InputTypeError` (also a ValueError and a TypeError) for
    values that are not real numbers, :class:`~dbbcal.errors.InputError` (a ValueError)
    naming the expected shape on a wrong shape, and on NaN/inf.
    """
    n = model.n_joints
    try:
        arr = np.asarray(q)
    except (TypeError, ValueError):  # ragged nesting
        arr = np.empty(0, dtype=object)
    if arr.dtype.kind not in "iuf":
        raise InputTypeError(f"{name} must be real numbers of shape ({n},) or (N, {n}); "
                             f"got {type(q).__name__} of dtype {arr.dtype}")
    arr = arr.astype(float, copy=False)
    single = arr.ndim == 1
    if single:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != n:
        raise InputError(f"{name} must have shape ({n},) or (N, {n}) for this "
                         f"{n}-joint robot; got {np.shape(q)}")
    if not np.all(np.isfinite(arr)):
        rows = np.flatnonzero(~np.all(np.isfinite(arr), axis=1))
        raise InputError(f"{name} contains NaN or infinite values (rows {rows[:10].tolist()}); "
                         f"expected finite values of shape (N, {n})")
    return arr, single


def half_angle_cos_sin_into(q: np.ndarray, c: np.ndarray, s: np.ndarray, t: np.ndarray,
                            u: np.ndarray) -> None:
    """cos q -> c, sin q -> s from tan(q/2) (see ``transforms.half_angle_cos_sin``),
    writing only into the given buffers (t, u are scratch)."""
    np.multiply(q, 0.5, out=t)
    np.tan(t, out=t)
    np.multiply(t, t, out=u)
    np.subtract(1.0, u, out=c)
    np.add(u, 1.0, out=u)
    np.divide(c, u, out=c)
    np.add(t, t, out=s)
    np.divide(s, u, out=s)


class CosSinWork:
    """Scratch buffers of :func:`cos_sin_into` for angle arrays of one shape."""

    def __init__(self, shape: tuple[int, ...]):
        self.k, self.d, self.d2, self.p, self.t, self.ck, self.sk = (
            np.empty(shape) for _ in range(7))
        self.i = np.empty(shape, dtype=np.intp)


def cos_sin_into(q: np.ndarray, c: np.ndarray, s: np.ndarray, w: CosSinWork) -> None:
    """cos q -> c, sin q -> s (any shape, float64), writing only into given buffers.

    ``q = k h + d`` with ``h = 2 pi / 256``, ``k`` an integer and ``0 <= d < h``
    (Cody-Waite reduction, exact for |q| < 5e4 rad); then
    ``cos q = C_k cos d - S_k sin d`` and ``sin q = S_k cos d + C_k sin d`` with the tabled
    ``C_k, S_k`` and the Taylor polynomials of ``sin d`` (to d^7) and ``cos d - 1`` (to
    d^8), whose truncation errors (< 1e-19 at d = h) are far below double rounding.
    Result: within a few ulp of ``np.cos`` / ``np.sin``.
    """
    k, d, d2, p, t, ck, sk, i = w.k, w.d, w.d2, w.p, w.t, w.ck, w.sk, w.i
    np.multiply(q, 1.0 / _STEP, out=k)
    np.floor(k, out=k)
    np.multiply(k, _STEP_HI, out=d)
    np.subtract(q, d, out=d)
    np.multiply(k, _STEP_LO, out=t)
    np.subtract(d, t, out=d)
    np.copyto(i, k, casting="unsafe")
    np.bitwise_and(i, _TABLE_SIZE - 1, out=i)
    np.multiply(d, d, out=d2)
    # p = sin d = d (1 - d2/6 + d2^2/120 - d2^3/5040)
    np.multiply(d2, -1.0 / 5040.0, out=p)
    np.add(p, 1.0 / 120.0, out=p)
    np.multiply(p, d2, out=p)
    np.add(p, -1.0 / 6.0, out=p)
    np.multiply(p, d2, out=p)
    np.multiply(p, d, out=p)
    np.add(p, d, out=p)
    # t = cos d - 1 = d2 (-1/2 + d2/24 - d2^2/720 + d2^3/40320)
    np.multiply(d2, 1.0 / 40320.0, out=t)
    np.add(t, -1.0 / 720.0, out=t)
    np.multiply(t, d2, out=t)
    np.add(t, 1.0 / 24.0, out=t)
    np.multiply(t, d2, out=t)
    np.add(t, -0.5, out=t)
    np.multiply(t, d2, out=t)
    np.take(_COS_TABLE, i, out=ck)
    np.take(_SIN_TABLE, i, out=sk)
    # c = C_k + C_k t - S_k p ; s = S_k + S_k t + C_k p
    np.multiply(ck, t, out=c)
    np.add(c, ck, out=c)
    np.multiply(sk, p, out=d2)
    np.subtract(c, d2, out=c)
    np.multiply(sk, t, out=s)
    np.add(s, sk, out=s)
    np.multiply(ck, p, out=d2)
    np.add(s, d2, out=s)


def segments_for(model, params=None) -> list[np.ndarray]:
    return workspace(model).segments if params is None else chain_form(model, params)[0]


def frames_cos_sin(prismatic: np.ndarray, q: np.ndarray) -> list:
    """Per joint the ``(cos, sin)`` of :func:`fk_frames_t` for validated q (N, n) (None for
    a prismatic joint): they depend on the joints only, so a caller that evaluates the
    same poses for many parameter values computes them once (the same calls, so the
    same bits)."""
    return [None if prismatic[j] else half_angle_cos_sin(q[:, j])
            for j in range(q.shape[1])]


def fk_frames_t(model, q: np.ndarray, params=None, cos_sin=None
                ) -> tuple[np.ndarray, np.ndarray]:
    """Joint frames with poses last, for validated q (N, n).

    Returns ``frames`` (n + 1, 3, 4, N): ``frames[0]`` is the identity and ``frames[j]``
    (j >= 1) is ``F_j = C_0 V_1 ... C_{j-1} V_j`` (its z axis is joint j's axis, after
    the joint's motion), and ``tool`` (3, 4, N): rows 0-2 of the tool transform.
    The poses-last layout makes every later step an elementwise or BLAS operation.
    ``cos_sin`` optionally gives :func:`frames_cos_sin` of ``q``; without it the cos and
    sin of every joint come from one call of ``half_angle_cos_sin`` on all of ``q`` (the
    same elementwise arithmetic as joint by joint, so the same bits, in fewer calls).
    """
    if params is None:
        segs_t, prismatic = workspace(model).memo("frames_kernel", _frames_kernel)
        dtype = np.float64
    else:
        segs_t = [sg.T for sg in chain_form(model, params)[0]]
        prismatic, dtype = model.prismatic, np.result_type(segs_t[0].dtype, float)
    n_pose, n = q.shape[0], len(prismatic)
    frames = np.empty((n + 1, 3, 4, n_pose), dtype=dtype)
    frames[0] = _IDENTITY_ROWS
    frames[1] = segs_t[0].T[:3, :, None]
    if cos_sin is None:
        c_all, s_all = half_angle_cos_sin(q)
    signed = None
    if cos_sin is None and dtype == np.float64:
        # (s, -s) per joint: c col1 + (-s) col0 is c col1 - s col0 to the bit (negation
        # is exact and x - y is x + (-y)), so both new columns come from one sum
        signed = np.empty((n, 2, n_pose))
        signed[:, 0] = s_all.T
        np.negative(s_all.T, out=signed[:, 1])
    for j in range(n):
        m = frames[j + 1]                   # C_0 V_1 ... C_j so far; V_{j+1} applied here
        if j > 0:
            np.matmul(segs_t[j], frames[j], out=m)
        if prismatic[j]:
            m[:, 3] += q[:, j] * m[:, 2]
            continue
        # columns (0, 1) <- (c col0 + s col1, c col1 - s col0)
        cols = m[:, :2]
        if signed is not None:
            np.add(cols * c_all[:, j], m[:, 1::-1] * signed[j], out=cols)
            continue
        c, s = (c_all[:, j], s_all[:, j]) if cos_sin is None else cos_sin[j]
        by_c = cols * c
        by_s = m[:, 1::-1] * s
        np.add(by_c[:, 0], by_s[:, 0], out=cols[:, 0])
        np.subtract(by_c[:, 1], by_s[:, 1], out=cols[:, 1])
    return frames, np.matmul(segs_t[n], frames[n])


def _frames_kernel(model) -> tuple[list[np.ndarray], np.ndarray]:
    """The transposed segments (views) and the prismatic mask :func:`fk_frames_t` uses."""
    return [sg.T for sg in workspace(model).segments], model.prismatic


_IDENTITY_ROWS = np.eye(4)[:3, :, None]
"""Rows 0-2 of the 4x4 identity, (3, 4, 1): ``frames[0]`` of :func:`fk_frames_t`."""


def fk_frames(model, q: np.ndarray, params=None) -> tuple[np.ndarray, np.ndarray]:
    """As :func:`fk_frames_t` with poses first: frames (n + 1, N, 3, 4), tool (N, 3, 4)."""
    frames, tool = fk_frames_t(model, q, params)
    return frames.transpose(0, 3, 1, 2), tool.transpose(2, 0, 1)


COMPILED_MIN_POSES = 100_000
"""From this many poses on, :func:`fk_transforms` uses the compiled kernel
(:mod:`dbbcal.kinematics.fk_compiled`, numba, part of the default install; about half the
numpy kernel's time a pose); fewer poses, or ``DBBCAL_NO_NUMBA=1``, use
:func:`transforms_kernel`. The first such batch of a process pays once for importing
numba and loading the cached machine code (``python benchmarks/fk.py`` prints that cost
beside the per-pose times; compiling on a machine's first use costs more): below this
size a single call could not make that back, and the batches that reach it are those of
whole programs and full-rate campaigns, which are evaluated more than once."""


def fk_transforms(model, q) -> np.ndarray:
    """Tool transforms for q (n,) or (N, n): (4, 4) or (N, 4, 4), mm."""
    qa, single = as_joint_array(model, q)
    segs = workspace(model).segments
    if qa.shape[0] >= COMPILED_MIN_POSES and segs[0].dtype == np.float64:
        if fk_compiled.available():
            out = fk_compiled.transforms(np.stack(segs), model.prismatic, qa, _COS_TABLE,
                                         _SIN_TABLE, _STEP_HI, _STEP_LO)
            return out[0] if single else out
    out = transforms_kernel(segs, model.prismatic, qa)
    return out[0] if single else out


def transforms_kernel(segs: list[np.ndarray], prismatic: np.ndarray,
                      qa: np.ndarray) -> np.ndarray:
    """Full tool transforms for validated qa (N, n): (N, 4, 4).

    A block of m poses is held column-major as ``X`` of shape (4, 3, m): ``X[k, i, p]`` is
    row i, column k of pose p's transform so far (rows 0-2; row 3 is (0, 0, 0, 1)). The
    product with a constant segment is then one BLAS call ``C^T @ X`` of shape
    (4, 4) @ (4, 3 m); the joint rotation mixes the contiguous blocks ``X[0]`` and ``X[1]``;
    the last segment is applied as ``X^T C``, which gives the rows pose by pose.
    """
    n_pose, n_joint = qa.shape
    out = np.empty((n_pose, 4, 4))
    out[:, 3, :3] = 0.0
    out[:, 3, 3] = 1.0
    tr = [np.ascontiguousarray(sg.T) for sg in segs]
    first = np.ascontiguousarray(segs[0][:3, :].T)[:, :, None]  # (4, 3, 1)
    last = np.ascontiguousarray(segs[-1])
    qt = np.ascontiguousarray(qa.T)  # (n, N): each joint's values contiguous
    blk = max(1, min(CHUNK, n_pose))  # no poses: an empty (0, 4, 4)
    buffers: dict[int, tuple] = {}
    for start in range(0, n_pose, blk):
        stop = min(start + blk, n_pose)
        m = stop - start
        if m not in buffers:  # the full block size, and once the shorter last block
            buffers[m] = (np.empty((4, 3, m)), np.empty((4, 3, m)), np.empty((n_joint, m)),
                          np.empty((n_joint, m)), CosSinWork((n_joint, m)),
                          np.empty((3, m)), np.empty((3 * m, 4)))
        x, w, cos, sin, work, tmp, rows = buffers[m]
        if TAN_IS_SIMD:
            half_angle_cos_sin_into(qt[:, start:stop], cos, sin, work.t, work.p)
        else:
            cos_sin_into(qt[:, start:stop], cos, sin, work)
        x[:] = first
        for j in range(n_joint):
            x0, x1 = x[0], x[1]
            if prismatic[j]:
                np.multiply(x[2], qt[j, start:stop], out=tmp)
                np.add(x[3], tmp, out=x[3])
            else:
                c, s = cos[j], sin[j]
                # columns (0, 1) <- (c col0 + s col1, c col1 - s col0)
                np.multiply(x0, s, out=tmp)
                np.multiply(x0, c, out=x0)
                np.multiply(x1, s, out=w[0])
                np.add(x0, w[0], out=x0)
                np.multiply(x1, c, out=x1)
                np.subtract(x1, tmp, out=x1)
            if j < n_joint - 1:
                np.matmul(tr[j + 1], x.reshape(4, 3 * m), out=w.reshape(4, 3 * m))
                x, w = w, x
        np.matmul(x.reshape(4, 3 * m).T, last, out=rows)
        out[start:stop, :3] = rows.reshape(3, m, 4).transpose(1, 0, 2)
    return out


def fk_positions(model, q) -> np.ndarray:
    """Tool-point positions for q (n,) or (N, n): (3,) or (N, 3), mm."""
    qa, single = as_joint_array(model, q)
    out = positions_kernel(workspace(model).segments, model.prismatic, qa)
    return out[0] if single else out


def positions_cos_sin(qa: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(cos, sin)`` (n, N) of every joint value as :func:`positions_kernel` takes them
    (block by block, the same calls, so the same bits): they depend on the joints only,
    so a caller that evaluates the same poses for many parameter values computes them
    once. Rows of prismatic joints are computed but not used."""
    n_pose, n_joint = qa.shape
    qt = np.ascontiguousarray(qa.T)
    c, s = np.empty((n_joint, n_pose)), np.empty((n_joint, n_pose))
    blk = max(min(CHUNK, n_pose), 1)
    t, u = np.empty(blk), np.empty(blk)
    for start in range(0, n_pose, blk):
        stop = min(start + blk, n_pose)
        m = stop - start
        for j in range(n_joint):
            half_angle_cos_sin_into(qt[j, start:stop], c[j, start:stop], s[j, start:stop],
                                    t[:m], u[:m])
    return c, s


def positions_kernel(segs: list[np.ndarray], prismatic: np.ndarray, qa: np.ndarray,
                     cos_sin: tuple[np.ndarray, np.ndarray] | None = None,
                     points: np.ndarray | None = None) -> np.ndarray:
    """Carry the tool point back through the chain; qa (N, n) validated; returns (N, 3).

    The point of a block is held as a (3, m) array, so the constant segment is one small
    BLAS product ``R_C @ V``; the joint rotation and the half-angle cos/sin write into
    preallocated block buffers (``out=``), so the loop is bound by arithmetic.
    ``cos_sin`` optionally gives :func:`positions_cos_sin` of ``qa``. ``points``
    optionally gives (N, 3) points in the tool frame (mm), one per pose, carried back
    instead of the tool point (without it the arithmetic is unchanged, bit for bit).
    """
    n_pose, n_joint = qa.shape
    out = np.empty((n_pose, 3))
    blk = max(1, min(CHUNK, n_pose))  # no poses: an empty (0, 4, 4)
    v, w = np.empty((3, blk)), np.empty((3, blk))
    c, s, t, u = (np.empty(blk) for _ in range(4))
    rots = [np.ascontiguousarray(sg[:3, :3]) for sg in segs]
    offs = [sg[:3, 3:4].copy() for sg in segs]
    qt = np.ascontiguousarray(qa.T)  # (n, N): each joint's values contiguous
    for start in range(0, n_pose, blk):
        stop = min(start + blk, n_pose)
        m = stop - start
        bv, bw = v[:, :m], w[:, :m]
        bc, bs, bt, bu = c[:m], s[:m], t[:m], u[:m]
        if points is None:
            bv[:] = offs[-1]
        else:
            np.matmul(rots[-1], points[start:stop].T, out=bv)
            np.add(bv, offs[-1], out=bv)
        for j in range(n_joint - 1, -1, -1):
            qj = qt[j, start:stop]
            if prismatic[j]:
                np.add(bv[2], qj, out=bv[2])
            else:
                if cos_sin is None:
                    half_angle_cos_sin_into(qj, bc, bs, bt, bu)
                else:
                    bc, bs = cos_sin[0][j, start:stop], cos_sin[1][j, start:stop]
                # (x, y) <- Rz(q) (x, y), via rows of w as scratch
                np.multiply(bc, bv[0], out=bw[0])
                np.multiply(bs, bv[1], out=bw[1])
                np.subtract(bw[0], bw[1], out=bw[0])
                np.multiply(bs, bv[0], out=bw[1])
                np.multiply(bc, bv[1], out=bv[1])
                np.add(bw[1], bv[1], out=bv[1])
                bv[0] = bw[0]
            # v <- R_C v + t_C for the constant segment before joint j
            np.matmul(rots[j], bv, out=bw)
            np.add(bw, offs[j], out=bv)
        out[start:stop] = bv.T
    return out
