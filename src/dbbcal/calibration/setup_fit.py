"""The set-up fit: the best nuisance parameters of every set-up for a fixed robot.

Used by the variable-projection form of LM (each set-up's centre ball is its own
least-squares fit for the current robot), by cross-validation (a held-out set-up is
scored after fitting only its own centre) and by a fit that is not applied (the nominal
model with every set-up fitted).
"""

from __future__ import annotations

import numpy as np

from dbbcal.calibration.blocks import AxisBlock

__all__ = ["fit_local_nuisance"]


def fit_local_nuisance(obs, x_cols, nuisance, free, max_iter: int = 50,
                       tol_mm: float = 1e-12, gtol: float = 1e-10,
                       return_status: bool = False):
    """Best set-up parameters for fixed robot parameters (Gauss-Newton per set-up).

    Minimises each set-up's residual over its own nuisance parameters whose ``free``
    entry is True (others, and the shared bar offset, stay as given), with the
    positions of the robot ``x_cols`` held fixed, starting from ``nuisance``. Each step
    is the Newton step with the exact Hessian of the set-up's cost when that is
    positive definite, else the Gauss-Newton step, the least-squares solution of the
    set-up's nuisance Jacobian by SVD (a nearly dependent column, such as a centre
    height seen only through a slightly non-planar path, then gives the minimum-norm
    step rather than an overflow); a step is only taken if it lowers that set-up's
    residual norm: it is halved until it does (up to 40 times, then the other step).
    The fit is therefore monotone (to the rounding of the cost, where a predicted
    reduction is too small to be checked on it): no set-up ends with a larger residual
    than it started with. A set-up has converged when its residual
    is orthogonal to its nuisance columns to ``gtol`` (the cosine
    ``||U^T r|| / ||r||``, scale-free; 1e-10 is far above the rounding level of a few
    hundred readings, about 1e-14, and far below any reduction worth a step), when
    that gradient or the residual is at its rounding level, or when the step is below
    ``tol_mm`` (rounding of mm coordinates of size 1e3 is about 1e-13 mm); one that
    stops otherwise (``max_iter`` reached, or no step lowers a residual that is not
    stationary) is reported.

    Returns the new (K,) nuisance vector, and with ``return_status`` also the list of
    ``(set-up name, reason)`` for the set-ups that did not converge.
    """
    nu = np.array(nuisance, dtype=float)
    free = np.asarray(free, dtype=bool)
    p = obs._positions(obs._full_params(x_cols))
    d_l = nu[-1] if obs.bar_offset else 0.0
    failed: list[tuple[str, str]] = []
    for k, (sname, ns, members) in enumerate(obs._setups):
        idx = np.arange(ns.start, ns.stop)[free[ns]]
        if idx.size == 0:
            continue
        b = obs.blocks[members[0]]
        rs = obs.setup_rows(k)
        w = obs.weights[rs]
        meas = obs.measured[rs]
        pb = p[:, obs.setup_poses(k)]
        if isinstance(b, AxisBlock):                 # linear in its zero: one exact step
            nu[idx] = np.mean(meas - b.direction @ (pb - b.origin_mm[:, None]))
            continue
        local = idx - ns.start
        bar = np.concatenate([np.full(obs.blocks[i].n_rows, obs.blocks[i].bar_length_mm)
                              for i in members])
        # rounding error of one residual: eps times the size of the reading's terms
        # (|meas| + L, weighted); of the residual norm: the norm of those
        rnd = np.finfo(float).eps * float(np.linalg.norm((np.abs(meas) + bar) * w))

        def resid(c, pb=pb, meas=meas, w=w, bar=bar):
            d = pb - c[:, None]
            r = np.sqrt(np.sum(d * d, axis=0))
            return (meas - (r - bar - d_l)) * w, d, r

        c = nu[ns].copy()
        res, d, r = resid(c)
        cost = float(res @ res)
        why = f"not converged in {max_iter} Gauss-Newton iterations"
        for _ in range(max_iter):
            jb = (-(d / r).T)[:, local] * w[:, None]      # d predicted / d c
            u, s, vt = np.linalg.svd(jb, full_matrices=False)
            g = u.T @ res
            # stationary: residual orthogonal to the columns (cosine gtol), or a
            # gradient U^T r at its own rounding level (||U^T dr|| <= ||dr|| ~ rnd;
            # 10 for margin), which includes a residual zero to rounding
            gg = float(g @ g)
            if np.sqrt(gg) <= gtol * np.sqrt(cost) or np.sqrt(gg) <= 10.0 * rnd:
                why = ""
                break
            keep = s > s[0] * local.size * np.finfo(float).eps
            gn = vt[keep].T @ (g[keep] / s[keep])
            # Newton step with the exact Hessian of the set-up's cost, in the basis V
            # of the Jacobian's SVD: diag(s^2) + V^T S V with the second-order term
            # S = -sum_i r_i w_i (I - e_i e_i^T) / ||p_i - c|| (the curvature of the
            # bar length). Gauss-Newton alone drops S and crawls where it dominates:
            # a centre height seen only at second order, where the residual, not the
            # Jacobian, carries the curvature. Used when positive definite.
            e = (d / r)[local]
            sm = -(((res * w / r) * (np.eye(local.size)[:, :, None]
                                     - e[:, None, :] * e[None, :, :])).sum(axis=2))
            hv = np.diag(s * s) + vt @ sm @ vt.T
            lam, ev = np.linalg.eigh(hv)
            trials = [gn]
            if lam[0] > lam[-1] * local.size * np.finfo(float).eps:
                trials.insert(0, vt.T @ (ev @ ((ev.T @ (s * g)) / lam)))
            # a reduction the Gauss-Newton step predicts, ||U^T r||^2, below what the
            # cost can resolve (its rounding, 2 ||r|| rnd, times 10) cannot be checked
            # on the cost: then the full step is taken if the cost does not rise by
            # more than that rounding (the problem is linear to that precision)
            slack = 20.0 * np.sqrt(cost) * rnd
            for step_l in trials:
                t = 1.0
                for _h in range(41):
                    c_try = c.copy()
                    c_try[local] += t * step_l
                    res_t, d_t, r_t = resid(c_try)
                    cost_t = float(res_t @ res_t)
                    if cost_t < cost or (t == 1.0 and gg <= slack
                                         and cost_t <= cost + slack):
                        break
                    t *= 0.5
                else:
                    continue
                break
            else:
                cosine = float(np.sqrt(gg / cost))
                why = f"no step lowers the residual (cosine {cosine:.3g} > gtol {gtol:g})"
                break
            c, res, d, r, cost = c_try, res_t, d_t, r_t, cost_t
            if np.abs(t * step_l).max() < tol_mm:
                why = ""
                break
        nu[ns] = c
        if why:
            failed.append((sname, why))
    return (nu, failed) if return_status else nu
