"""Paths of the observation model for large data: Jacobians in pieces for full-rate data
(more than :data:`PIECES_ABOVE` poses), cross-validation folds on their part of the model
at any size.

A full-rate campaign (the paper's 30 planes at 1 kHz: 565,740 readings) would otherwise
build the whole (3, P, N) position Jacobian (0.5 GB at 36 parameters) with temporaries of
its size, and score every cross-validation fold on every pose. Both paths below give the
bits of the small-data path:

* :func:`jacobians_in_pieces`: the residual Jacobians of the dbb blocks computed piece by
  piece over :data:`POSES_PER_PIECE` poses (the arithmetic of
  ``ObservationModel._evaluate`` element by element), the other blocks after them; the
  result is kept, read-only, for the next request at the same point (until
  :func:`drop_kept`);
* :func:`part_for`: the model of the blocks a fold touches (each pose's kinematics and
  each set-up's fit are their own arithmetic), at any campaign size when the part holds
  at most :data:`PART_AT_MOST` of the poses.

Both take the parameter families: a family is linear in its basis (N, n, k) pose by pose
(:func:`~dbbcal.identification.extensions.basis_of_poses`), so a piece or a part uses
the basis rows of its poses.
"""

from __future__ import annotations

import weakref

import numpy as np

from dbbcal.identification.extensions import (
    LinearJointOffsets,
    basis_of_poses,
    with_extension_columns,
)
from dbbcal.kinematics.jacobian import position_jacobian

__all__ = ["PART_AT_MOST", "PIECES_ABOVE", "POSES_PER_PIECE", "drop_kept", "in_pieces",
           "jacobians_in_pieces", "part_for"]

PIECES_ABOVE = 65_536
"""Models of more poses take the paths of this module."""
PART_AT_MOST = 0.5
"""A fold is scored on its part of the model when the part holds at most this share of
the model's poses: building the part (its blocks and the families' basis rows) costs
about what evaluating its poses does, so a larger part saves nothing."""
POSES_PER_PIECE = 16_384
"""Poses per piece of the Jacobians (a piece's position Jacobian of 36 parameters: 14 MB)."""


def in_pieces(obs, points=None) -> bool:
    """Whether ``obs`` (an :class:`~dbbcal.identification.observations.ObservationModel`)
    has its Jacobians computed in pieces: more than :data:`PIECES_ABOVE` poses, the dbb
    blocks first (one reading per pose), no extensions but those linear in a basis pose
    by pose (the families: :func:`~dbbcal.identification.extensions.basis_of_poses`),
    no tool points per sample (``points``, pose data). Kept on the model."""
    if points is not None:
        return False
    got = obs.__dict__.get("_in_pieces")
    if got is None:
        plan = obs._dbb_plan
        got = (plan is not None and obs.q.shape[0] > PIECES_ABOVE
               and all(basis_of_poses(e) for e in obs.extensions)
               and obs._base_points is None and isinstance(plan[0], slice)
               and plan[0] == plan[1] and plan[0].start == 0
               and all(obs._pose_slices[i].start >= plan[0].stop for i in obs._other_blocks))
        obs.__dict__["_in_pieces"] = got
    return got


def jacobians_in_pieces(obs, params, cols: np.ndarray, nuisance: np.ndarray, x_cols=None,
                        q=None, sub_all=None, sub_e=None):
    """``(pred (m,), jk (m, len(cols)), jn (m, K))`` of ``obs._evaluate`` with the
    Jacobians wanted, real values, ``params`` the robot parameters (None: the model's),
    read-only (kept for the next request at the same point: the identifiability analysis
    and the default fit at the nominal, the solver's last step and the cross-validation's
    linearisation at the solution). With extensions: ``x_cols`` the considered values,
    ``q`` (N, n) the effective joints, ``sub_all``/``sub_e`` the considered columns
    wanted and those of them that are the extensions' (``jk`` has ``len(sub_all)``
    columns, in that order)."""
    ext = bool(obs.extensions)
    key = (None if params is None else np.asarray(params, float).tobytes(),
           np.asarray(cols).tobytes(), np.asarray(nuisance, float).tobytes(),
           None if not ext else (np.asarray(x_cols, float).tobytes(),
                                 np.asarray(sub_all).tobytes()))
    bases = [getattr(e, "basis", None) for e in obs.extensions]
    last = getattr(obs, "_last_jacobians", None)
    obs._last_jacobians = None
    if last is not None and last[0] == key and all(   # a rebound family: a new basis
            r() is b for r, b in zip(last[2], bases, strict=True)):
        obs._last_jacobians = last
        return last[1]
    poses, _, _, cen, bar = obs._dbb_plan
    del last
    n = obs.n_rows
    d_l = nuisance[-1] if obs.bar_offset else 0.0
    pred = np.empty(n)
    jk = np.empty((n, cols.size if not ext else sub_all.size))
    jn = np.zeros((n, len(obs.nuisance_names)))
    q = obs.q if q is None else q
    cos_sin = obs._cos_sin_frames if q is obs.q else None
    model = obs.robot if params is None else obs.robot.with_params(params)  # tables once

    def jacobian(a, b):
        p, jac = position_jacobian(
            model, q[a:b], columns=cols, validated=True,
            cos_sin=None if cos_sin is None else
            [None if cs is None else (cs[0][a:b], cs[1][a:b]) for cs in cos_sin])
        if ext:
            jac = with_extension_columns(obs, x_cols, q[a:b], params, p, jac, sub_all,
                                         sub_e, poses=slice(a, b))
        return p, jac

    buf = np.empty((2, jk.shape[1], min(POSES_PER_PIECE, poses.stop)))
    for a in range(0, poses.stop, POSES_PER_PIECE):
        b = min(a + POSES_PER_PIECE, poses.stop)
        p, jac = jacobian(a, b)
        d = p - nuisance[cen[:, a:b]]
        r = np.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
        pred[a:b] = r - bar[a:b] - d_l
        g = d / r
        w = obs.weights[a:b, None]
        # g[0] jac[0] + g[1] jac[1] + g[2] jac[2] in that order, into kept buffers
        s, t = buf[0, :, :b - a], buf[1, :, :b - a]
        np.multiply(g[0], jac[0], out=s)
        s += np.multiply(g[1], jac[1], out=t)
        s += np.multiply(g[2], jac[2], out=t)
        jk[a:b] = s.T
        jk[a:b] *= w
        # the weights times the rows' only non-zero entries (zeros stay zeros), a run of
        # rows of one centre at a time
        vals = -g.T * w
        for lo, hi, c in _centre_runs(obs, a, b):
            jn[lo:hi, c:c + 3] = vals[lo - a:hi - a]
        if obs.bar_offset:
            jn[a:b, -1] = -1.0 * w[:, 0]
    _other_block_rows(obs, jacobian, nuisance, d_l, pred, jk, jn)
    for arr in (pred, jk, jn):
        arr.setflags(write=False)
    obs._last_jacobians = (key, (pred, jk, jn), [weakref.ref(b) for b in bases])
    return pred, jk, jn


def _other_block_rows(obs, jacobian, nuisance: np.ndarray, d_l: float, pred: np.ndarray,
                      jk: np.ndarray, jn: np.ndarray) -> None:
    """The rows of the blocks after the dbb blocks, written into ``pred``, ``jk``, ``jn``
    as ``ObservationModel._evaluate`` writes them; ``jacobian(a, b)`` gives the positions
    and position Jacobian of the poses ``a:b``."""
    for i in obs._other_blocks:
        blk, ps, rs, ns = (obs.blocks[i], obs._pose_slices[i], obs._row_slices[i],
                           obs._nuis_slices[i])
        p, jac = jacobian(ps.start, ps.stop)
        pred[rs], g = blk.predict(p, nuisance[ns], d_l)
        jk[rs] = blk.kinematic_rows(jac, g)
        jn[rs, ns] = blk.nuisance_rows(g)
        if obs.bar_offset and blk.uses_bar_length:
            jn[rs, -1] = -1.0
        w = obs.weights[rs, None]
        jk[rs] *= w
        jn[rs] *= w


def drop_kept(obs) -> None:
    """Forget the Jacobians :func:`jacobians_in_pieces` keeps on ``obs`` (once nothing will
    ask for them again: at full rate they are the largest arrays of the run)."""
    obs.__dict__.pop("_last_jacobians", None)


def _centre_runs(obs, a: int, b: int):
    """``(lo, hi, c)`` for each run of consecutive dbb rows of one set of centre
    nuisance columns ``c:c + 3`` within the rows ``a:b`` (rows = poses on this path)."""
    starts = obs.__dict__.get("_centre_run_starts")
    if starts is None:
        cen = obs._dbb_plan[3][0]
        starts = np.concatenate([[0], np.flatnonzero(np.diff(cen)) + 1, [cen.size]])
        obs.__dict__["_centre_run_starts"] = starts
    cen = obs._dbb_plan[3][0]
    i = int(np.searchsorted(starts, a, side="right")) - 1
    while starts[i] < b:
        lo, hi = max(int(starts[i]), a), min(int(starts[i + 1]), b)
        yield lo, hi, int(cen[lo])
        i += 1


def part_for(obs, rows: np.ndarray, touched: np.ndarray):
    """The model of the blocks of ``obs`` that hold ``rows`` (indices) or belong to a set-up
    with a ``touched`` (K,) nuisance, when those blocks hold at most :data:`PART_AT_MOST`
    of the model's poses and every extension is linear in a basis over the poses:
    ``(part, part_rows, nuisance_index)`` with ``part_rows`` the part's rows in the
    model's numbering (increasing) and ``nuisance_index`` its nuisance's; None otherwise
    (evaluate the whole model; also with pose data). The part gives the same bits on its
    rows at the cost of its poses (cross-validation scores one or a few set-ups per fold,
    at any campaign size)."""
    if obs._base_points is not None or not all(basis_of_poses(e) for e in obs.extensions):
        return None
    hit = np.zeros(obs.n_rows, bool)
    hit[rows] = True
    setups = {b.setup for b, ns in zip(obs.blocks, obs._nuis_slices, strict=True)
              if np.any(touched[ns])}
    keep = [i for i, (b, rs) in enumerate(zip(obs.blocks, obs._row_slices, strict=True))
            if b.setup in setups or hit[rs].any()]
    poses = np.concatenate([np.arange(obs._pose_slices[i].start, obs._pose_slices[i].stop)
                            for i in keep])
    if poses.size > PART_AT_MOST * obs.q.shape[0]:
        return None
    part = type(obs)(obs.robot, [obs.blocks[i] for i in keep], columns=obs.columns,
                     bar_offset=obs.bar_offset,
                     extensions=[_at_poses(e, poses) for e in obs.extensions])
    if part.bar_offset != obs.bar_offset:
        return None
    part_rows = np.concatenate([np.arange(obs._row_slices[i].start, obs._row_slices[i].stop)
                                for i in keep])
    index = {n: k for k, n in enumerate(obs.nuisance_names)}
    return part, part_rows, np.array([index[n] for n in part.nuisance_names], int)


def _at_poses(ext, poses: np.ndarray) -> LinearJointOffsets:
    """The extension ``ext`` (:func:`~dbbcal.identification.extensions.basis_of_poses`)
    on the model's ``poses`` (indices) alone: its names, group and start, its basis's rows
    of these poses (its unit is not used: a part is only evaluated)."""
    return LinearJointOffsets(ext.name, ext.names, lambda _obs, b=ext.basis[poses]: b,
                              group=ext.group, start=ext.start())
