"""Standard errors and correlations of an identification, at its solution.

* ``rule="columns"`` (the parameters the identifiability analysis calls identifiable, and
  the paper's method): the covariance ``s^2 (J^T J)^+`` of the fitted variables, computed
  by SVD (no normal equations), with ``s^2 = ||r||^2 / (m - p)`` the residual variance;
  with set-up parameters only (no shared bar offset) the set-ups are eliminated block by
  block (:func:`covariance_blocked`), which gives the same numbers at a fraction of the
  cost.
* the default rule: the cluster-robust covariance of the fitted combinations, set-ups as
  clusters (:func:`dbbcal.identification.uncertainty.cluster_covariance`), with the prior's
  information added when the fit had priors
  (:func:`dbbcal.identification.priors.posterior_covariance`; the set-up parameters' variances
  stay the data's), mapped to the parameters through the fit's basis.

:func:`solution_uncertainty` returns either as one :class:`Uncertainty`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dbbcal.identification.priors import posterior_covariance
from dbbcal.identification.uncertainty import cluster_covariance

__all__ = ["Uncertainty", "covariance", "covariance_blocked", "solution_uncertainty"]


@dataclass(frozen=True)
class Uncertainty:
    """Standard errors and correlations at a solution.

    Attributes
    ----------
    std:
        (P,) standard errors of the considered robot parameters (mm, rad; NaN where not
        fitted).
    nuisance_std:
        (K,) standard errors of the nuisance parameters (mm; NaN where not fitted).
    fitted:
        (P,) True where the parameter moved with the fit (a fitted column, or a nonzero
        loading of a fitted combination).
    correlation_names, correlation:
        The fitted parameters and their correlation matrix.
    """

    std: np.ndarray
    nuisance_std: np.ndarray
    fitted: np.ndarray
    correlation_names: list[str]
    correlation: np.ndarray


def covariance(a: np.ndarray, r: np.ndarray, rtol: float) -> tuple[np.ndarray, float]:
    """Covariance ``s^2 (A^T A)^+`` by SVD (A the residual-weighted model Jacobian).

    Returns ``(C, s^2)``; singular values below ``rtol`` times the largest (of the
    unit-normalised columns) are dropped.
    """
    m = a.shape[0]
    norms = np.linalg.norm(a, axis=0)
    norms[norms == 0] = 1.0
    _, s, vt = np.linalg.svd(a / norms, full_matrices=False)
    keep = s > rtol * s[0] if s.size else np.zeros(0, bool)
    dof = m - int(keep.sum())
    s2 = float(r @ r) / dof if dof > 0 else float("nan")
    vs = vt[keep].T / s[keep]
    cov = (vs @ vs.T) / np.outer(norms, norms) * s2
    return cov, s2


def covariance_blocked(ak: np.ndarray, jn: np.ndarray, groups, fit_set: np.ndarray,
                       r: np.ndarray, rtol: float) -> tuple[np.ndarray, np.ndarray]:
    """Covariance with set-up nuisance eliminated block by block (all by QR / SVD).

    With ``A`` the kinematic columns and ``B_b`` each set-up's fitted nuisance columns,
    the kinematic covariance is ``s^2 (A_p^T A_p)^+`` with ``A_p`` = A projected off every
    ``B_b`` (the Schur complement), and the nuisance variances are the diagonals of
    ``s^2 R_b^-1 R_b^-T + G_b C_kk G_b^T`` with ``B_b = Q_b R_b``, ``G_b = R_b^-1 Q_b^T A_b``.
    Returns ``(C_kk, nuisance variances (K,))``.
    """
    m = ak.shape[0]
    ap = ak.copy()
    facts = []
    n_fit = 0
    for rows, cols in groups:
        c = cols[fit_set[cols]]
        if c.size == 0:
            continue
        q, rr = np.linalg.qr(jn[rows][:, c])
        ap[rows] -= q @ (q.T @ ak[rows])
        facts.append((rows, c, q, rr))
        n_fit += c.size
    norms = np.linalg.norm(ap, axis=0)
    norms[norms == 0] = 1.0
    _, s, vt = np.linalg.svd(ap / norms, full_matrices=False)
    keep = s > rtol * s[0] if s.size else np.zeros(0, bool)
    dof = m - int(keep.sum()) - n_fit
    s2 = float(r @ r) / dof if dof > 0 else float("nan")
    vs = vt[keep].T / s[keep]
    ckk = (vs @ vs.T) / np.outer(norms, norms) * s2
    var = np.full(jn.shape[1], np.nan)
    for rows, c, q, rr in facts:
        g = np.linalg.solve(rr, q.T @ ak[rows])
        rinv = np.linalg.inv(rr)
        var[c] = np.diag(s2 * rinv @ rinv.T + g @ ckk @ g.T)
    return ckk, var


def solution_uncertainty(obs, basis: np.ndarray, fit_k: np.ndarray, fit_n: np.ndarray,
                         jk_fit: np.ndarray, jn: np.ndarray, r: np.ndarray, rtol_fn,
                         combination_fit=None) -> Uncertainty:
    """Standard errors at the solution (module docstring).

    Parameters
    ----------
    obs:
        The observation model.
    basis:
        (P, k) map from the fitted variables to the parameter changes.
    fit_k, fit_n:
        Indices of the fitted parameter columns (``rule="columns"``) and nuisance.
    jk_fit, jn:
        (m, k) Jacobian of the fitted variables and (m, K) nuisance Jacobian, weighted.
    r:
        (m,) weighted residual at the solution.
    rtol_fn:
        Rank tolerance as a function of a Jacobian's shape.
    combination_fit:
        The default rule's :class:`~dbbcal.identification.default_fit.CombinationFit`
        (its covariance of the combinations is set here), or None for ``rule="columns"``.
    """
    n_x, n_k = basis.shape[0], len(obs.nuisance_names)
    groups, glob = obs.nuisance_groups()
    fit_set = np.zeros(n_k, bool)
    fit_set[fit_n] = True
    std = np.full(n_x, np.nan)
    nstd = np.full(n_k, np.nan)
    nb = basis.shape[1]
    if combination_fit is not None:
        cz, nvar = cluster_covariance(obs, jk_fit, jn, fit_set, r)
        if combination_fit.prior_rows is not None:
            cz = posterior_covariance(cz, combination_fit.prior_rows, basis)
        combination_fit.set_covariance(cz)
        if np.all(np.isfinite(cz)):
            cov = basis @ cz @ basis.T
        else:                        # one set-up: no cluster-robust estimate (inf)
            cov = np.full((n_x, n_x), np.inf)
        dk_all = np.sqrt(np.clip(np.diag(cov), 0.0, None))
        # a parameter moves when any combination loads on it, relative to that
        # combination's own largest loading (the columns have different units: a
        # family's are rad or its own, orders apart from the geometry's mm)
        col_max = np.abs(basis).max(axis=0) if basis.size else np.zeros(0)
        moved = (np.any(np.abs(basis) > 1e-12 * col_max[None, :], axis=1)
                 & np.any(col_max > 0) if basis.size else np.zeros(n_x, bool))
        std[moved] = dk_all[moved]
        nstd[fit_set] = np.sqrt(np.clip(nvar[fit_set], 0.0, None))
        corr_idx = np.flatnonzero(moved)
        ck = cov[np.ix_(corr_idx, corr_idx)]
        corr_names = [obs.param_names[i] for i in corr_idx]
        fitted = moved
    else:
        if not np.any(fit_set[glob]):
            cov, nvar = covariance_blocked(jk_fit, jn, groups, fit_set, r,
                                           rtol_fn((jk_fit.shape[0], nb + fit_n.size)))
            std[fit_k] = np.sqrt(np.clip(np.diag(cov), 0.0, None))
            nstd[fit_set] = np.sqrt(np.clip(nvar[fit_set], 0.0, None))
        else:
            a = np.hstack([jk_fit, jn[:, fit_n]])
            cov, _ = covariance(a, r, rtol_fn(a.shape))
            sd = np.sqrt(np.clip(np.diag(cov), 0.0, None))
            std[fit_k] = sd[:nb]
            nstd[fit_n] = sd[nb:]
        ck = cov[:nb, :nb]
        corr_names = [obs.param_names[i] for i in fit_k]
        fitted = np.zeros(n_x, bool)
        fitted[fit_k] = True
    dk = np.sqrt(np.clip(np.diag(ck), 1e-300, None))
    with np.errstate(invalid="ignore"):       # inf / inf (one set-up): undefined, NaN
        corr = ck / np.outer(dk, dk)
    return Uncertainty(std=std, nuisance_std=nstd, fitted=fitted,
                       correlation_names=corr_names, correlation=corr)
