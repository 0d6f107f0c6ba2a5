"""Cross-validation of candidate models: linearised fold refits and the nonlinear check.

The folds are those of :mod:`dbbcal.identification.cv_folds` (leave one set-up out, or
blocked within set-ups). A candidate is a set of scaled parameter directions, the
columns ``C`` (m, p) of the weighted Jacobian along them (the nested geometric
candidates are the prefixes of the combination basis; a parameter family adds its own
columns).

**The fold refit** is the Gauss-Newton step of the problem linearised at the full
solution ``(x_hat, n_hat)``: ``rho = r + A (x_hat - x0) / scale`` is the nominal model's
residual in that linearisation (``A`` the scaled Jacobian), and fold f solves
``min ||rho - C z - N c||`` over its training rows, ``z`` the candidate's coordinates and
``c`` the changes of every set-up's free nuisance (its centre ball). A set-up with
training rows in the fold has its nuisance fitted on those rows only; its held-out rows
are then predicted with that nuisance (the map ``G = N_H N_T^+``). A set-up with no
training rows in the fold (leaving it out) has its nuisance fitted on its own held-out
rows, with the kinematics frozen. The training problem is solved by the QR
factorisation of the projected training columns (no normal equations): the prefixes of
one factorisation give every nested candidate, ``z_k`` the minimum-norm least-squares
solution of the leading ``k x k`` triangle (SVD, singular values below the rank
tolerance dropped). A fold *lowers the rank* of candidate k when the smallest singular
value of that triangle is below the rank tolerance of the combination basis. The
shared bar-length offset, when fitted, is held at its full-solution value in the folds.

**The held-out errors** (:func:`nonlinear_fold_errors`) evaluate every candidate's fold
solution on the nonlinear model: the nuisance of each set-up with held-out readings is
re-fitted (Gauss-Newton, the solver's set-up fit) on the fold's training readings, or on
its held-out ones when the fold holds all of it out, and the held-out readings are
scored; candidate 0 is the nominal model. A weakly determined combination whose
linearised step does not hold on the nonlinear model is judged by what it does there.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dbbcal.identification import fold_triangles, full_rate
from dbbcal.identification.setup_fit import fit_plan, fit_stacked

FOLD_CENTRE_TOL_MM = 1e-7
"""Step (mm) below which a fold's set-up refit has converged. Gauss-Newton converges
quadratically in a centre ball with the curvature of the bar (1 / L, L >= 50 mm), so the
centre left after a step of 1e-7 mm is within about (1e-7)^2 / L = 2e-16 mm of the fold's
optimum, and the held-out readings move by less than that: far below the reading
resolution (0.1 um). The solver's own set-up fit keeps its 1e-12 mm: it defines the
solution."""

STACK_POSES_AT_MOST = 262_144
"""The folds whose set-up fits are stacked (:func:`nonlinear_fold_errors`) are batched so
that the models they evaluate (the whole model for each fold scored on it, or the
fold's part) hold at most this many poses (6.3 MB of positions kept, and with joint
offsets 2 MB per joint of effective joints); a fold larger than that is a batch of its
own (full-rate data: one fold at a time)."""

__all__ = ["FoldSolver", "Linearised", "linearise", "nonlinear_fold_errors"]


@dataclass
class Linearised:
    """The weighted problem linearised at the full solution: ``rho`` (m,) the nominal
    model's residual, ``a`` (m, P) the scaled Jacobian of the considered parameters,
    ``jn`` (m, K) the nuisance Jacobian, ``free`` (K,) the fitted nuisance, ``w`` (m,) the
    row weights (1 / sigma, mm^-1), ``groups`` the set-ups' (rows, nuisance columns)."""

    rho: np.ndarray
    a: np.ndarray
    jn: np.ndarray
    free: np.ndarray
    w: np.ndarray
    groups: list


def linearise(obs, x0, n0, fit_n, scale, x_hat, n_hat) -> Linearised:
    """The :class:`Linearised` problem of ``obs`` at ``(x_hat, n_hat)``; ``scale`` (P,)
    the column scale of the considered parameters (1 / mm-equivalent of a unit)."""
    r, jk, jn = obs.jacobians(x_hat, n_hat)
    a = jk * scale
    free = np.zeros(n0.size, bool)
    free[np.asarray(fit_n, int)] = True
    groups, _ = obs.nuisance_groups()
    rho = r + a @ ((x_hat - x0) / scale)
    rows = [(np.arange(obs.n_rows)[g], cols[free[cols]]) for g, cols in groups]
    return Linearised(rho, a, jn, free, obs.weights, rows)


def _orth(n: np.ndarray, tol: float = 1e-10) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(U, s, Vt)`` of ``n`` with the singular values below ``tol`` of the largest
    dropped."""
    u, s, vt = np.linalg.svd(n, full_matrices=False)
    keep = s > tol * (s[0] if s.size else 0.0)
    return u[:, keep], s[keep], vt[keep]


class FoldSolver:
    """The linearised fold refits of one fold plan (module docstring).

    ``lin`` the :class:`Linearised` problem, ``plan`` a
    :class:`~dbbcal.identification.cv_folds.FoldPlan`, ``rank_tol`` the singular value
    (weighted readings per mm-equivalent) below which a direction counts as undetermined.
    """

    def __init__(self, lin: Linearised, plan, rank_tol: float) -> None:
        self.lin = lin
        self.plan = plan
        self.rank_tol = float(rank_tol)
        m = lin.rho.size
        self._in_group = np.zeros(m, bool)
        for rows, _ in lin.groups:
            self._in_group[rows] = True

    def _fold_parts(self, fold, c: np.ndarray, skip=frozenset(), whole: dict | None = None):
        """Training rows and held-out rows of one fold, projected as the module docstring
        says: ``(C_t, rho_t, C_h, rho_h, test row indices)``; without the set-ups
        ``skip`` (indices into ``lin.groups``). ``whole`` keeps, between the folds of one
        candidate matrix ``c``, the projected rows of each set-up that trains whole (the
        same in every fold that does not hold it out)."""
        lin = self.lin
        ct, rt, ch, rh, idx = [], [], [], [], []
        train, test = fold.train, np.zeros(lin.rho.size, bool)
        test[fold.test] = True
        for g, (rows, cols) in enumerate(lin.groups):
            if g in skip:
                continue
            tr, te = rows[train[rows]], rows[test[rows]]
            if cols.size == 0:
                ct.append(c[tr])
                rt.append(lin.rho[tr])
                ch.append(c[te])
                rh.append(lin.rho[te])
                idx.append(te)
                continue
            if tr.size == 0:                          # no training readings: own rows
                if te.size:
                    uh = _orth(lin.jn[np.ix_(te, cols)])[0]
                    ch.append(c[te] - uh @ (uh.T @ c[te]))
                    rh.append(lin.rho[te] - uh @ (uh.T @ lin.rho[te]))
                    idx.append(te)
                continue
            if te.size == 0 and whole is not None and tr.size == rows.size:
                if g not in whole:
                    u = _orth(lin.jn[np.ix_(tr, cols)])[0]
                    whole[g] = (c[tr] - u @ (u.T @ c[tr]),
                                lin.rho[tr] - u @ (u.T @ lin.rho[tr]))
                ct.append(whole[g][0])
                rt.append(whole[g][1])
                continue
            # the training rows' nuisance fit (minimum norm where they leave a direction
            # of it undetermined: that direction stays at the full solution's value)
            u, s, vt = _orth(lin.jn[np.ix_(tr, cols)])
            ct.append(c[tr] - u @ (u.T @ c[tr]))
            rt.append(lin.rho[tr] - u @ (u.T @ lin.rho[tr]))
            if te.size:
                g = (lin.jn[np.ix_(te, cols)] @ vt.T / s) @ u.T       # N_H N_T^+
                ch.append(c[te] - g @ c[tr])
                rh.append(lin.rho[te] - g @ lin.rho[tr])
                idx.append(te)
        rest = ~self._in_group
        ct.append(c[rest & train])
        rt.append(lin.rho[rest & train])
        ch.append(c[rest & test])
        rh.append(lin.rho[rest & test])
        idx.append(np.flatnonzero(rest & test))
        return (np.vstack(ct), np.concatenate(rt), np.vstack(ch), np.concatenate(rh),
                np.concatenate(idx))

    def solve(self, c: np.ndarray, prefixes) -> dict:
        """Every fold's refit of the candidates ``c[:, :k]`` for ``k`` in ``prefixes``.

        Returns ``{"sse": (F, len(prefixes)) held-out sums of squares, mm^2, "z": [fold]
        [prefix] coordinates, "readings": (F,) held-out readings, "lowers_rank": (F,
        len(prefixes)) bool, "residual": [fold] [prefix] (held-out rows, residual mm)}``.
        """
        prefixes = [int(k) for k in prefixes]
        n_f = len(self.plan.folds)
        sse = np.zeros((n_f, len(prefixes)))
        low = np.zeros((n_f, len(prefixes)), bool)
        zs, res, readings = [], [], np.zeros(n_f, int)
        stacked: dict = {}
        whole: dict = {}
        for f, fold in enumerate(self.plan.folds):
            if self.lin.rho.size > fold_triangles.STACK_ABOVE_ROWS:
                r, y, c_h, r_h, idx = fold_triangles.fold_triangle(self, fold, c, stacked,
                                                                   _orth)
            else:
                c_t, r_t, c_h, r_h, idx = self._fold_parts(fold, c, whole=whole)
                q, r = np.linalg.qr(c_t)
                y = q.T @ r_t
            if r.shape[0] < c.shape[1]:          # fewer training rows than columns
                r = np.vstack([r, np.zeros((c.shape[1] - r.shape[0], c.shape[1]))])
                y = np.concatenate([y, np.zeros(c.shape[1] - y.size)])
            w = self.lin.w[idx]
            readings[f] = idx.size
            zf, rf = [], []
            for j, k in enumerate(prefixes):
                if k == 0:
                    z = np.zeros(0)
                else:
                    rk = r[:k, :k]
                    sv = np.linalg.svd(rk, compute_uv=False)
                    low[f, j] = bool(sv[-1] < self.rank_tol)
                    z = np.linalg.lstsq(rk, y[:k], rcond=self.rank_tol / max(sv[0], 1e-300))[0]
                e = (r_h - c_h[:, :k] @ z) / w
                sse[f, j] = float(e @ e)
                zf.append(z)
                rf.append((idx, e))
            zs.append(zf)
            res.append(rf)
        return {"sse": sse, "z": zs, "readings": readings, "lowers_rank": low,
                "residual": res}


def nonlinear_fold_errors(obs, plan, n_hat, free, models) -> dict:
    """Held-out errors of fold models on the nonlinear model (module docstring).

    ``models[f][j]`` the considered-parameter vector of candidate j in fold f. In each
    fold only the set-ups with held-out readings have their free nuisance re-fitted (the
    others do not enter the held-out readings): on the fold's training readings, or on
    their own held-out ones when the fold holds all of a set-up out. The folds are
    independent: those of a batch (:data:`STACK_POSES_AT_MOST`) have their set-up fits of
    each candidate stacked (:func:`~dbbcal.identification.setup_fit.fit_stacked`, the
    bits of each fold's fit alone). Returns ``{"sse": (F, C) held-out sums of squares,
    mm^2, "residual": [fold][candidate] (held-out rows, residual mm)}``.
    """
    n_f = len(plan.folds)
    sse = np.zeros((n_f, len(models[0]) if models else 0))
    res: list = [None] * n_f
    groups, _ = obs.nuisance_groups()
    batch, poses = [], 0
    for f, fold in enumerate(plan.folds):
        scored = _fold_scoring(obs, fold, groups, free)
        size = obs.q.shape[0] if scored[3] is None else scored[3][0].q.shape[0]
        if batch and poses + size > STACK_POSES_AT_MOST:
            _score_batch(obs, batch, n_hat, models, sse, res)
            batch, poses = [], 0
        batch.append((f, fold, *scored))
        poses += size
    if batch:
        _score_batch(obs, batch, n_hat, models, sse, res)
    return {"sse": sse, "residual": res}


def _fold_scoring(obs, fold, groups, free) -> tuple:
    """What fold ``fold`` fits and scores: ``(row weights (m,), touched (K,) the free
    nuisance of the set-ups with held-out readings, held-out rows, part)`` with ``part``
    the fold's part of the model (:func:`~dbbcal.identification.full_rate.part_for`),
    None for the whole model."""
    test = np.zeros(obs.n_rows, bool)
    test[fold.test] = True
    weights = fold.train.astype(float)
    touched = np.zeros(free.size, bool)
    all_rows = np.arange(obs.n_rows)
    for rows, cols in groups:
        idx = all_rows[rows]
        if not test[idx].any():
            continue
        touched[cols] = free[cols]
        if not fold.train[idx].any():          # its nuisance from its own rows
            weights[idx[test[idx]]] = 1.0
    test_rows = all_rows[fold.test]
    return weights, touched, test_rows, full_rate.part_for(obs, test_rows, touched)


def _score_batch(obs, batch, n_hat, models, sse, res) -> None:
    """Every candidate of the folds ``batch`` (``(f, fold, *`` :func:`_fold_scoring` ``)``)
    scored into ``sse`` and ``res``: per candidate one stacked set-up fit of the folds,
    each fold's fit starting where its previous candidate's ended (the candidates are
    nested, their centres differ least; the optimum is the same), then each fold's
    held-out readings predicted from the positions (and effective joints) kept by the
    fit."""
    jobs = []
    for _, _, weights, touched, _, part in batch:
        model, free_m, rw, start = ((obs, touched, weights, n_hat) if part is None else
                                    (part[0], touched[part[2]], weights[part[1]],
                                     n_hat[part[2]]))
        jobs.append([model, None, start, free_m, rw,
                     fit_plan(model, free_m, rw) if touched.any() else None])
    out: list = [[] for _ in batch]
    whole = sum(part is None for *_, part in batch)
    with obs._kept_positions.holding(whole + 1), obs._kept_joints.holding(whole + 1):
        for j in range(sse.shape[1]):
            fit = [b for b, job in enumerate(jobs) if job[5] is not None]
            for b in fit:
                jobs[b][1] = models[batch[b][0]][j]
            nus, _ = fit_stacked([tuple(jobs[b]) for b in fit], tol_mm=FOLD_CENTRE_TOL_MM)
            for b, nu in zip(fit, nus, strict=True):
                jobs[b][2] = nu
            for b, (f, fold, _, _, test_rows, part) in enumerate(batch):
                x, nu = models[f][j], jobs[b][2]
                if part is None:
                    e = (obs.measured - obs.predict(x, nu))[fold.test]
                else:
                    e = _part_errors(part, x, nu, test_rows)
                sse[f, j] = float(e @ e)
                out[b].append((fold.test, e))
    for b, (f, *_) in enumerate(batch):
        res[f] = out[b]


def _part_errors(part, x, nu, test_rows) -> np.ndarray:
    """Held-out residuals (mm) of model ``x`` on the fold's part of the model
    (:func:`~dbbcal.identification.full_rate.part_for`) with the part's nuisance ``nu``."""
    sub, rows, _ = part
    return (sub.measured - sub.predict(x, nu))[np.searchsorted(rows, test_rows)]
