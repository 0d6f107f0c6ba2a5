"""The fold refits of cross-validation for many readings: each set-up's triangle once.

A fold's training problem (:class:`~dbbcal.identification.cross_validation.FoldSolver`)
stacks, per set-up, the candidate columns and residual of its training rows with its own
nuisance projected off. A set-up that trains whole in a fold (leaving another set-up out)
gives the same block in every such fold, so its QR factor ``R_s`` and ``Q_s^T rho_s`` are
computed once and the fold's triangle is the QR of the stacked factors (at most p rows a
set-up): the least-squares problem of the stacked rows has the same solution and the same
nested prefixes (``R^T R`` and ``R^T y`` are those of the rows; a triangle differs from the
rows' own at most by the signs of its rows). Rounding differs from the factorisation of
all the rows at once in the last digits, so :class:`FoldSolver` uses it only above
:data:`STACK_ABOVE_ROWS` readings (full-rate data: 30 leave-one-set-up-out folds of 565,740
rows and about 30 columns would otherwise be 30 QR factorisations of 0.5 million rows).
"""

from __future__ import annotations

import numpy as np

__all__ = ["STACK_ABOVE_ROWS", "fold_triangle"]

STACK_ABOVE_ROWS = 65_536
"""Problems of more readings stack the set-ups' triangles (module docstring)."""


def _projected(lin, tr, cols, c, orth):
    """Training columns and residual of one set-up's rows ``tr`` with its free nuisance
    ``cols`` projected off (as the fold refit does)."""
    if cols.size == 0:
        return c[tr], lin.rho[tr]
    u = orth(lin.jn[np.ix_(tr, cols)])[0]
    return c[tr] - u @ (u.T @ c[tr]), lin.rho[tr] - u @ (u.T @ lin.rho[tr])


def fold_triangle(solver, fold, c: np.ndarray, cache: dict, orth):
    """``(R, y, C_h, rho_h, test rows)`` of one fold: the triangle and rotated residual of
    its training problem, and its held-out columns and residual as
    :meth:`~dbbcal.identification.cross_validation.FoldSolver._fold_parts` gives them.
    ``cache`` keeps the whole set-ups' triangles between the folds of one solve; ``orth``
    the solver's SVD basis of the nuisance columns."""
    lin = solver.lin
    train, test = fold.train, np.zeros(lin.rho.size, bool)
    test[fold.test] = True
    whole = [g for g, (rows, _) in enumerate(lin.groups)
             if train[rows].all() and not test[rows].any()]
    for g in whole:
        if g not in cache:
            rows, cols = lin.groups[g]
            ct, rt = _projected(lin, rows, cols, c, orth)
            q, r = np.linalg.qr(ct)
            cache[g] = (r, q.T @ rt)
    # the other set-ups (held out in this fold, or in part) and the rows of no set-up as
    # the rows themselves
    ct, rt, ch, rh, idx = solver._fold_parts(fold, c, skip=frozenset(whole))
    q, r = np.linalg.qr(np.vstack([cache[g][0] for g in whole] + [ct]))
    return r, q.T @ np.concatenate([cache[g][1] for g in whole] + [rt]), ch, rh, idx
