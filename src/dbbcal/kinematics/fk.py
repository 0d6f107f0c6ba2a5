"""Batched forward kinematics on the segment form ``C_0 V_1(q_1) C_1 ... V_n(q_n) C_n``.

Two kernels:

* :func:`fk_transforms` builds the full (N, 4, 4) tool transforms. The product with a
  constant segment is one BLAS matrix product over all poses; the product with a joint
  rotation touches two columns.
* :func:`fk_positions` is the fast path for the tool point only: it carries one point
  from the tool back to the base (a 3-vector per pose instead of a 3x4 matrix).

Both work in chunks that stay in the CPU cache, and take cos/sin from a single
vectorised half-angle tangent (see ``transforms.half_angle_cos_sin``).
"""

from __future__ import annotations

import numpy as np

CHUNK = 8192  # poses per block: 64 KB per float64 array, the working set stays in L2


def as_joint_array(model, q, name: str = "q") -> tuple[np.ndarray, bool]:
    """Validate joint values: returns a (N, n) float array and whether input was 1-D.

    Raises ValueError naming the expected shape on a wrong shape, and on NaN/inf.
    """
    n = model.n_joints
    arr = np.asarray(q)
    if arr.dtype.kind not in "iuf":
        raise ValueError(f"{name} must be real numbers of shape ({n},) or (N, {n}); "
                         f"got dtype {arr.dtype}")
    arr = arr.astype(float, copy=False)
    single = arr.ndim == 1
    if single:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != n:
        raise ValueError(f"{name} must have shape ({n},) or (N, {n}) for this "
                         f"{n}-joint robot; got {np.shape(q)}")
    if not np.all(np.isfinite(arr)):
        rows = np.flatnonzero(~np.all(np.isfinite(arr), axis=1))
        raise ValueError(f"{name} contains NaN or infinite values (rows {rows[:10].tolist()}); "
                         f"expected finite values of shape (N, {n})")
    return arr, single


def _cos_sin(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    from dbbcal.kinematics.transforms import half_angle_cos_sin

    return half_angle_cos_sin(x)


def _cos_sin_into(q: np.ndarray, c: np.ndarray, s: np.ndarray, t: np.ndarray,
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


def segments_for(model, params=None) -> list[np.ndarray]:
    return model._segments if params is None else model.chain(params)[0]


def fk_frames_t(model, q: np.ndarray, params=None) -> tuple[np.ndarray, np.ndarray]:
    """Joint frames with poses last, for validated q (N, n).

    Returns ``frames`` (n + 1, 3, 4, N): ``frames[0]`` is the identity and ``frames[j]``
    (j >= 1) is ``F_j = C_0 V_1 ... C_{j-1} V_j`` (its z axis is joint j's axis, after
    the joint's motion), and ``tool`` (3, 4, N): rows 0-2 of the tool transform.
    The poses-last layout makes every later step an elementwise or BLAS operation.
    """
    segs = segments_for(model, params)
    dtype = np.result_type(segs[0].dtype, float)
    n_pose = q.shape[0]
    frames = np.empty((model.n_joints + 1, 3, 4, n_pose), dtype=dtype)
    frames[0] = np.eye(4, dtype=dtype)[:3, :, None]
    m = np.empty((3, 4, n_pose), dtype=dtype)
    m[:] = segs[0][:3, :, None]
    for j in range(model.n_joints):
        qj = q[:, j]
        if model.prismatic[j]:
            m[:, 3] += qj * m[:, 2]
        else:
            c, s = _cos_sin(qj)
            col0 = m[:, 0].copy()
            m[:, 0] = c * col0 + s * m[:, 1]
            m[:, 1] = c * m[:, 1] - s * col0
        frames[j + 1] = m
        m = np.matmul(segs[j + 1].T, m)
    return frames, m


def fk_frames(model, q: np.ndarray, params=None) -> tuple[np.ndarray, np.ndarray]:
    """As :func:`fk_frames_t` with poses first: frames (n + 1, N, 3, 4), tool (N, 3, 4)."""
    frames, tool = fk_frames_t(model, q, params)
    return frames.transpose(0, 3, 1, 2), tool.transpose(2, 0, 1)


def fk_transforms(model, q) -> np.ndarray:
    """Tool transforms for q (n,) or (N, n): (4, 4) or (N, 4, 4), mm."""
    qa, single = as_joint_array(model, q)
    out = transforms_kernel(model._segments, model.prismatic, qa)
    return out[0] if single else out


def transforms_kernel(segs: list[np.ndarray], prismatic: np.ndarray,
                      qa: np.ndarray) -> np.ndarray:
    """Full tool transforms for validated qa (N, n): (N, 4, 4).

    A block of poses is held as ``M`` of shape (3, 4, m) (rows 0-2 of each transform,
    poses last), so the product with a constant segment is ``C^T @ M[i]`` for the three
    rows: one batched BLAS call; the joint rotation mixes columns 0 and 1.
    """
    n_pose, n_joint = qa.shape
    out = np.zeros((n_pose, 4, 4))
    out[:, 3, 3] = 1.0
    blk = min(CHUNK, n_pose)
    mbuf, wbuf = np.empty((3, 4, blk)), np.empty((3, 4, blk))
    c, s, t, u = (np.empty(blk) for _ in range(4))
    tr = [np.ascontiguousarray(sg.T) for sg in segs]
    qt = np.ascontiguousarray(qa.T)
    for start in range(0, n_pose, blk):
        stop = min(start + blk, n_pose)
        m = stop - start
        bm, bw = mbuf[:, :, :m], wbuf[:, :, :m]
        bc, bs, bt, bu = c[:m], s[:m], t[:m], u[:m]
        bm[:] = segs[0][:3, :, None]
        for j in range(n_joint):
            qj = qt[j, start:stop]
            if prismatic[j]:
                np.multiply(bm[:, 2], qj, out=bw[:, 0])
                np.add(bm[:, 3], bw[:, 0], out=bm[:, 3])
            else:
                _cos_sin_into(qj, bc, bs, bt, bu)
                # columns (0, 1) <- (c col0 + s col1, c col1 - s col0)
                np.multiply(bm[:, 0], bc, out=bw[:, 0])
                np.multiply(bm[:, 1], bs, out=bw[:, 1])
                np.add(bw[:, 0], bw[:, 1], out=bw[:, 0])
                np.multiply(bm[:, 0], bs, out=bw[:, 1])
                np.multiply(bm[:, 1], bc, out=bm[:, 1])
                np.subtract(bm[:, 1], bw[:, 1], out=bm[:, 1])
                bm[:, 0] = bw[:, 0]
            np.matmul(tr[j + 1], bm, out=bw)
            bm, bw = bw, bm
        out[start:stop, :3] = bm.transpose(2, 0, 1)
    return out


def fk_positions(model, q) -> np.ndarray:
    """Tool-point positions for q (n,) or (N, n): (3,) or (N, 3), mm."""
    qa, single = as_joint_array(model, q)
    out = positions_kernel(model._segments, model.prismatic, qa)
    return out[0] if single else out


def positions_kernel(segs: list[np.ndarray], prismatic: np.ndarray, qa: np.ndarray) -> np.ndarray:
    """Carry the tool point back through the chain; qa (N, n) validated; returns (N, 3).

    The point of a block is held as a (3, m) array, so the constant segment is one small
    BLAS product ``R_C @ V``; the joint rotation and the half-angle cos/sin write into
    preallocated block buffers (``out=``), so the loop is bound by arithmetic.
    """
    n_pose, n_joint = qa.shape
    out = np.empty((n_pose, 3))
    blk = min(CHUNK, n_pose)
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
        bv[:] = offs[-1]
        for j in range(n_joint - 1, -1, -1):
            qj = qt[j, start:stop]
            if prismatic[j]:
                np.add(bv[2], qj, out=bv[2])
            else:
                _cos_sin_into(qj, bc, bs, bt, bu)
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
